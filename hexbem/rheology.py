"""Bingham–Kelvin–Voigt (BKV) elements: forces, slip residuals, events and energies.

The constitutive law of one element of the near-field lattice (paper Section
4.1, Eqs. 37–42 and Box III, Eqs. 39–41), in the dimensionless units of
hexbem.conventions §1. Every function here is pure and vectorised over elements: the
arguments are 1-D arrays with one entry per element (scalars broadcast), and
there are no per-element Python loops.

Model
-----
An element is a Kelvin–Voigt part (stiffness ``K_e``, damping ``C_e``) in series
with a Bingham part (dashpot ``C_f`` in parallel with dry friction of threshold
``F_cr``), and a lock that acts in parallel with the whole element. Per element:

- ``d``: current length, ``d0``: rest length, ``e = d - d0``: total elongation,
  ``edot``: its rate;
- ``epsB``: the Bingham elongation ε_B (the slip accumulated so far) and
  ``epsBdot`` its rate. ε_B is a state variable in *every* state, so one DAE
  variable layout serves all states (PRACTICE.md, re-initialisation);
- ``state``: ``STICK`` (0), ``SLIP`` (1) or ``LOCK`` (2), int8;
- ``sigma``: the slip direction, +1 or −1 during a slip phase, fixed for the
  whole phase (the sgn F_B:slip of Eqs. 40 and 42); 0 in stick and lock;
- ``d_lock``: the length at which the element's current or last lock began
  (``d_min`` before any lock). ``state``, ``sigma`` and ``d_lock`` together are
  the element's :class:`Modes`.

Forces, positive in tension:

- KV force ``F_KV = K_e (e − ε_B) + C_e (ė − ε̇_B)`` (the element force of Eqs.
  39 and 41, the left part of Eq. 42);
- trial (stick-form) force ``F_tr = K_e (e − ε_B) + C_e ė``;
- lock force ``F_l`` (:func:`lock_force`), zero outside lock.

States:

- **stick** (Eq. 39): residual ``ε̇_B = 0``; force ``F = F_tr``.
- **slip** (Eqs. 40, 42): the massless slip node balances
  ``C_e (ė − ε̇_B) + K_e (e − ε_B) − C_f ε̇_B − F_cr σ = 0``, so
  ``(C_e + C_f) ε̇_B = F_tr − σ F_cr``. The residual row is this equation
  divided by ``C_e + C_f``::

      r = ε̇_B − (F_tr − σ F_cr) / (C_e + C_f),

  so that stick and slip rows both have ∂r/∂ε̇_B = 1 and the same units
  (a rate). Force ``F = F_KV = F_tr − C_e ε̇_B``; on the solution this equals
  the Bingham force ``C_f ε̇_B + σ F_cr`` of Eq. (40). Requires ``C_e + C_f > 0``.
- **lock** (Eq. 41, with the erratum sin α for cos α in Eq. 38, hexbem.conventions
  §6): residual ``ε̇_B = 0``; force ``F = F_tr + F_l``.

In one formula, used by :func:`element_force`::

    F = K_e (e − ε_B) + C_e ė − [slip] C_e ε̇_B + [lock] F_l.

In stick and lock, ε̇_B = 0 on the solution, so the force is F_KV + F_l in every
state. Elements flagged ``linear`` (those touching Γ, Section 4.2) are plain KV
elements: they are always in stick, ε_B stays 0, and they never raise events.

The lock rule
-------------
The paper's lock is "the inelastic collision of two particles; … the rheological
element between these particles can be considered rigid until their relative
motion is reversed" (Section 4.1), entered at ``d ≤ d_min`` and left at ``ė ≥ 0``.
It leaves open what an element released below ``d_min`` does when its particles
approach again (hexbem.conventions §6); never locking again lets particles pass through
each other (measured on main before this rule: bond (0,0)–(−1,1) of
``cases/nonlinear-N8-2MN`` compressed to 0.45 d0 and a triangle inverted). Two
rules are implemented, chosen by ``ElementParams.lock``:

- ``"rigid"`` (the default): the element is held at the length ``d_lock`` where
  the lock began, by a contact force ``F_l = λ`` that is an algebraic variable of
  the lattice DAE (:mod:`hexbem.model`). Lock begins when ``d`` falls to
  ``d_lock (1 − h)`` (``d_lock = d_min`` at the first lock, the last lock's length
  after it): the approaching particles collide perfectly inelastically, a
  velocity jump that brings ė to zero with compressive impulses only
  (:meth:`hexbem.model.LatticeDAE.impact`), whose kinetic-energy loss is the lock
  dissipation. The lock ends when the contact force it must carry turns tensile,
  ``λ > h F_cr``: that is "their relative motion is reversed" for a rigid
  element, whose ė is zero throughout. No spring is stored, so nothing is
  created or lost at release, and a released element collides again whenever
  its particles approach, at any length: no bond is ever shorter than
  ``d_min (1 − h)`` per re-lock.
- ``"spring"``: the paper's finite lock spring (Eq. 41), ``F_l = K_l (d − d_lock)``
  with ``K_l = lock_stiffness_ratio · K_e``, anchored at the length where the
  lock begins, so the force is continuous and no energy is created. Lock begins
  at ``d = d_min`` or, below ``d_min``, when the particles approach again
  (ė < −h); it ends at ``ė > h`` and the spring's energy ``½ K_l (d − d_lock)²``
  is dissipated (:func:`switch_dissipation`).

Why rigid is the default (measured, README "The lock rule"): with the spring,
release at ė ≥ 0 fires on the spring's own rebound and the load closes the contact
again at once, so each contact chatters at the lock spring's period, and the
anchor moves inwards at every re-lock; the issue-12 reproducer then logs 7318
events and its bonds shorten to 0.74 d0 (``cases/nonlinear-N8-1MN``: 2166 events,
0.84 d0). The rigid lock logs 40 and 44 events there, keeps every lock at d_min,
and its impact loss is exact, so the energy balance closes to the integration
error (``python validation/lock_rules.py``).

Transitions (Section 4.1, last paragraphs)
------------------------------------------
- stick → slip when ``|F_tr| > F_cr (1 + h)``, with ``σ = sgn F_tr``;
- slip → stick when ε̇_B reaches zero, i.e. ``σ F_tr − F_cr`` falls through 0;
- stick → lock and slip → lock at the lock's entry (above);
- lock → stick at the lock's release (above); if the released element then has
  ``|F_tr| > F_cr (1 + h)`` it goes straight on to slip.

Events for IDA
--------------
Three event slots per element, in the flat order ``events[3 k + slot]`` for
element ``k`` (``event_values(...).ravel()``), with fixed directions
:data:`EVENT_DIRECTIONS` = (+1, −1, −1) (:func:`event_directions`):

======  =========  =======================  =====================  =====================
slot    direction  stick                    slip (σ)               lock
======  =========  =======================  =====================  =====================
0       +1         ``F_tr − F_cr (1 + h)``  ``F_cr − σ F_tr``      release: ``λ − h F_cr``
                                                                   (rigid), ``ė − h``
                                                                   (spring)
1       −1         ``F_tr + F_cr (1 + h)``  1                      1
2       −1         entry                    entry                  1
======  =========  =======================  =====================  =====================

with entry ``d − d_lock (1 − h)`` (rigid) or ``max(d − d_min, ė + h)`` (spring).
Linear elements hold all three slots on their non-firing side (−1, 1, 1). ``h`` is a small hysteresis
(``nonlinearity.hysteresis``, default 1e-6 in case files): an element that has
just switched sits a distance of order ``h`` from its next root rather than on
it (PRACTICE.md: "Root found at and very near t"); in particular a rigid lock
just released sits at ``d = d_lock``, ``h d_lock`` above its entry root, and
leaves it upwards because its contact force had turned tensile.

Every function of a state is negative times its direction until it fires. So a
slot found with ``g · direction > 0`` marks a transition that a jump has made due
(an impact's velocity jump, or the contact force after a kink in the load):
:func:`due_rootinfo` finds those, and the caller applies them with
:func:`apply_roots`, exactly as if IDA had reported them, until none is due. That
is the only way states change besides IDA's roots; nothing switches at a restart
that the event functions would not switch, and every switch is an event.

Jacobian
--------
The law is linear in (e, ė, ε_B, ε̇_B, d, λ) within each state, so the partial
derivatives depend only on the state (:func:`force_partials`,
:func:`residual_partials`). ``d`` is kept as a separate argument with its own
partial ``dF_dd`` (the lock spring); a caller that has ``d = d0 + e`` exactly
uses ``dF_de + dF_dd`` as the total derivative with respect to e.

Example
-------
One element, pulled past the friction threshold, then compressed into lock:

>>> import numpy as np
>>> p = ElementParams.from_rest_lengths(d0=[1.0], K_e=1/3, C_e=0.01, C_f=0.1,
...                                     F_cr=0.01, K_l=1.0, lock="spring")
>>> float(p.d_min[0])
0.9
>>> g = event_values(STICK, 0, e=0.031, edot=0.0, epsB=0.0, d=1.031, params=p)
>>> due_rootinfo(g).tolist()             # F_tr = 0.0103 > F_cr: slot 0 is due
[1, 0, 0]
>>> res = apply_roots(STICK, 0, due_rootinfo(g), e=0.031, edot=0.0, epsB=0.0, d=1.031, params=p)
>>> STATE_NAMES[res.state[0]], int(res.sigma[0])
('slip', 1)
>>> r = epsB_residual(res.state, res.sigma, e=0.031, edot=0.0, epsB=0.0, epsBdot=0.0, params=p)
>>> round(float(r[0] * (0.01 + 0.1)), 12)   # -(F_tr - F_cr) = -(0.031/3 - 0.01)
-0.000333333333
>>> res = apply_roots(STICK, 0, [0, 0, -1], e=-0.1, edot=-0.1, epsB=0.0,
...                   d=0.9, params=p)
>>> STATE_NAMES[res.state[0]], res.index.tolist(), res.dissipated.tolist(), res.d_lock.tolist()
('lock', [0], [0.0], [0.9])
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

__all__ = [
    "STICK",
    "SLIP",
    "LOCK",
    "STATE_NAMES",
    "FLAG_VALUES",
    "FLAG_MEANINGS",
    "N_SLOTS",
    "EVENT_DIRECTIONS",
    "DEFAULT_HYSTERESIS",
    "DEFAULT_D_MIN_RATIO",
    "ElementParams",
    "Modes",
    "trial_force",
    "element_force",
    "epsB_residual",
    "ForcePartials",
    "ResidualPartials",
    "force_partials",
    "residual_partials",
    "event_values",
    "event_directions",
    "due_rootinfo",
    "fired_events",
    "transition",
    "lock_force",
    "LOCK_RULES",
    "switch_dissipation",
    "SwitchResult",
    "apply_roots",
    "stored_energy",
    "DissipationPower",
    "dissipation_power",
]

# --------------------------------------------------------------------------- state codes

STICK = np.int8(0)
SLIP = np.int8(1)
LOCK = np.int8(2)
STATE_NAMES = ("stick", "slip", "lock")
FLAG_VALUES = np.array([0, 1, 2], dtype=np.int8)
FLAG_MEANINGS = "stick slip lock"

# --------------------------------------------------------------------------- events

N_SLOTS = 3
EVENT_DIRECTIONS = np.array([+1, -1, -1], dtype=np.int64)
EVENT_DIRECTIONS.setflags(write=False)
DEFAULT_HYSTERESIS = 1e-8
DEFAULT_D_MIN_RATIO = 0.9
_HELD = 1.0  # |value| of an event slot that cannot fire in the current state (on its non-firing side)
LOCK_RULES = ("rigid", "spring")


def _arr(x, n=None, dtype=float):
    a = np.asarray(x, dtype=dtype)
    if a.ndim == 0:
        a = np.full(1 if n is None else n, a, dtype=dtype)
    elif n is not None and a.shape != (n,):
        a = np.broadcast_to(a, (n,))
    return a


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True, eq=False)
class ElementParams:
    """Material parameters of ``n`` BKV elements, dimensionless (hexbem.conventions §1).

    All fields are read-only 1-D float arrays of length ``n`` (``linear`` is
    bool). Scalars broadcast to the length of the longest argument.

    Parameters
    ----------
    K_e, C_e : Kelvin–Voigt stiffness (> 0) and damping (≥ 0).
    C_f, F_cr : Bingham damping (≥ 0) and critical friction force (> 0).
    K_l : lock-spring stiffness (≥ 0), used by ``lock = "spring"`` only.
    d_min : lock distance (> 0), current length at which lock starts.
    linear : elements that stay plain KV (the elements touching Γ). Their
        C_f, F_cr, K_l and d_min are ignored and not validated.
    lock : the lock rule, one of :data:`LOCK_RULES` (a scalar for all elements):
        ``"rigid"`` (default) or ``"spring"``; see the module docstring.

    Validation (raises ValueError): equal lengths, finite values, the signs
    above, and ``C_e + C_f > 0`` for every nonlinear element.

    >>> p = ElementParams(K_e=[1/3, 1/6], C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0,
    ...                   d_min=0.9, linear=[False, True])
    >>> p.n, p.linear.tolist()
    (2, [False, True])
    >>> ElementParams(K_e=1/3, C_e=0.0, C_f=0.0, F_cr=0.01, K_l=1.0, d_min=0.9)
    Traceback (most recent call last):
    ...
    ValueError: C_e + C_f must be > 0 for nonlinear elements; violated at elements [0]
    """

    K_e: np.ndarray
    C_e: np.ndarray
    C_f: np.ndarray
    F_cr: np.ndarray
    K_l: np.ndarray
    d_min: np.ndarray
    linear: np.ndarray = False
    lock: str = "rigid"
    inv_c: np.ndarray = field(init=False, repr=False)  # 1/(C_e + C_f), 0 for linear

    def __post_init__(self):
        if self.lock not in LOCK_RULES:
            raise ValueError(f"lock must be one of {LOCK_RULES}, got {self.lock!r}")
        names = ("K_e", "C_e", "C_f", "F_cr", "K_l", "d_min")
        raw = {k: np.asarray(getattr(self, k), dtype=float) for k in names}
        lin = np.asarray(self.linear, dtype=bool)
        for k, a in list(raw.items()) + [("linear", lin)]:
            if a.ndim > 1:
                raise ValueError(f"{k} must be a scalar or 1-D array, got shape {a.shape}")
        # The length comes from the array arguments (which may be empty); scalars broadcast to it.
        sizes = [a.size for a in list(raw.values()) + [lin] if a.ndim == 1]
        n = max(sizes) if sizes else 1
        for k, a in list(raw.items()) + [("linear", lin)]:
            if a.ndim == 1 and a.size != n:
                raise ValueError(f"{k} has length {a.size}, expected {n}")
        vals = {k: np.array(np.broadcast_to(a, (n,)), dtype=float) for k, a in raw.items()}
        lin = np.array(np.broadcast_to(lin, (n,)), dtype=bool)
        nl = ~lin

        def bad(mask, msg):
            if np.any(mask):
                raise ValueError(f"{msg}; violated at elements {np.flatnonzero(mask)[:10].tolist()}")

        for k in ("K_e", "C_e"):
            bad(~np.isfinite(vals[k]), f"{k} must be finite")
        for k in ("C_f", "F_cr", "K_l", "d_min"):
            bad(nl & ~np.isfinite(vals[k]), f"{k} must be finite")
        bad(~(vals["K_e"] > 0), "K_e must be > 0")
        bad(~(vals["C_e"] >= 0), "C_e must be >= 0")
        bad(nl & ~(vals["C_f"] >= 0), "C_f must be >= 0")
        bad(nl & ~(vals["F_cr"] > 0), "F_cr must be > 0 for nonlinear elements")
        bad(nl & ~(vals["K_l"] >= 0), "K_l must be >= 0")
        bad(nl & ~(vals["d_min"] > 0), "d_min must be > 0")
        csum = vals["C_e"] + vals["C_f"]
        bad(nl & ~(csum > 0), "C_e + C_f must be > 0 for nonlinear elements")
        inv_c = np.zeros(n)
        inv_c[nl] = 1.0 / csum[nl]
        for k, a in vals.items():
            a.setflags(write=False)
            object.__setattr__(self, k, a)
        lin.setflags(write=False)
        inv_c.setflags(write=False)
        object.__setattr__(self, "linear", lin)
        object.__setattr__(self, "inv_c", inv_c)

    @property
    def n(self) -> int:
        """Number of elements."""
        return self.K_e.size

    @property
    def rigid(self) -> bool:
        """True for the rigid lock (a length constraint with a contact force), False for the lock spring."""
        return self.lock == "rigid"

    def __len__(self) -> int:
        return self.n

    @classmethod
    def from_rest_lengths(cls, d0, K_e, C_e, C_f, F_cr, K_l, d_min_ratio=DEFAULT_D_MIN_RATIO, linear=False,
                          lock="rigid"):
        """Parameters with ``d_min = d_min_ratio · d0`` (the paper leaves the ratio open; default 0.9)."""
        if not (0.0 < d_min_ratio < 1.0):
            raise ValueError(f"d_min_ratio must lie in (0, 1), got {d_min_ratio}")
        return cls(K_e=K_e, C_e=C_e, C_f=C_f, F_cr=F_cr, K_l=K_l,
                   d_min=d_min_ratio * np.asarray(d0, dtype=float), linear=linear, lock=lock)

    def subset(self, index) -> "ElementParams":
        """The parameters of the elements ``index`` (an integer or boolean index array)."""
        return ElementParams(K_e=self.K_e[index], C_e=self.C_e[index], C_f=self.C_f[index],
                             F_cr=self.F_cr[index], K_l=self.K_l[index], d_min=self.d_min[index],
                             linear=self.linear[index], lock=self.lock)


@dataclass
class Modes:
    """The discrete state of the elements between events (arrays of length n).

    ``state`` (int8, :data:`STICK`/:data:`SLIP`/:data:`LOCK`), ``sigma`` (int8, the slip direction)
    and ``d_lock``: the length at which each element's current or last lock began (``d_min`` before
    any lock). The rigid lock holds an element at ``d_lock``; the spring lock is anchored there.

    >>> p = ElementParams(K_e=1/3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0, d_min=0.9)
    >>> m = Modes.initial(p)
    >>> m.state.tolist(), m.d_lock.tolist()
    ([0], [0.9])
    """

    state: np.ndarray
    sigma: np.ndarray
    d_lock: np.ndarray

    @classmethod
    def initial(cls, params: "ElementParams") -> "Modes":
        """Every element in stick, before any lock."""
        return cls(np.zeros(params.n, np.int8), np.zeros(params.n, np.int8), params.d_min.copy())

    def copy(self) -> "Modes":
        return Modes(self.state.copy(), self.sigma.copy(), self.d_lock.copy())


# --------------------------------------------------------------------------- forces and residuals


def trial_force(e, edot, epsB, params: ElementParams):
    """Stick-form force ``F_tr = K_e (e − ε_B) + C_e ė``."""
    return params.K_e * (np.asarray(e) - epsB) + params.C_e * np.asarray(edot)


def lock_force(state, d, params: ElementParams, d_lock=None, lam=0.0):
    """The lock force ``F_l`` of each element (tension positive, ≤ 0 in contact), zero outside lock.

    Rigid lock: the contact force ``λ`` (``lam``), the multiplier of the length constraint
    ``d = d_lock``. Spring lock: ``K_l (d − d_lock)``, the spring of Eq. (41) anchored at the length
    ``d_lock`` where this lock began (``d_min`` when ``d_lock`` is None, which is Eq. 41's
    ``K_l (e + Δd)``).
    """
    state = np.asarray(state)
    if params.rigid:
        value = np.broadcast_to(np.asarray(lam, dtype=float), state.shape)
    else:
        anchor = params.d_min if d_lock is None else np.asarray(d_lock)
        value = params.K_l * (np.asarray(d) - anchor)
    return np.where(state == LOCK, value, 0.0)


def element_force(state, sigma, e, edot, epsB, epsBdot, d, params: ElementParams, d_lock=None, lam=0.0):
    """Force along each element, positive in tension.

    ``F = K_e (e − ε_B) + C_e ė − [slip] C_e ε̇_B + F_l``: F_tr in stick (Eq. 39),
    F_KV = F_tr − C_e ε̇_B in slip (Eqs. 40, 42), F_tr + F_l in lock (Eq. 41), with the lock force
    F_l of :func:`lock_force`. ``sigma`` is not needed (the slip direction enters through ε̇_B) and is
    accepted for a uniform signature.
    """
    state = np.asarray(state)
    F = trial_force(e, edot, epsB, params)
    F = F - np.where(state == SLIP, params.C_e * epsBdot, 0.0)
    return F + lock_force(state, d, params, d_lock, lam)


def epsB_residual(state, sigma, e, edot, epsB, epsBdot, params: ElementParams):
    """The DAE residual row of each ε_B.

    ``r = ε̇_B`` in stick and lock (and always for linear elements);
    ``r = ε̇_B − (F_tr − σ F_cr)/(C_e + C_f)`` in slip (Eq. 42 divided by
    C_e + C_f). ε_B is a differential variable in every state.
    """
    state = np.asarray(state)
    slip = state == SLIP
    drive = (trial_force(e, edot, epsB, params) - np.asarray(sigma) * params.F_cr) * params.inv_c
    return np.asarray(epsBdot) - np.where(slip, drive, 0.0)


class ForcePartials(NamedTuple):
    """Partial derivatives of :func:`element_force`, arrays over elements."""

    dF_de: np.ndarray
    dF_dedot: np.ndarray
    dF_depsB: np.ndarray
    dF_depsBdot: np.ndarray
    dF_dd: np.ndarray
    dF_dlam: np.ndarray


class ResidualPartials(NamedTuple):
    """Partial derivatives of :func:`epsB_residual`, arrays over elements."""

    dr_de: np.ndarray
    dr_dedot: np.ndarray
    dr_depsB: np.ndarray
    dr_depsBdot: np.ndarray


def force_partials(state, params: ElementParams) -> ForcePartials:
    """∂F/∂(e, ė, ε_B, ε̇_B, d, λ). They depend on the state only.

    ``d`` is treated as independent of ``e``: with ``d = d0 + e`` the total
    derivative with respect to e is ``dF_de + dF_dd``.
    """
    state = _arr(state, params.n, np.int8)
    slip = state == SLIP
    lock = state == LOCK
    return ForcePartials(
        dF_de=params.K_e.copy(),
        dF_dedot=params.C_e.copy(),
        dF_depsB=-params.K_e,
        dF_depsBdot=np.where(slip, -params.C_e, 0.0),
        dF_dd=np.where(lock & (not params.rigid), params.K_l, 0.0),
        dF_dlam=np.where(lock & params.rigid, 1.0, 0.0),
    )


def residual_partials(state, params: ElementParams) -> ResidualPartials:
    """∂r/∂(e, ė, ε_B, ε̇_B) of :func:`epsB_residual`; state-dependent only."""
    state = _arr(state, params.n, np.int8)
    slip = state == SLIP
    return ResidualPartials(
        dr_de=np.where(slip, -params.K_e * params.inv_c, 0.0),
        dr_dedot=np.where(slip, -params.C_e * params.inv_c, 0.0),
        dr_depsB=np.where(slip, params.K_e * params.inv_c, 0.0),
        dr_depsBdot=np.ones(params.n),
    )


# --------------------------------------------------------------------------- events


def event_directions(n_elem: int) -> np.ndarray:
    """The flat direction array for ``n_elem`` elements (``eventsfn.direction``)."""
    return np.tile(EVENT_DIRECTIONS, int(n_elem))


def event_values(state, sigma, e, edot, epsB, d, params: ElementParams,
                 hysteresis: float = DEFAULT_HYSTERESIS, d_lock=None, lam=0.0) -> np.ndarray:
    """Event functions, shape (n_elem, 3); see the module docstring for the table.

    ``d_lock`` is the lock length (rigid) or anchor (spring) of each element, ``d_min`` when None;
    ``lam`` the rigid lock's contact force. Compute the inputs from the ``t, y, yp`` that IDA passes
    to the events function, never from values cached by the residual. Use ``.ravel()`` for the flat
    layout ``events[3 k + slot]``.
    """
    state = _arr(state, params.n, np.int8)
    sigma = _arr(sigma, params.n)
    nl = ~params.linear
    stick = nl & (state == STICK)
    slip = nl & (state == SLIP)
    lock = nl & (state == LOCK)
    Ftr = trial_force(e, edot, epsB, params)
    thr = params.F_cr * (1.0 + hysteresis)
    edot = _arr(edot, params.n)
    d = _arr(d, params.n)
    if params.rigid:
        anchor = params.d_min if d_lock is None else _arr(d_lock, params.n)
        # A lock begins h (relative) inside its length, so that an element just released, which sits
        # at d = d_lock, starts a distance h d_lock from its next root and not on it.
        entry = d - anchor * (1.0 - hysteresis)
        # Release once the contact force turns tensile by h F_cr: the released element then accelerates
        # apart, so its entry function leaves zero upwards and the next approach is seen as a root.
        release = _arr(lam, params.n) - hysteresis * params.F_cr
    else:
        # Below d_min an element released from lock locks again when its particles approach again; the
        # offset h (a velocity, in ℓω0) keeps a released element a distance h from its re-lock root.
        entry = np.maximum(d - params.d_min, edot + hysteresis)
        release = edot - hysteresis
    g = np.empty((params.n, N_SLOTS))
    g[:, 0] = np.where(stick, Ftr - thr,
                       np.where(slip, params.F_cr - sigma * Ftr,
                                np.where(lock, release, -_HELD)))
    g[:, 1] = np.where(stick, Ftr + thr, _HELD)
    g[:, 2] = np.where(stick | slip, entry, _HELD)
    return g


def due_rootinfo(g) -> np.ndarray:
    """The slots already past their root: ``g · direction > 0`` (flat int array, IDA's rootinfo layout).

    Every event function of a state is defined so that, on a continuous trajectory, it sits on the
    side opposite to its direction until it fires. A slot found on the firing side therefore marks
    a transition that a jump (an impact's velocity jump, the contact force after a kink in the load)
    has made due; applying these with :func:`apply_roots` is the same rule as IDA's events.
    """
    g = np.asarray(g, dtype=float).reshape(-1, N_SLOTS)
    return (g * EVENT_DIRECTIONS > 0).astype(np.int64).ravel()


def fired_events(rootinfo, n_elem: int | None = None):
    """Decode IDA's root information into (element index, slot).

    ``rootinfo`` is the flat int array of one root return (the last row of
    ``IDAResult.i_events``), nonzero where a slot fired. If several slots of
    one element fired at once, lock entry (slot 2) wins over slot 0, which
    wins over slot 1. Returns two int arrays ``(index, slot)``.
    """
    ri = np.asarray(rootinfo)
    if n_elem is None:
        n_elem = ri.size // N_SLOTS
    if ri.size != N_SLOTS * n_elem:
        raise ValueError(f"rootinfo has {ri.size} entries, expected {N_SLOTS * n_elem}")
    f = ri.reshape(n_elem, N_SLOTS) != 0
    index = np.flatnonzero(f.any(axis=1))
    ff = f[index]
    slot = np.where(ff[:, 2], 2, np.where(ff[:, 0], 0, 1))
    return index, slot


def transition(state, sigma, slot, e, edot, epsB, params: ElementParams,
               hysteresis: float = DEFAULT_HYSTERESIS, index=None):
    """New (state, sigma) of elements whose event ``slot`` fired.

    All arrays are over the fired set; ``params`` either over the same set, or
    over all elements with ``index`` selecting the fired ones.

    - stick, slot 0 → slip, σ = +1;  stick, slot 1 → slip, σ = −1;
    - stick or slip, slot 2 → lock;  slip, slot 0 → stick;
    - lock, slot 0 → stick (release), and straight on to slip if the released
      element has ``|F_tr| > F_cr (1 + h)``, the threshold of the stick event itself.

    Any other combination, an unknown state or slot, or a linear element,
    raises ValueError: these events are held constant and cannot fire.
    """
    p = params if index is None else params.subset(index)
    n = p.n
    state = _arr(state, n, np.int8).astype(np.int8)
    sigma = _arr(sigma, n, np.int8).astype(np.int8)
    slot = _arr(slot, n, np.int64)
    stick, slip, lock = state == STICK, state == SLIP, state == LOCK
    valid = (
        (stick & np.isin(slot, (0, 1, 2)))
        | (slip & np.isin(slot, (0, 2)))
        | (lock & (slot == 0))
    ) & ~p.linear
    if not np.all(valid):
        i = np.flatnonzero(~valid)
        what = [
            f"element {int(k if index is None else np.asarray(index).ravel()[k])}: "
            f"{'linear' if p.linear[k] else STATE_NAMES[state[k]] if 0 <= state[k] <= 2 else f'state {state[k]}'}"
            f", slot {int(slot[k])}"
            for k in i[:5]
        ]
        raise ValueError("impossible event for BKV element(s): " + "; ".join(what))
    new_state = state.copy()
    new_sigma = sigma.copy()
    s_up = stick & (slot == 0)
    s_dn = stick & (slot == 1)
    new_state[s_up | s_dn] = SLIP
    new_sigma[s_up] = 1
    new_sigma[s_dn] = -1
    to_lock = (stick | slip) & (slot == 2)
    new_state[to_lock] = LOCK
    new_sigma[to_lock] = 0
    slip_end = slip & (slot == 0)
    new_state[slip_end] = STICK
    new_sigma[slip_end] = 0
    release = lock & (slot == 0)
    new_state[release] = STICK
    new_sigma[release] = 0
    if np.any(release):
        Ftr = trial_force(e, edot, epsB, p)
        thr = p.F_cr * (1.0 + hysteresis)
        up, dn = release & (Ftr > thr), release & (Ftr < -thr)
        new_state[up | dn] = SLIP
        new_sigma[up] = 1
        new_sigma[dn] = -1
    return new_state, new_sigma


def switch_dissipation(old_state, new_state, d, params: ElementParams, d_lock=None):
    """Energy dissipated by a switch, per element.

    Spring lock: ``½ K_l (d − d_lock)²`` when an element leaves lock (the released spring). Every other
    switch, and every switch of the rigid lock, leaves the stored energy unchanged: a lock begins with
    its force at zero (the spring is anchored at the length where it begins; the contact force of a
    rigid lock is not stored energy) and ε_B is continuous. The rigid lock's impact loss is a kinetic
    energy, computed where the velocities jump (:meth:`hexbem.model.LatticeDAE.impact`).
    """
    old_state = np.asarray(old_state)
    new_state = np.asarray(new_state)
    if params.rigid:
        return np.zeros(old_state.shape)
    anchor = params.d_min if d_lock is None else np.asarray(d_lock)
    rel = (old_state == LOCK) & (new_state != LOCK)
    return np.where(rel, 0.5 * params.K_l * (np.asarray(d) - anchor) ** 2, 0.0)


@dataclass(frozen=True)
class SwitchResult:
    """Outcome of :func:`apply_roots`.

    ``state``, ``sigma``, ``d_lock``: new arrays over all elements. ``index``, ``slot``:
    the switched elements and the slot that fired; ``old_state``,
    ``new_state``: their states before and after; ``dissipated``: the energy
    each switch dissipated (spring-lock release).
    """

    state: np.ndarray
    sigma: np.ndarray
    index: np.ndarray
    slot: np.ndarray
    old_state: np.ndarray
    new_state: np.ndarray
    dissipated: np.ndarray
    d_lock: np.ndarray = None


def apply_roots(state, sigma, rootinfo, e, edot, epsB, d, params: ElementParams,
                hysteresis: float = DEFAULT_HYSTERESIS, d_lock=None) -> SwitchResult:
    """Decode one IDA root return (or :func:`due_rootinfo`) and switch the fired elements.

    ``e, edot, epsB, d`` are arrays over all elements at the root (from the
    ``y`` IDA returned there). Only fired elements change. An element that enters or leaves lock gets
    its lock length ``d_lock`` set to its current length (the rigid lock holds it there; the spring is
    anchored there, so the lock force starts from zero; its release dissipation uses the old anchor).
    """
    n = params.n
    state = _arr(state, n, np.int8).astype(np.int8)
    sigma = _arr(sigma, n, np.int8).astype(np.int8)
    d_lock = params.d_min.copy() if d_lock is None else np.array(_arr(d_lock, n), dtype=float)
    idx, slot = fired_events(rootinfo, n)
    e, edot, epsB, d = (_arr(x, n) for x in (e, edot, epsB, d))
    ns, nsg = transition(state[idx], sigma[idx], slot, e[idx], edot[idx], epsB[idx],
                         params, hysteresis=hysteresis, index=idx)
    diss = switch_dissipation(state[idx], ns, d[idx], params.subset(idx), d_lock[idx])
    old = state[idx].copy()
    state = state.copy()
    sigma = sigma.copy()
    state[idx] = ns
    sigma[idx] = nsg
    # d_lock follows the length at every lock switch: where a lock begins (the rigid lock holds it
    # there, the spring is anchored there) and where it ends, so that a released element's entry
    # function starts from zero rather than from the drift the rigid constraint allowed.
    moved = idx[(ns == LOCK) != (old == LOCK)]
    d_lock[moved] = d[moved]
    return SwitchResult(state=state, sigma=sigma, index=idx, slot=slot, old_state=old,
                        new_state=ns, dissipated=diss, d_lock=d_lock)


# --------------------------------------------------------------------------- energies


def stored_energy(state, e, epsB, d, params: ElementParams, d_lock=None):
    """Stored energy per element: ``½ K_e (e − ε_B)²``, plus ``½ K_l (d − d_lock)²`` in a spring lock."""
    state = np.asarray(state)
    w = 0.5 * params.K_e * (np.asarray(e) - epsB) ** 2
    if params.rigid:
        return w
    anchor = params.d_min if d_lock is None else np.asarray(d_lock)
    return w + np.where(state == LOCK, 0.5 * params.K_l * (np.asarray(d) - anchor) ** 2, 0.0)


class DissipationPower(NamedTuple):
    """Dissipation power per element, each ≥ 0."""

    viscous: np.ndarray   # C_e (ė − ε̇_B)², the KV dashpot
    bingham: np.ndarray   # C_f ε̇_B², the Bingham dashpot
    friction: np.ndarray  # F_cr |ε̇_B| in slip, the dry friction

    @property
    def total(self):
        return self.viscous + self.bingham + self.friction


def dissipation_power(state, edot, epsBdot, params: ElementParams) -> DissipationPower:
    """Dissipation power split by mechanism.

    On the solution, ``F ė = d/dt stored_energy + total`` in every state, so a
    caller can integrate these (e.g. as extra IDA quadrature variables) and
    check the energy balance. Lock release adds :func:`switch_dissipation`.
    """
    state = np.asarray(state)
    rel = np.asarray(edot) - epsBdot
    epsBdot = np.asarray(epsBdot)
    slip = state == SLIP
    return DissipationPower(
        viscous=params.C_e * rel**2,
        bingham=np.where(slip, params.C_f * epsBdot**2, 0.0),
        friction=np.where(slip, params.F_cr * np.abs(epsBdot), 0.0),
    )
