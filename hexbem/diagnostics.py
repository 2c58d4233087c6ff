"""What a run did physically: deformation of the lattice's triangles and bonds, and the energy balance in time.

Pure, vectorised functions on arrays or on a results Dataset (schema of :mod:`hexbem.results`). All
quantities are dimensionless: lengths in ℓ, times in 1/ω0, energies in M ω0² ℓ² (hexbem.conventions §1); the
ratios are pure numbers (units "1").

- :func:`area_ratio` and :func:`length_ratio`: signed-area ratio of every triangle and length ratio d/d0 of
  every bond between the deformed configuration (position + u) and the reference one (position). A
  negative area ratio means the triangle is inverted: a particle has passed through the opposite edge.
- :func:`min_over_time` and :func:`first_inversion`: the smallest ratio of each triangle or bond over the
  output times and when it occurred, and the earliest inverted triangle. Only the output times are seen;
  an excursion between two output times is not.
- :func:`balance_residual_series` and :func:`largest_jump`: the energy-balance residual at every output time
  and the output interval over which it changes most, with the state events that fall in it.
- :func:`energy_warning` and :func:`interpenetration_warning`: the one-line sentences stored in a results
  file when a run leaves its energy tolerance or inverts a triangle.

>>> import numpy as np
>>> position = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8660254037844386]])
>>> tri = np.array([[0, 1, 2]])
>>> area_ratio(position, tri, np.zeros((3, 2))).tolist()
[1.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .results import STATE_FLAGS

#: State names by code (0 stick, 1 slip, 2 lock), as in the results files' ``flag_meanings``.
STATE_NAMES = tuple(STATE_FLAGS["flag_meanings"].split())

#: Slack (in units of 1/ω0) with which an event time counts as belonging to the output time it equals to
#: rounding: :func:`hexbem.simulation.to_dataset` books an event's lock dissipation at the first output
#: time t ≥ t_event − 1e-12.
TIME_SLACK = 1e-9


def signed_area(points, triangles) -> np.ndarray:
    """Signed area (in ℓ²) of every triangle: ½ (x_b − x_a) × (x_c − x_a) in the (x, z) plane.

    ``points`` has shape (..., P, 2), ``triangles`` (T, 3) indices into P; the result has shape (..., T).

    >>> signed_area(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]]), np.array([[0, 1, 2], [0, 2, 1]])).tolist()
    [1.0, -1.0]
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    a, b, c = (p[..., t[:, k], :] for k in range(3))
    ab, ac = b - a, c - a
    return 0.5 * (ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0])


def _deformed(position, u):
    position = np.asarray(position, dtype=float)
    u = np.asarray(u, dtype=float)
    if position.ndim != 2 or position.shape[1] != 2 or u.shape[-2:] != position.shape:
        raise ValueError(f"position must have shape (P, 2) and u (P, 2) or (n_time, P, 2); got {position.shape} "
                         f"and {u.shape}")
    return position, position + u


def area_ratio(position, triangles, u) -> np.ndarray:
    """Signed area of every triangle deformed (``position + u``) over its signed area at rest (``position``).

    ``position`` (P, 2) in ℓ, ``triangles`` (T, 3) particle indices, ``u`` (P, 2) or (n_time, P, 2) in ℓ;
    returns (T,) or (n_time, T), dimensionless. 1 is undeformed in area; a rigid rotation keeps 1; a uniform
    stretch by a gives a²; a negative value means the triangle is inverted (its vertices have passed through
    each other's edges). The vertex order does not matter: both areas change sign together.

    >>> pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    >>> tri = np.array([[0, 1, 2]])
    >>> area_ratio(pos, tri, 0.5 * pos).tolist()               # stretch by 1.5
    [2.25]
    >>> area_ratio(pos, tri, np.stack([np.zeros((3, 2)), [[0, 0], [0, 0], [0, -2.0]]])).tolist()   # c through ab
    [[1.0], [-1.0]]
    """
    position, x = _deformed(position, u)
    ref = signed_area(position, triangles)
    if (ref == 0).any():
        raise ValueError("a reference triangle has zero area")
    return signed_area(x, triangles) / ref


def length_ratio(position, bonds, u) -> np.ndarray:
    """Length d/d0 of every bond deformed (``position + u``) over its length at rest (``position``).

    ``position`` (P, 2) in ℓ, ``bonds`` (E, 2) particle indices, ``u`` (P, 2) or (n_time, P, 2) in ℓ; returns
    (E,) or (n_time, E), dimensionless and ≥ 0.

    >>> pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> length_ratio(pos, np.array([[0, 1]]), np.array([[0.0, 0.0], [-0.25, 0.0]])).tolist()
    [0.75]
    """
    position, x = _deformed(position, u)
    b = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
    d0 = np.linalg.norm(position[b[:, 1]] - position[b[:, 0]], axis=-1)
    if (d0 == 0).any():
        raise ValueError("a reference bond has zero length")
    return np.linalg.norm(x[..., b[:, 1], :] - x[..., b[:, 0], :], axis=-1) / d0


def min_over_time(ratio, time) -> tuple[np.ndarray, np.ndarray]:
    """Smallest value of each column of ``ratio`` (n_time, K) over the output times ``time`` (n_time,), and
    the (first) time at which it occurs: two arrays of shape (K,), the second in the unit of ``time``.

    >>> min_over_time(np.array([[1.0, 1.0], [0.5, 1.2], [0.7, 0.9]]), np.array([0.0, 1.0, 2.0]))
    (array([0.5, 0.9]), array([1., 2.]))
    """
    ratio = np.asarray(ratio, dtype=float)
    k = np.argmin(ratio, axis=0)
    return ratio[k, np.arange(ratio.shape[1])], np.asarray(time, dtype=float)[k]


def first_inversion(ratio, time) -> tuple[int, float, float] | None:
    """The earliest inverted triangle: ``(index, time, ratio)`` at the first output time at which any column of
    the area ratios ``ratio`` (n_time, T) is negative (the most negative one there), or None if none ever is.

    >>> first_inversion(np.array([[1.0, 1.0, 1.0], [0.2, -0.1, -0.3], [-1.0, 0.5, -0.2]]), np.array([0.0, 1.0, 2.0]))
    (2, 1.0, -0.3)
    >>> first_inversion(np.ones((2, 3)), np.array([0.0, 1.0])) is None
    True
    """
    ratio = np.asarray(ratio, dtype=float)
    rows = np.flatnonzero((ratio < 0).any(axis=1))
    if len(rows) == 0:
        return None
    k = rows[0]
    j = int(np.argmin(ratio[k]))
    return j, float(np.asarray(time, dtype=float)[k]), float(ratio[k, j])


def balance_residual_series(ds) -> np.ndarray:
    """W_in − (E_kin + E_stored + dissipated + radiated) at every output time over max |W_in| (shape (n_time,),
    dimensionless). :func:`hexbem.simulation.energy_balance` is the maximum of its absolute value.

    >>> from hexbem.results import make_dataset
    >>> t = np.array([0.0, 1.0, 2.0])
    >>> en = {"work_input": np.array([0.0, 2.0, 4.0]), "energy_kinetic": np.array([0.0, 1.0, 1.0]),
    ...       "energy_stored": np.zeros(3), "energy_dissipated": np.array([0.0, 1.0, 2.0]),
    ...       "energy_radiated": np.zeros(3)}
    >>> ds = make_dataset(time=t, time_scale=1.0, mn=np.array([[0, 0]]), bonds=np.zeros((0, 2), int),
    ...                   displacement=np.zeros((3, 1, 2)), energies=en)
    >>> balance_residual_series(ds).tolist()
    [0.0, 0.0, 0.25]
    """
    w = np.asarray(ds.work_input.values, dtype=float)
    total = sum(np.asarray(ds[name].values, dtype=float)
                for name in ("energy_kinetic", "energy_stored", "energy_dissipated", "energy_radiated"))
    scale = float(np.abs(w).max()) if w.size else 0.0
    return (w - total) / (scale or 1.0)


@dataclass(frozen=True)
class Event:
    """One state event: dimensionless ``time``, ``element`` index, state names ``before`` → ``after``."""

    time: float
    element: int
    before: str
    after: str


@dataclass(frozen=True)
class Jump:
    """The output interval (t_a, t_b] over which the balance residual changes most, the signed change ``size``
    (a fraction of max |W_in|) and the state events in the interval."""

    t_a: float
    t_b: float
    size: float
    events: tuple[Event, ...]


def largest_jump(ds) -> Jump | None:
    """The output interval (t_a, t_b] over which :func:`balance_residual_series` changes most in absolute
    value, its signed change, and the events of ``ds.event_*`` with t_a < t ≤ t_b (times within
    :data:`TIME_SLACK` of an output time count with that output time). None with fewer than two output times.

    >>> from hexbem.results import make_dataset
    >>> t = np.arange(4.0)
    >>> en = {"work_input": np.array([0.0, 1.0, 1.0, 1.0]), "energy_kinetic": np.array([0.0, 1.0, 0.5, 0.5]),
    ...       "energy_stored": np.zeros(4), "energy_dissipated": np.zeros(4), "energy_radiated": np.zeros(4)}
    >>> ds = make_dataset(time=t, time_scale=1.0, mn=np.array([[0, 0], [2, 0]]), bonds=np.array([[0, 1]]),
    ...                   displacement=np.zeros((4, 2, 2)), energies=en,
    ...                   events={"time": [0.5, 1.5], "element": [0, 0], "from": [0, 2], "to": [2, 0]})
    >>> j = largest_jump(ds)
    >>> (j.t_a, j.t_b, j.size, [(e.time, e.before, e.after) for e in j.events])
    (1.0, 2.0, 0.5, [(1.5, 'lock', 'stick')])
    """
    r = balance_residual_series(ds)
    t = np.asarray(ds.time.values, dtype=float)
    if len(t) < 2:
        return None
    dr = np.diff(r)
    k = int(np.argmax(np.abs(dr)))
    t_a, t_b = float(t[k]), float(t[k + 1])
    events = ()
    if "event_time" in ds:
        et = np.asarray(ds.event_time.values, dtype=float)
        sel = np.flatnonzero((et > t_a + TIME_SLACK) & (et <= t_b + TIME_SLACK))
        events = tuple(Event(float(et[i]), int(ds.event_element.values[i]), STATE_NAMES[int(ds.event_from.values[i])],
                             STATE_NAMES[int(ds.event_to.values[i])]) for i in sel)
    return Jump(t_a, t_b, float(dr[k]), events)


def _particle(ds, p) -> str:
    return f"({int(ds.m.values[p])},{int(ds.n.values[p])})"


def element_label(ds, e: int) -> str:
    """Element ``e`` of a results Dataset named by its particles, e.g. ``"(0,0)-(1,1)"``."""
    return f"{_particle(ds, int(ds.element_i.values[e]))}-{_particle(ds, int(ds.element_j.values[e]))}"


def triangle_label(ds, k: int) -> str:
    """Triangle ``k`` of a results Dataset named by its three particles, e.g. ``"(0,0), (2,0), (1,1)"``."""
    return ", ".join(_particle(ds, int(p)) for p in ds.triangle_vertices.values[k])


def energy_warning(ds, tolerance: float, max_events: int = 5) -> str | None:
    """One-line warning when ``ds.attrs["energy_balance_residual"]`` exceeds ``tolerance``, naming the residual,
    the output interval of the largest jump of the residual and the events there (at most ``max_events``
    listed); None when the balance is within tolerance."""
    residual = float(ds.attrs["energy_balance_residual"])
    if not residual > tolerance:
        return None
    text = (f"energy-balance residual {residual:.2e} of max|W_in| exceeds the tolerance {tolerance:g} "
            f"([solver] energy_tolerance)")
    jump = largest_jump(ds)
    if jump is None:
        return text
    text += f"; it changes most, by {jump.size:+.2e}, over t = ({jump.t_a:g}, {jump.t_b:g}]"
    if not jump.events:
        return text + ", with no state event there"
    listed = [f"t = {e.time:.6g} element {e.element} {element_label(ds, e.element)} {e.before}→{e.after}"
              for e in jump.events[:max_events]]
    more = len(jump.events) - len(listed)
    return (text + f", with {len(jump.events)} event{'s' if len(jump.events) > 1 else ''} there: " + "; ".join(listed)
            + (f"; and {more} more" if more else ""))


def interpenetration_warning(ds, triangle: int, time: float, ratio: float, count: int) -> str:
    """One-line warning that ``count`` triangles were inverted, naming the first (``triangle``, at ``time``,
    with area ratio ``ratio`` there) and why the model is then outside its validity."""
    return (f"{count} triangle{'s' if count > 1 else ''} inverted; the first is triangle {triangle} "
            f"[{triangle_label(ds, triangle)}] at t = {time:g} (signed-area ratio {ratio:.3g}): particles have "
            f"passed through each other, so from then on the lattice's triangles no longer tile the medium, its "
            f"bond forces act across other particles, and the continuum the lattice represents has no such "
            f"state; the model is outside its validity there")
