"""Structured SVM trained with Block-Coordinate Frank-Wolfe (Lacoste-Julien et al., ICML 2013).

The learner sees a *model protocol* (:class:`StructuredModel`), never images: the joint feature
map ``φ(x, y)``, the loss ``Δ(y, ŷ)`` and loss-augmented inference (style guide, "Shapes" 6).

Objective (margin rescaling, thesis eq. 5.13)::

    min_w  ½‖w‖² + (C/n) Σ_i ξ_i    s.t.  w·[φ(x_i, y_i) − φ(x_i, y)] ≥ Δ(y_i, y) − ξ_i  ∀ i, y

The thesis calls ``C`` "λ"; it weights the slack. Lacoste-Julien et al. write the same problem
as ``min_w λ_b/2 ‖w‖² + (1/n) Σ_i H_i(w)`` with ``H_i(w) = max_y Δ(y_i, y) − w·ψ_i(y)``,
``ψ_i(y) = φ(x_i, y_i) − φ(x_i, y)``: dividing eq. 5.13 by ``C`` gives ``λ_b = 1 / C``
(:func:`bcfw_lambda`). Every objective this module reports is in the BCFW paper's scale.

Algorithm (the paper's Algorithm 4, with its line search and weighted averaging)::

    w = w_i = 0, ℓ = ℓ_i = 0
    for each block i (a random order per pass):
        ŷ   = argmax_y Δ(y_i, y) + w·φ(x_i, y)                (loss-augmented oracle)
        w_s = ψ_i(ŷ) / (λ_b n),   ℓ_s = Δ(y_i, ŷ) / n
        γ   = clip( [λ_b (w_i − w_s)·w − ℓ_i + ℓ_s] / [λ_b ‖w_i − w_s‖²], 0, 1 )   (line search)
        w_i ← (1−γ) w_i + γ w_s,   ℓ_i ← (1−γ) ℓ_i + γ ℓ_s,   w, ℓ updated by the differences
        w̄ ← k/(k+2) w̄ + 2/(k+2) w,  k ← k + 1                   (weighted averaging)

Duality gap. Primal ``P(w) = λ_b/2 ‖w‖² + (1/n) Σ_i H_i(w)``, dual ``D = −λ_b/2 ‖w‖² + ℓ``;
``P − D = Σ_i λ_b (w_i − w_s)·w − ℓ_i + ℓ_s ≥ 0``. It is evaluated with one oracle sweep over all
blocks at the start of every pass (``gap_every``), and training stops once it is at most
``gap_tolerance`` (the stopping rule). With averaging, the returned weights are ``w̄``, whose own
gap ``P(w̄) − (−λ_b/2 ‖w̄‖² + ℓ̄)`` is reported at the end (``ℓ̄`` is averaged like ``w̄``, so
``(w̄, ℓ̄)`` is a dual-feasible point).

Parallel oracles. With ``batch_size = b > 1`` the oracles of ``b`` consecutive blocks are solved
together (in parallel, e.g. on dask: :class:`DaskOracles`) against the same ``w``; the block
updates are then applied one after another, each with its own line search against the current
``w``. The dual still never decreases (each step is an exact line search along a feasible
direction), but a stale corner is not the Frank-Wolfe corner, so the per-pass progress is weaker
than ``b = 1`` (exact BCFW). When ``b ≥ n`` the gap sweep's oracles are the pass's oracles (one
oracle call per block and pass). The results do not depend on how the oracles are scheduled.

Warm start. The dual point is a convex combination ``α_i`` of each block's corners; written
without ``λ_b`` and ``n`` it is ``Ψ_i = Σ_y α_iy ψ_i(y)`` and ``L_i = Σ_y α_iy Δ(y_i, y)``
(:class:`DualState`), so ``w_i = Ψ_i / (λ_b n)``, ``ℓ_i = L_i / n``. Any such point is dual
feasible for every ``λ_b`` and ``n``: a run may start from another run's state (``start``), e.g.
the previous slack weight of a grid, or the blocks of a validation run within the full
training set (new blocks start at ``α_i`` = the ground-truth corner, ``Ψ_i = 0``, ``L_i = 0``).
The problem, the stopping rule and the optimum are unchanged; only the starting point moves.

Checkpoints. After every pass ``fit_bcfw`` can hand its whole loop state to ``checkpoint``
(a :class:`BCFWCheckpoint`: the block points, ``w`` and ``ℓ`` as updated, the averages, the step
count, the trace, the counters and the block order's random state); ``resume`` continues from
one. The continued run does exactly what the uninterrupted run would have done from that pass
on (same orders, same iterates, bit for bit given the same oracles), so a training stopped after
hours loses at most one pass. :func:`save_checkpoint` / :func:`load_checkpoint` keep it in one
``.npz`` (arrays, and the scalars as a JSON string; loading runs no code).

Exactness. BCFW's guarantees need exact oracles. An oracle whose :class:`SolveResult` status is
not exact (e.g. a solver's time limit) is counted per pass (``inexact_oracles``); the gap of such
a pass is then only an estimate, and the result says so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from nyud.baselines.inference.result import SolveResult


class StructuredModel(Protocol):
    """What a structured learner needs of a model (no images, paths or caches)."""

    def joint_feature(self, x: Any, y: Any) -> np.ndarray:
        """``φ(x, y)``, a 1-D float array of the model's feature size."""

    def loss(self, y_true: Any, y_pred: Any) -> float:
        """``Δ(y_true, y_pred) ≥ 0``, 0 when ``y_pred`` is the training label."""

    def loss_augmented(self, x: Any, y_true: Any, w: np.ndarray) -> SolveResult:
        """``argmax_y Δ(y_true, y) + w·φ(x, y)``; the labelling is ``result.labels``."""


@dataclass(frozen=True)
class BCFWConfig:
    """Settings of :func:`fit_bcfw`.

    Attributes
    ----------
    slack_weight
        ``C`` of eq. 5.13 (the thesis's λ, weighting the slack); the BCFW paper's λ is ``1/C``.
    max_passes
        Passes over the training set (each pass visits every block once).
    gap_tolerance
        Stop when the duality gap (BCFW scale) is at most this.
    gap_every
        Evaluate the gap every this many passes (and always at the end).
    batch_size
        Oracles solved together against one ``w`` (1 = exact BCFW; see the module docstring).
    line_search
        Exact line search (default) or the paper's fixed step ``2n / (k + 2n)``.
    averaging
        Return the weighted average ``w̄`` (default) instead of the last iterate.
    seed
        Seed of the block order.
    """

    slack_weight: float = 1.0
    max_passes: int = 50
    gap_tolerance: float = 1e-4
    gap_every: int = 1
    batch_size: int = 1
    line_search: bool = True
    averaging: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.slack_weight > 0:
            raise ValueError(f"slack_weight must be > 0, got {self.slack_weight}")
        if self.max_passes < 0 or self.gap_every < 1 or self.batch_size < 1:
            raise ValueError("max_passes must be >= 0, gap_every and batch_size >= 1")


def bcfw_lambda(slack_weight: float) -> float:
    """The BCFW paper's λ for the thesis's slack weight ``C`` (eq. 5.13): ``λ_b = 1 / C``."""
    return 1.0 / float(slack_weight)


@dataclass(frozen=True)
class OracleAnswer:
    """One loss-augmented oracle: ``ψ_i(ŷ)``, ``Δ(y_i, ŷ)`` and whether it is proven optimal."""

    psi: np.ndarray
    loss: float
    exact: bool
    status: str
    seconds: float
    cpu_seconds: float = 0.0


def oracle(model: StructuredModel, x: Any, y: Any, w: np.ndarray) -> OracleAnswer:
    """Solve block ``(x, y)``'s loss-augmented problem at ``w`` (a pure function: dask-able).

    ``seconds`` is its wall time, ``cpu_seconds`` the CPU time of the process that solved it."""
    t0, c0 = time.perf_counter(), time.process_time()
    result = model.loss_augmented(x, y, w)
    psi = np.asarray(model.joint_feature(x, y), dtype=np.float64) - np.asarray(
        model.joint_feature(x, result.labels), dtype=np.float64)
    return OracleAnswer(psi, float(model.loss(y, result.labels)), bool(result.exact), result.status,
                        time.perf_counter() - t0, time.process_time() - c0)


@dataclass(frozen=True)
class DualState:
    """BCFW's dual point without ``λ_b`` and ``n`` (module docstring, "Warm start").

    ``psi`` ``(n, d)``: ``Ψ_i = Σ_y α_iy ψ_i(y)``; ``loss`` ``(n,)``: ``L_i = Σ_y α_iy Δ(y_i, y)``.
    """

    psi: np.ndarray
    loss: np.ndarray

    @classmethod
    def zeros(cls, n: int, dim: int) -> DualState:
        """Every block at its ground-truth corner (``ψ_i(y_i) = 0``, ``Δ = 0``): BCFW's start."""
        return cls(np.zeros((n, dim)), np.zeros(n))

    def spread(self, rows: Sequence[int], n: int) -> DualState:
        """This state's blocks placed at ``rows`` of ``n`` blocks; the others at the start."""
        out = DualState.zeros(n, self.psi.shape[1])
        out.psi[list(rows)] = self.psi
        out.loss[list(rows)] = self.loss
        return out


class SerialOracles:
    """Oracles solved one after another in this process."""

    def __init__(self, model: StructuredModel, X: Sequence, Y: Sequence) -> None:
        self.model, self.X, self.Y = model, X, Y

    def __call__(self, blocks: Sequence[int], w: np.ndarray) -> list[OracleAnswer]:
        return [oracle(self.model, self.X[i], self.Y[i], w) for i in blocks]


class DaskOracles:
    """Oracles solved in parallel on a dask ``Client`` (:func:`nyud.parallel.dask_client`).

    The model and the training blocks are sent to the workers once; each call sends only ``w``.
    """

    def __init__(self, model: StructuredModel, X: Sequence, Y: Sequence, client) -> None:
        self.client = client
        self.model_ = client.scatter(model, broadcast=True, hash=False)
        self.X_ = client.scatter(list(X), hash=False)
        self.Y_ = client.scatter(list(Y), hash=False)

    def __call__(self, blocks: Sequence[int], w: np.ndarray) -> list[OracleAnswer]:
        w_ = self.client.scatter(w, broadcast=True, hash=False)
        futures = [self.client.submit(oracle, self.model_, self.X_[i], self.Y_[i], w_, pure=False)
                   for i in blocks]
        return self.client.gather(futures)


@dataclass(frozen=True)
class PassRecord:
    """Objectives at the start of a pass (BCFW scale), and the oracles of the pass.

    ``seconds``: wall time of the gap sweep and the pass; ``oracle_cpu_seconds``: their oracles'
    CPU time (summed over the processes that solved them); ``oracle_seconds_max``: the slowest
    oracle's wall time."""

    epoch: int
    primal: float
    dual: float
    gap: float
    oracle_calls: int
    inexact_oracles: int
    seconds: float
    oracle_cpu_seconds: float = 0.0
    oracle_seconds_max: float = 0.0


@dataclass(frozen=True)
class BCFWCheckpoint:
    """:func:`fit_bcfw`'s loop state after a finished pass (module docstring, "Checkpoints").

    ``epoch`` is the next pass; ``seconds`` the wall time spent so far (over every earlier
    segment of the run); ``rng_state`` the block order generator's ``bit_generator.state``.
    """

    epoch: int
    w_blocks: np.ndarray
    ell_blocks: np.ndarray
    w: np.ndarray
    ell: float
    w_avg: np.ndarray
    ell_avg: float
    k: int
    trace: tuple[PassRecord, ...]
    oracle_calls: int
    inexact_oracles: int
    oracle_cpu_seconds: float
    seconds: float
    rng_state: dict
    warm_start: bool
    slack_weight: float


#: the arrays of a checkpoint file; everything else is in its ``meta`` JSON string
_CHECKPOINT_ARRAYS = ("w_blocks", "ell_blocks", "w", "w_avg")
_CHECKPOINT_SCHEMA = "nyud.bcfw-checkpoint/1"


def save_checkpoint(path, checkpoint: BCFWCheckpoint) -> None:
    """Write ``checkpoint`` to ``path`` (``.npz``) atomically."""
    import io
    import json

    from nyud.io import atomic_write_bytes

    meta = {"schema": _CHECKPOINT_SCHEMA, "epoch": checkpoint.epoch, "ell": checkpoint.ell,
            "ell_avg": checkpoint.ell_avg, "k": checkpoint.k,
            "trace": [vars(r) for r in checkpoint.trace], "oracle_calls": checkpoint.oracle_calls,
            "inexact_oracles": checkpoint.inexact_oracles,
            "oracle_cpu_seconds": checkpoint.oracle_cpu_seconds, "seconds": checkpoint.seconds,
            "rng_state": checkpoint.rng_state, "warm_start": checkpoint.warm_start,
            "slack_weight": checkpoint.slack_weight}
    buffer = io.BytesIO()
    np.savez(buffer, meta=np.array(json.dumps(meta, default=float)),
             **{name: np.asarray(getattr(checkpoint, name), dtype=np.float64) for name in _CHECKPOINT_ARRAYS})
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path) -> BCFWCheckpoint:
    """Read a :func:`save_checkpoint` file (no pickles). A file that is not one raises
    :class:`~nyud.errors.UserError` naming the file and the field."""
    import json
    import zipfile

    from nyud.errors import UserError

    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: np.array(data[name], dtype=np.float64) for name in _CHECKPOINT_ARRAYS}
            meta = json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise UserError(f"not a BCFW checkpoint ({exc})", path=path, field="meta") from None
    if not isinstance(meta, dict) or meta.get("schema") != _CHECKPOINT_SCHEMA:
        raise UserError("not a BCFW checkpoint", path=path, field="meta.schema",
                        expected=_CHECKPOINT_SCHEMA, got=meta.get("schema") if isinstance(meta, dict) else meta)
    try:
        return BCFWCheckpoint(int(meta["epoch"]), arrays["w_blocks"], arrays["ell_blocks"], arrays["w"],
                              float(meta["ell"]), arrays["w_avg"], float(meta["ell_avg"]), int(meta["k"]),
                              tuple(PassRecord(**r) for r in meta["trace"]), int(meta["oracle_calls"]),
                              int(meta["inexact_oracles"]), float(meta["oracle_cpu_seconds"]),
                              float(meta["seconds"]), dict(meta["rng_state"]), bool(meta["warm_start"]),
                              float(meta["slack_weight"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"incomplete BCFW checkpoint ({exc!r})", path=path, field="meta") from None


@dataclass(frozen=True)
class BCFWResult:
    """A trained structured SVM.

    Attributes
    ----------
    w
        The returned weights (``w̄`` with averaging, else the last iterate).
    w_last
        The last iterate ``w``.
    lambda_
        The BCFW paper's λ (``1 / slack_weight``).
    trace
        One :class:`PassRecord` per gap evaluation.
    gap
        Duality gap of the returned weights (BCFW scale).
    primal
        Primal objective of the returned weights.
    status
        ``"converged"`` (gap ≤ tolerance) or ``"iteration_limit"``.
    passes, block_updates, oracle_calls, inexact_oracles, seconds
        Counts over the whole run (``inexact_oracles``: oracles not proven optimal).
    oracle_cpu_seconds
        CPU seconds of all oracles (summed over the processes that solved them).
    state
        The final :class:`DualState` (a later run's ``start``).
    warm_start
        Whether the run started from a given state.
    """

    w: np.ndarray
    w_last: np.ndarray
    lambda_: float
    trace: tuple[PassRecord, ...]
    gap: float
    primal: float
    status: str
    passes: int
    block_updates: int
    oracle_calls: int
    inexact_oracles: int
    seconds: float
    config: BCFWConfig = field(default_factory=BCFWConfig)
    oracle_cpu_seconds: float = 0.0
    state: DualState | None = None
    warm_start: bool = False

    def report(self) -> dict:
        """A JSON-ready training report."""
        return {"lambda_bcfw": self.lambda_, "slack_weight_thesis": self.config.slack_weight,
                "status": self.status, "gap": float(self.gap), "primal": float(self.primal),
                "gap_tolerance": self.config.gap_tolerance, "max_passes": self.config.max_passes,
                "batch_size": self.config.batch_size, "warm_start": self.warm_start,
                "passes": self.passes, "block_updates": self.block_updates,
                "oracle_calls": self.oracle_calls, "inexact_oracles": self.inexact_oracles,
                "seconds": self.seconds, "oracle_cpu_seconds": self.oracle_cpu_seconds,
                "trace": [{k: float(v) if isinstance(v, np.floating) else v for k, v in vars(r).items()}
                          for r in self.trace]}


def _objectives(answers: Sequence[OracleAnswer], w: np.ndarray, w_blocks: np.ndarray | None,
                ell: float, lam: float, n: int):
    """Primal, dual and gap at ``w`` from a sweep of oracle answers at ``w``."""
    sq = float(w @ w)
    hinge = math.fsum(a.loss - float(w @ a.psi) for a in answers) / n
    primal = 0.5 * lam * sq + hinge
    dual = -0.5 * lam * sq + ell
    return primal, dual, primal - dual


def fit_bcfw(model: StructuredModel, X: Sequence, Y: Sequence, config: BCFWConfig | None = None, *,
             oracles: Callable[[Sequence[int], np.ndarray], list[OracleAnswer]] | None = None,
             callback: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
             progress: Callable[[PassRecord], None] | None = None,
             on_pass: Callable[[PassRecord], None] | None = None,
             start: DualState | None = None,
             checkpoint: Callable[[BCFWCheckpoint], None] | None = None,
             resume: BCFWCheckpoint | None = None) -> BCFWResult:
    """Train ``w`` on ``(X[i], Y[i])`` with BCFW (module docstring).

    Parameters
    ----------
    model
        The :class:`StructuredModel`.
    X, Y
        Training inputs and labels (one block each).
    config
        :class:`BCFWConfig`.
    oracles
        ``oracles(blocks, w) -> [OracleAnswer]``; default :class:`SerialOracles`.
    callback
        Called as ``callback(k, w, w_avg)`` after the ``k``-th block update (k = 1, 2, ...).
    progress
        Called with each gap evaluation's :class:`PassRecord` as soon as it is known (e.g. to
        log a long training pass by pass).
    on_pass
        Called with the finished pass's record (its ``seconds``, oracle counts and oracle CPU
        seconds then include the pass's own oracles).
    start
        A :class:`DualState` of ``n`` blocks to start from (module docstring, "Warm start").
    checkpoint
        Called with the loop state after every finished pass (module docstring, "Checkpoints").
    resume
        A checkpoint of this same problem (``n`` blocks of this size, this slack weight) to
        continue from; ``start`` is then ignored (the checkpoint says whether the run was warm).
    """
    cfg = config or BCFWConfig()
    n = len(X)
    if n == 0 or len(Y) != n:
        raise ValueError(f"need as many labels as inputs (> 0), got {n} and {len(Y)}")
    oracles = oracles or SerialOracles(model, X, Y)
    lam = bcfw_lambda(cfg.slack_weight)
    dim = int(np.asarray(model.joint_feature(X[0], Y[0])).size)
    rng = np.random.default_rng(cfg.seed)
    w_blocks = np.zeros((n, dim))
    ell_blocks = np.zeros(n)
    if start is not None:
        if np.shape(start.psi) != (n, dim) or np.shape(start.loss) != (n,):
            raise ValueError(f"start must have {n} blocks of size {dim}, got {np.shape(start.psi)}")
        w_blocks = np.asarray(start.psi, dtype=np.float64) / (lam * n)
        ell_blocks = np.asarray(start.loss, dtype=np.float64) / n
    w = w_blocks.sum(axis=0)
    ell = float(ell_blocks.sum())
    w_avg, ell_avg = np.zeros(dim), 0.0
    k = 0
    trace: list[PassRecord] = []
    calls = inexact = 0
    oracle_cpu = 0.0
    status = "iteration_limit"
    t_start = time.perf_counter()
    batch = min(cfg.batch_size, n)
    epoch = 0
    warm = start is not None
    if resume is not None:
        if np.shape(resume.w_blocks) != (n, dim) or np.shape(resume.ell_blocks) != (n,):
            raise ValueError(f"resume must have {n} blocks of size {dim}, got {np.shape(resume.w_blocks)}")
        if resume.slack_weight != cfg.slack_weight:
            raise ValueError(f"resume is of slack weight {resume.slack_weight}, not {cfg.slack_weight}")
        w_blocks, ell_blocks = np.array(resume.w_blocks), np.array(resume.ell_blocks)
        w, ell, w_avg, ell_avg = np.array(resume.w), float(resume.ell), np.array(resume.w_avg), float(resume.ell_avg)
        k, epoch, trace = int(resume.k), int(resume.epoch), list(resume.trace)
        calls, inexact, oracle_cpu = int(resume.oracle_calls), int(resume.inexact_oracles), float(resume.oracle_cpu_seconds)
        rng.bit_generator.state = resume.rng_state
        t_start -= float(resume.seconds)  # seconds count every segment of the run
        warm = bool(resume.warm_start)
    while True:
        t_pass = time.perf_counter()
        sweep = None
        if epoch % cfg.gap_every == 0 or epoch == cfg.max_passes:
            sweep = oracles(list(range(n)), w)
            calls += n
            bad = sum(not a.exact for a in sweep)
            inexact += bad
            sweep_cpu = sum(a.cpu_seconds for a in sweep)
            oracle_cpu += sweep_cpu
            primal, dual, gap = _objectives(sweep, w, w_blocks, ell, lam, n)
            trace.append(PassRecord(epoch, primal, dual, gap, n, bad, time.perf_counter() - t_pass,
                                    sweep_cpu, max((a.seconds for a in sweep), default=0.0)))
            if progress is not None:
                progress(trace[-1])
            if gap <= cfg.gap_tolerance:
                status = "converged"
                break
        if epoch == cfg.max_passes:
            break
        order = rng.permutation(n)
        pass_calls = pass_bad = 0
        pass_cpu = pass_max = 0.0
        for first in range(0, n, batch):
            blocks = order[first:first + batch]
            if sweep is not None and (first == 0 or batch >= n):
                answers = [sweep[i] for i in blocks]  # the gap sweep was at this same w
            else:
                answers = oracles(blocks.tolist(), w)
                pass_calls += len(blocks)
                pass_bad += sum(not a.exact for a in answers)
                pass_cpu += sum(a.cpu_seconds for a in answers)
                pass_max = max([pass_max, *(a.seconds for a in answers)])
            for i, ans in zip(blocks, answers):
                w_s = ans.psi / (lam * n)
                ell_s = ans.loss / n
                d = w_blocks[i] - w_s
                if cfg.line_search:
                    num = lam * float(d @ w) - ell_blocks[i] + ell_s
                    den = lam * float(d @ d)
                    gamma = min(max(num / den, 0.0), 1.0) if den > 0 else float(num > 0)
                else:
                    gamma = 2.0 * n / (k + 2.0 * n)
                new_wi = (1.0 - gamma) * w_blocks[i] + gamma * w_s
                new_li = (1.0 - gamma) * ell_blocks[i] + gamma * ell_s
                w = w + (new_wi - w_blocks[i])
                ell += new_li - ell_blocks[i]
                w_blocks[i], ell_blocks[i] = new_wi, new_li
                w_avg = (k / (k + 2.0)) * w_avg + (2.0 / (k + 2.0)) * w
                ell_avg = (k / (k + 2.0)) * ell_avg + (2.0 / (k + 2.0)) * ell
                k += 1
                if callback is not None:
                    callback(k, w, w_avg)
        calls += pass_calls
        inexact += pass_bad
        oracle_cpu += pass_cpu
        if trace and trace[-1].epoch == epoch:
            last = trace[-1]
            trace[-1] = PassRecord(last.epoch, last.primal, last.dual, last.gap,
                                   last.oracle_calls + pass_calls,
                                   last.inexact_oracles + pass_bad, time.perf_counter() - t_pass,
                                   last.oracle_cpu_seconds + pass_cpu,
                                   max(last.oracle_seconds_max, pass_max))
            if on_pass is not None:
                on_pass(trace[-1])
        epoch += 1
        if checkpoint is not None:
            checkpoint(BCFWCheckpoint(epoch, w_blocks.copy(), ell_blocks.copy(), w.copy(), ell, w_avg.copy(),
                                      ell_avg, k, tuple(trace), calls, inexact, oracle_cpu,
                                      time.perf_counter() - t_start, rng.bit_generator.state, warm,
                                      cfg.slack_weight))
    final_primal, final_gap = trace[-1].primal, trace[-1].gap
    w_out = w
    if cfg.averaging and k > 0:
        w_out = w_avg
        sweep = oracles(list(range(n)), w_avg)
        calls += n
        inexact += sum(not a.exact for a in sweep)
        oracle_cpu += sum(a.cpu_seconds for a in sweep)
        final_primal, _, final_gap = _objectives(sweep, w_avg, None, ell_avg, lam, n)
    state = DualState(w_blocks * (lam * n), ell_blocks * n)
    return BCFWResult(w_out, w, lam, tuple(trace), final_gap, final_primal, status, epoch, k, calls,
                      inexact, time.perf_counter() - t_start, cfg, oracle_cpu, state, warm)
