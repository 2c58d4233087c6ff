"""Which runs a validation report makes: its sizes (:class:`Plan`), and each run as a shipped case with overrides.

:func:`quick_plan` and :func:`full_plan` are the two shipped plans (``hexbem validate --quick`` and
``hexbem validate``); tests build smaller ones. A :class:`RunSpec` names one time-domain run: a shipped case
and the keys it overrides, built from the plan with :func:`size_overrides` (lattice, receivers, end time),
:func:`boundary_overrides` (the far field) and :func:`combine`, then reduced by :func:`drop_unchanged` so that
an unchanged shipped case is used as it is. This module only describes runs; :mod:`hexbem.runner` makes
them and :mod:`hexbem.validate` decides which to ask for.

>>> combine({"time": {"end": 30.0}}, None, {"time": {"output_interval": 0.5}, "lattice": {"N": 4}})
{'time': {'end': 30.0, 'output_interval': 0.5}, 'lattice': {'N': 4}}
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Plan:
    """Sizes of a report. :func:`quick_plan` and :func:`full_plan` are the two shipped ones; tests build
    smaller ones."""

    mode: str
    t_end: float
    N_small: int
    N_large: int
    fixed_N: int                       # big fixed lattice of the linear comparison
    fixed_N_nonlinear: int             # big fixed lattice of the nonlinear comparison
    receivers: tuple
    n_omega: int
    omega: tuple = (0.02, 2.0)
    linear_case: str = "linear-N8"
    nonlinear_cases: dict = field(default_factory=lambda: {
        ("small", "1 MN"): "nonlinear-N8-1MN", ("small", "2 MN"): "nonlinear-N8-2MN",
        ("large", "1 MN"): "nonlinear-N12-1MN", ("large", "2 MN"): "nonlinear-N12-2MN"})
    #: overrides applied to every nonlinear run (e.g. a weak cluster that fits a small lattice)
    nonlinear_overrides: dict = field(default_factory=dict)
    #: overrides applied to every run (e.g. a coarser output interval in tests)
    common_overrides: dict = field(default_factory=dict)
    tolerances: tuple = ((1e-5, 1e-9), (1e-6, 1e-10), (1e-7, 1e-11), (1e-8, 1e-12), (1e-9, 1e-13))
    kernel_dts: tuple = (0.2, 0.1, 0.05, 0.025)
    #: boundary.stabilization values (0 = off: a table row, not on the log-scale figure)
    stabilizations: tuple = (0.0, 0.25, 1.0, 4.0)
    kernel_tolerances: tuple = (1e-5, 1e-8)
    ilt_tolerances: tuple = (1e-4, 1e-6, 1e-8, 1e-10)
    reference_tolerance: tuple = (1e-10, 1e-14)
    #: amplitudes at which N small vs N large is also run with the large model's BKV elements and nonlinear
    #: geometry confined to the small model's near field (nonlinearity.radius = N_small): the two are then the
    #: same system, and their difference is the boundary's alone. Without it the ring between the two Γ is
    #: nonlinear in the large model and linear (far field) in the small one.
    confined: tuple = ()
    convergence: bool = True
    far_field: str = "auto"            # "auto" (half-plane if usable, else finite), "half-plane", "finite"
    #: also run the linear case and the confined pairs with kernel = "recursive" (the modal far field)
    recursive: bool = True
    #: the section "Realisations": the first this many seeds of the sweep file of ``realisations_case``
    #: (0: no section)
    realisations: int = 32
    realisations_case: str = "nonlinear-N8-2MN"
    #: the section "Layered far field" (hexbem.layeredstudy), and the width of its fixed reference on the base
    layered: bool = True
    fixed_N_layered: int = 100


def quick_plan() -> Plan:
    """N = 4 vs 6, fixed lattice 16, t = 30, 40 frequencies; a weak cluster that fits inside N = 4."""
    return Plan(mode="quick", t_end=30.0, N_small=4, N_large=6, fixed_N=16, fixed_N_nonlinear=16,
                receivers=((0, 0), (4, 2)), n_omega=40, confined=("1 MN",), realisations=4, fixed_N_layered=24,
                nonlinear_overrides={"lattice": {"match_N": 4}, "nonlinearity": {"weak_clusters": [
                    {"center": [-1.0, 1.7], "radius": 0.9, "factor": 0.2}]}})


def full_plan() -> Plan:
    """The shipped cases: N = 8 vs 12, t = 100, fixed lattices 45 (linear) and 40 (nonlinear), 200 frequencies,
    and both pairs again with the N = 12 nonlinearity confined to N = 8 (direct and recursive far field)."""
    return Plan(mode="full", t_end=100.0, N_small=8, N_large=12, fixed_N=45, fixed_N_nonlinear=40,
                receivers=((0, 0), (8, 4)), n_omega=200, confined=("1 MN", "2 MN"))


@dataclass
class RunSpec:
    """One time-domain run: a shipped case (``source``) with ``overrides``; ``note`` says what it is for."""

    name: str
    source: str
    overrides: dict
    note: str = ""


def combine(*dicts) -> dict:
    """Override dicts ({section: {key: value}}) section by section, a later one's keys winning; None counts as {}."""
    out: dict = {}
    for d in dicts:
        for section, keys in (d or {}).items():
            out.setdefault(section, {}).update(keys)
    return out


def boundary_overrides(far_field: str, far_field_N: int) -> dict:
    """The boundary of the report's ``bem`` runs: the half-plane far field, or the finite one of dimension
    ``far_field_N``."""
    # The report's bem runs use the sampled kernel (kernel = "direct"): its convergence study sweeps the
    # kernel's time step and inverse-Laplace accuracy, which only that representation has.
    if far_field == "finite":
        return {"boundary": {"kind": "bem", "far_field": "finite", "far_field_N": far_field_N, "kernel": "direct"}}
    return {"boundary": {"kind": "bem", "far_field": "half-plane", "kernel": "direct"}}


def size_overrides(plan: Plan, source_data: dict, N: int, t_end: float) -> dict:
    """The plan's receivers, end time ``t_end`` and near-field dimension ``N`` (unless the source case has it),
    on top of the plan's ``common_overrides``."""
    o = {"output": {"receivers": [list(r) for r in plan.receivers]}, "time": {"end": float(t_end)}}
    if source_data.get("lattice", {}).get("N", 8) != N:
        o["lattice"] = {"N": N}
    return combine(plan.common_overrides, o)


def drop_unchanged(overrides: dict, data: dict) -> dict:
    """Drop overrides that equal the source's values, so that an unchanged shipped case is used as is."""
    from .caseschema import SCHEMA

    out = {}
    for section, keys in overrides.items():
        base = data.get(section, {})
        schema = SCHEMA.get(section, {})

        def current(k):
            if k in base:
                return base[k]
            return schema[k].default if k in schema else object()

        kept = {k: v for k, v in keys.items() if current(k) != v}
        if kept:
            out[section] = kept
    return out

