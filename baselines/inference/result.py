"""The one result type every solver of ``baselines/inference`` returns (style guide, "Shapes" 5).

A solver never changes its return type with a flag: labels, objective, bound and status always
come back in a :class:`SolveResult`. Approximate or time-limited solvers report a status other
than ``"optimal"`` instead of raising.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: statuses a solver may report
STATUSES = ("optimal", "converged", "feasible", "iteration_limit", "time_limit")


@dataclass(frozen=True)
class SolveResult:
    """The outcome of one solve.

    Attributes
    ----------
    labels
        The solution (its layout is the solver's: e.g. a tree cut's per-node class, 0 = not
        selected).
    energy
        The solver's objective at ``labels`` (for maximisation problems: the score reached).
    bound
        The best bound on the optimum the solver proved (``-inf``/``inf`` when it has none;
        equal to ``energy`` when optimal).
    status
        One of :data:`STATUSES`; anything but ``"optimal"``/``"converged"`` means the solution
        is not proven optimal (e.g. a time limit stopped the solver).
    iterations
        Solver iterations (nodes, passes, ...; 0 when the solver reports none).
    seconds
        Wall time of the solve.
    trace
        Objective per iteration, when the solver records it.
    info
        Solver-specific extras (e.g. the selected nodes of a tree cut).
    """

    labels: np.ndarray
    energy: float
    bound: float
    status: str
    iterations: int = 0
    seconds: float = 0.0
    trace: tuple[float, ...] = ()
    info: dict = field(default_factory=dict)

    @property
    def gap(self) -> float:
        """``|energy - bound|``: 0 for a proven optimum."""
        return abs(self.energy - self.bound)

    @property
    def exact(self) -> bool:
        """Whether the solution is proven optimal."""
        return self.status in ("optimal", "converged")
