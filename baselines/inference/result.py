"""The one result type every solver of ``nyud.baselines.inference`` returns (style guide, "Shapes" 5)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: the values of :attr:`SolveResult.status`
#: (``"time_limit"``: an exact solver such as the tree-cut ILP stopped by its time limit,
#: holding a feasible but unproven solution)
STATUSES = ("optimal", "converged", "iteration_limit", "time_limit")


@dataclass(frozen=True)
class SolveResult:
    """A labelling and how it was reached.

    Attributes
    ----------
    labels
        The labelling, in the shape the energy's variables have (``(N,)`` or ``(H, W)``).
    energy
        The energy of ``labels``, evaluated directly (``problem.energy(labels)``).
    bound
        A lower bound on the minimum energy; ``-inf`` when the solver has none.
    status
        ``"optimal"`` (proved), ``"converged"`` (no move improves: a local optimum of the move
        space) or ``"iteration_limit"`` (stopped by the cycle/iteration cap).
    iterations
        Solver iterations done (for alpha-expansion: full cycles over the labels).
    seconds
        Wall time of the solve.
    info
        Solver-specific extras (e.g. ``{"solver": "cp-sat"}``).

    Maximisation problems (the tree cuts of :mod:`nyud.baselines.inference.tree_cut`) report
    their score as ``energy`` and an *upper* bound on the best score as ``bound``.

    trace
        The energy after each step (for alpha-expansion: the initial energy, then one value
        per expansion move); never rises for a descent method.
    """

    labels: np.ndarray
    energy: float
    bound: float
    status: str
    iterations: int
    seconds: float
    trace: tuple[float, ...] = ()
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    @property
    def gap(self) -> float:
        """``energy - bound`` (``inf`` without a bound)."""
        return self.energy - self.bound

    @property
    def exact(self) -> bool:
        """Whether the solution is proven optimal (what BCFW's guarantees need of an oracle)."""
        return self.status == "optimal"
