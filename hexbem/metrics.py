"""Measures of agreement and event tables: pure functions of arrays and results Datasets.

How far one run is from another (:func:`relative_l2`, :func:`compare_runs` on the common output times,
:func:`max_relative_difference` in the Laplace domain), when an edge reflection can first arrive
(:func:`reflection_time`), and what happened in an event log (:func:`event_counts`, :func:`event_kinds`,
:func:`events_beyond`). Nothing here runs, caches or writes anything: the runs are made by
:mod:`hexbem.runner`, the report's Markdown is :mod:`hexbem.report`.

>>> c = event_counts(event_from=[0, 1, 0, 2], event_to=[1, 0, 2, 0], event_element=[3, 3, 5, 5])
>>> c["elements"], c["events"], c["stick_slip"], c["slip_stick"], c["into_lock"], c["lock_stick"]
(2, 4, 1, 1, 1, 1)
>>> round(relative_l2(np.array([1.0, 2.0]), np.array([1.0, 2.2])), 4)
0.0828
"""

from __future__ import annotations

import numpy as np

from . import geometry as geo
from .units import WAVE_SPEED_P

#: Signal speed (ℓ ω0) used for the windows "before the first edge reflection". The damped (Kelvin–Voigt,
#: ζ = 0.2) lattice is not strictly hyperbolic: an edge reflection arrives as a precursor well before the
#: mirror-image path at c_P = 0.612 predicts. Measured (N = 4 regular lattice in a fixed N = 16 lattice against
#: the half-plane by inverse Laplace, tight IDA tolerances): the difference at (4, 2) exceeds 1e-8, 1e-6 and 1e-4
#: of the receiver's maximum at path/t = 1.14, 0.99 and 0.84 ℓω0 (1.9, 1.6 and 1.4 c_P). 1.2 keeps the
#: contamination below about 1e-8 of the response.
REFLECTION_SPEED = 1.2
#: Transition names used by :func:`event_counts`.
TRANSITIONS = (("stick_slip", "stick→slip"), ("slip_stick", "slip→stick"), ("into_lock", "→lock"),
               ("lock_stick", "lock→stick"), ("other", "other"))


def event_counts(event_from, event_to, event_element) -> dict:
    """Counts of an event log by transition: elements with events, all events, stick→slip (0→1),
    slip→stick (1→0), into lock (→2 from stick or slip), lock→stick (2→0) and any other (e.g. lock→slip).

    >>> event_counts([], [], [])["events"]
    0
    """
    f = np.asarray(event_from, dtype=int).reshape(-1)
    t = np.asarray(event_to, dtype=int).reshape(-1)
    e = np.asarray(event_element, dtype=int).reshape(-1)
    out = {
        "elements": int(len(np.unique(e))),
        "events": int(len(e)),
        "stick_slip": int(((f == 0) & (t == 1)).sum()),
        "slip_stick": int(((f == 1) & (t == 0)).sum()),
        "into_lock": int(((t == 2) & (f != 2)).sum()),
        "lock_stick": int(((f == 2) & (t == 0)).sum()),
    }
    out["other"] = out["events"] - sum(out[k] for k, _ in TRANSITIONS[:4])
    return out


def event_kinds(n_elements: int, event_element, event_to) -> np.ndarray:
    """Per element: 0 no events, 1 slip events only (it entered slip), 2 lock events only, 3 both.

    An element counts as "slip" if it ever switched into slip, "lock" if it ever switched into lock.

    >>> event_kinds(4, [1, 2, 2, 3], [1, 2, 1, 0]).tolist()
    [0, 1, 3, 0]
    """
    kinds = np.zeros(int(n_elements), dtype=np.int8)
    e = np.asarray(event_element, dtype=int).reshape(-1)
    t = np.asarray(event_to, dtype=int).reshape(-1)
    for code, state in ((1, 1), (2, 2)):
        hit = np.unique(e[t == state])
        kinds[hit] |= code
    return kinds


def events_beyond(ds, N_small: int) -> tuple[int, int]:
    """(events, elements) of a run on elements that touch or lie beyond Γ of a near field of dimension
    ``N_small``: where the smaller model is linear by construction (elements at Γ are Kelvin–Voigt).

    >>> from hexbem.results import make_dataset
    >>> ds = make_dataset(time=np.array([0.0]), time_scale=1.0, mn=np.array([[0, 0], [2, 0], [4, 0]]),
    ...                   bonds=np.array([[0, 1], [1, 2]]), displacement=np.zeros((1, 3, 2)),
    ...                   events={"time": [1.0, 2.0], "element": [0, 1], "from": [0, 0], "to": [2, 2]})
    >>> events_beyond(ds, 2)        # (4, 0) is on Γ of N = 2, so element 1 touches it
    (1, 1)
    """
    mn = np.stack([ds.m.values, ds.n.values], axis=1)
    gamma = {tuple(p) for p in geo.interface(N_small)}
    outside = ~geo.in_near_field(mn, N_small) | np.array([tuple(p) in gamma for p in mn.tolist()])
    el = np.stack([ds.element_i.values, ds.element_j.values], axis=1)
    bad = outside[el].any(axis=1)
    ev = np.asarray(ds.event_element.values, dtype=int)
    hit = bad[ev] if len(ev) else np.zeros(0, bool)
    return int(hit.sum()), int(len(np.unique(ev[hit])))



def relative_l2(a, b) -> float:
    """‖a − b‖₂ / ‖b‖₂ over all entries (rows with a NaN in either are left out)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    den = np.linalg.norm(b[keep])
    return float(np.linalg.norm((a - b)[keep]) / den) if den > 0 else float("nan")


def max_relative_difference(a, b) -> float:
    """max|a − b| / max|b| (complex allowed), the Laplace-domain agreement measure.

    >>> round(max_relative_difference(np.array([1 + 1j, 2.001]), np.array([1 + 1j, 2.0])), 6)
    0.0005
    """
    a, b = np.asarray(a), np.asarray(b)
    den = float(np.abs(b).max())
    return float(np.abs(a - b).max() / den) if den > 0 else float("nan")


def reflection_time(source, receiver, fixed_N: int, margin: float = 0.05, speed: float = WAVE_SPEED_P) -> float:
    """Earliest arrival at ``receiver`` of a wave from ``source`` reflected once at the fixed edge Γ of a big
    lattice of dimension ``fixed_N``: the mirror-image path at ``speed`` (default the long-wave P speed
    c_P = sqrt(3/8), the undamped lattice's largest group velocity), less a ``margin`` — the logic of
    ``validation/nonreflection.py``. The report uses :data:`REFLECTION_SPEED` instead (see there).

    >>> round(reflection_time((0, 0), (0, 0), 16), 1)    # 2 · 16 · (√3/2) / (c_P · 1.05)
    43.1
    """
    xs, xr = geo.regular_position(np.array([source, receiver], dtype=float))
    corners = geo.regular_position(np.array([[-2 * fixed_N, 0], [-fixed_N, fixed_N], [fixed_N, fixed_N],
                                             [2 * fixed_N, 0]], dtype=float))
    best = np.inf
    for a, b in zip(corners[:-1], corners[1:]):
        d = (b - a) / np.linalg.norm(b - a)
        rel = xr - a
        mirror = a + 2 * (rel @ d) * d - rel
        best = min(best, float(np.linalg.norm(mirror - xs)))
    return best / (speed * (1 + margin))


def receiver_series(ds, receiver) -> np.ndarray:
    """Displacement history (len(time), 2) of particle ``receiver`` = (m, n) in a results Dataset."""
    m, n = receiver
    hit = np.flatnonzero((ds.m.values == m) & (ds.n.values == n))
    if len(hit) != 1:
        raise KeyError(f"particle {tuple(receiver)} is not in the results")
    return np.asarray(ds.displacement.values[:, hit[0], :], dtype=float)


def common_window(t_a, t_b, t_max=None):
    """Times common to two output grids (to 1e-9), optionally only t < ``t_max``; returns (t, ia, ib)."""
    ra, rb = np.round(np.asarray(t_a, float), 9), np.round(np.asarray(t_b, float), 9)
    t, ia, ib = np.intersect1d(ra, rb, return_indices=True)
    if t_max is not None:
        keep = t < t_max
        t, ia, ib = t[keep], ia[keep], ib[keep]
    return t, ia, ib


def compare_series(t_a, u_a, t_b, u_b, t_max=None) -> tuple[float, float]:
    """Relative L2 of history ``u_a`` against ``u_b`` (x and z together) on the common times (< t_max);
    returns (rel. L2, last common time)."""
    t, ia, ib = common_window(t_a, t_b, t_max)
    if len(t) == 0:
        return float("nan"), float("nan")
    return relative_l2(np.asarray(u_a)[ia], np.asarray(u_b)[ib]), float(t[-1])


def compare_runs(ds_a, ds_b, receivers, t_max=None) -> dict:
    """Relative L2 of run ``ds_a`` against ``ds_b`` per receiver (and ``"all"`` receivers together)."""
    out, A, B = {}, [], []
    for r in receivers:
        t, ia, ib = common_window(ds_a.time.values, ds_b.time.values,
                                  t_max[tuple(r)] if isinstance(t_max, dict) else t_max)
        a, b = receiver_series(ds_a, r)[ia], receiver_series(ds_b, r)[ib]
        out[tuple(r)] = (relative_l2(a, b), float(t[-1]) if len(t) else float("nan"))
        A.append(a)
        B.append(b)
    out["all"] = relative_l2(np.concatenate(A), np.concatenate(B)) if A else float("nan")
    return out

