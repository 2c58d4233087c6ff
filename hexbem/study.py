"""What the sections of the validation report share while :func:`hexbem.validate.validate` runs them.

:class:`Study` holds the plan, the runner, the report being collected and the far field; the linear
(:mod:`hexbem.linearstudy`) and nonlinear (:mod:`hexbem.nonlinearstudy`) sections return their runs and rows
as :class:`LinearRuns` and :class:`NonlinearRuns`, which the later sections (the convergence study, the
tables of every run) read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .plan import Plan
from .report import Report
from .runner import Runner, RunResult

#: The reproduce command of a comparison row.
COMPARE = "python -m hexbem.validate compare"


@dataclass
class Study:
    """What the sections of one report share: the plan, the runner, the report being collected, the far field
    of the ``bem`` runs and the linear case (whose load and receivers every section uses)."""

    plan: Plan
    runner: Runner
    rep: Report
    progress: bool
    cases_dir: Path
    far_field: str
    lin_case: object
    lin_data: dict
    lrec: list = field(init=False)            # the receivers, as tuples
    same_system: bool = field(init=False)     # the finite far field: bem and fixed lattice are one system

    def __post_init__(self):
        self.lrec = [tuple(r) for r in self.plan.receivers]
        self.same_system = self.far_field == "finite"


@dataclass
class LinearRuns:
    """The linear runs (Fig. 9) and their rows; the convergence study compares with them."""

    base: dict             # the size overrides of the linear case
    t_refl: dict           # receiver → first edge reflection in the big fixed lattice
    bem: RunResult
    fixed: RunResult
    ilt: dict | None = None
    rows: list = field(default_factory=list)
    fig9: str = ""
    recursive: RunResult | None = None   # the same with the recursive far field (Plan.recursive)


@dataclass
class NonlinearRuns:
    """The nonlinear runs (Figs. 11–14), their rows and notes."""

    amps: list
    runs: dict             # (size, amplitude) → the bem run
    fixed: dict            # amplitude → the small model in the big fixed lattice
    t_refl: dict           # receiver → first edge reflection in that lattice
    rows: list = field(default_factory=list)
    notes: list = field(default_factory=list)
