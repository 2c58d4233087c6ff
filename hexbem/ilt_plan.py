"""The inverse-Laplace module's shared pieces: results, the time windows and plans, and the input checks.

A *plan* says which s to sample for which times (:mod:`hexbem.talbot`, :mod:`hexbem.dehoog`); the samples are
combined by the method's own ``combine``. See :mod:`hexbem.ilt` for the methods and their accuracy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

_EPS = np.finfo(float).eps

# ----------------------------------------------------------------------------
# results and plans
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class InverseResult:
    """Inverse transform at the requested times.

    Attributes
    ----------
    t : ndarray, shape (nt,)
        The times, in the order given.
    values : ndarray, shape (nt,) + trailing
        ``f(t)``; real when the plan was made with ``real=True``.
    error : ndarray, same shape as ``values``
        Estimated absolute error of each entry (see the module docstring).
    method : str
        ``"talbot"`` or ``"dehoog"``.
    params : mapping
        The parameters used (windows, nodes per window, ...).
    """

    t: np.ndarray
    values: np.ndarray
    error: np.ndarray
    method: str
    params: Mapping


@dataclass(frozen=True)
class TalbotWindow:
    """One hyperbolic contour serving the times ``t[index]`` in [t_lo, t_hi].

    ``s[:n]`` are the nodes of the result contour and ``s[n:]`` those of the
    check contour; ``weights`` are aligned with ``s`` so that the contour sum
    is ``sum_k weights[k] * exp(s[k] t) * F(s[k])`` (its real part when the
    plan is real).
    """

    t_lo: float
    t_hi: float
    index: np.ndarray
    s: np.ndarray
    weights: np.ndarray
    n: int
    n_check: int
    alpha: float
    mu: float
    h: float
    mu_check: float
    h_check: float
    rate: float


@dataclass(frozen=True)
class _PlanBase:
    t: np.ndarray
    real: bool

    @property
    def s(self) -> np.ndarray:
        """All nodes of all windows, window after window (see ``slices``)."""
        return np.concatenate([w.s for w in self.windows])

    @property
    def slices(self) -> tuple:
        """``slices[j]`` selects window ``j``'s nodes in :attr:`s`."""
        out, start = [], 0
        for w in self.windows:
            out.append(slice(start, start + w.s.size))
            start += w.s.size
        return tuple(out)

    @property
    def n_nodes(self) -> int:
        """Total number of distinct samples ``F(s)`` the plan needs."""
        return sum(w.s.size for w in self.windows)


@dataclass(frozen=True)
class TalbotPlan(_PlanBase):
    """Nodes and weights of the Talbot method for all windows of ``t``."""

    windows: tuple
    sector: float
    shift: float
    tol: float


@dataclass(frozen=True)
class DeHoogWindow:
    """One Bromwich-line sample set serving the times ``t[index]``.

    ``s = gamma + i*pi*k/T`` with ``k = 0..2M`` (``k = -2M..2M`` when the
    plan is complex).
    """

    t_lo: float
    t_hi: float
    index: np.ndarray
    s: np.ndarray
    T: float
    gamma: float
    M: int
    M_check: int


@dataclass(frozen=True)
class DeHoogPlan(_PlanBase):
    """Bromwich-line nodes of the de Hoog method for all windows of ``t``."""

    windows: tuple
    algorithm: str = "qd"
    resonance_check: bool = True


# ----------------------------------------------------------------------------
# input checks and windows
# ----------------------------------------------------------------------------


def _check_times(t) -> np.ndarray:
    try:
        t = np.asarray(t, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"t must be a 1-D array of positive real times: {exc}") from None
    if t.ndim != 1:
        raise ValueError(f"t must be 1-D, got an array of shape {t.shape}")
    if t.size == 0:
        raise ValueError("t must contain at least one time")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must be finite")
    if np.any(t <= 0):
        raise ValueError(f"t must be positive; min(t) = {t.min()!r}")
    return t


def _check_positive(name, value, *, integer=False, minimum=None, strict=True):
    if integer:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {value!r}")
    else:
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a real number, got {value!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum is not None and (value < minimum if not strict else value <= minimum):
        rel = ">" if strict else ">="
        raise ValueError(f"{name} must be {rel} {minimum}, got {value!r}")
    return value


def _geometric_windows(t: np.ndarray, ratio: float):
    """Split [min t, max t] into windows [e_j, e_{j+1}] of equal ratio <= ratio.

    Returns the edges and, for each window, the indices of the times in it.
    """
    t_min, t_max = float(t.min()), float(t.max())
    span = t_max / t_min
    n_win = max(1, math.ceil(math.log(span) / math.log(ratio) - 1e-9))
    edges = t_min * span ** (np.arange(n_win + 1) / n_win)
    edges[0], edges[-1] = t_min, t_max
    # a time on an inner edge goes to the lower window, whose T is smaller
    which = np.clip(np.searchsorted(edges, t, side="left") - 1, 0, n_win - 1)
    groups = [np.flatnonzero(which == j) for j in range(n_win)]
    return edges, groups


def _explicit_windows(t: np.ndarray, edges):
    """Windows (e_j, e_{j+1}] from explicit edges; same return as :func:`_geometric_windows`."""
    try:
        edges = np.asarray(edges, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"edges must be a 1-D array of increasing positive times, got {edges!r}") from None
    if edges.size < 2 or not np.all(np.isfinite(edges)) or edges[0] <= 0 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"edges must be at least two increasing positive times, got {edges!r}")
    if edges[0] > t.min() or edges[-1] < t.max():
        raise ValueError(f"edges [{edges[0]:g}, {edges[-1]:g}] must cover the times "
                         f"[{t.min():g}, {t.max():g}]")
    n_win = edges.size - 1
    which = np.clip(np.searchsorted(edges, t, side="left") - 1, 0, n_win - 1)
    return edges, [np.flatnonzero(which == j) for j in range(n_win)]


def _evaluate(F, s: np.ndarray, name="F") -> np.ndarray:
    values = np.asarray(F(s))
    if values.ndim == 0 or values.shape[0] != s.shape[0]:
        raise ValueError(
            f"{name}(s) must return an array of shape s.shape + trailing; "
            f"got shape {values.shape} for {s.shape[0]} nodes"
        )
    return values


def _split_samples(plan, Fs) -> list:
    """Per-window sample arrays from one array aligned with plan.s or a list."""
    if isinstance(Fs, (list, tuple)):
        if len(Fs) != len(plan.windows):
            raise ValueError(
                f"Fs has {len(Fs)} per-window arrays, the plan has {len(plan.windows)} windows"
            )
        parts = [np.asarray(x) for x in Fs]
    else:
        Fs = np.asarray(Fs)
        if Fs.ndim == 0 or Fs.shape[0] != plan.n_nodes:
            raise ValueError(
                f"Fs must have shape (len(plan.s),) + trailing = ({plan.n_nodes}, ...), "
                f"got {Fs.shape}"
            )
        parts = [Fs[sl] for sl in plan.slices]
    trailing = parts[0].shape[1:]
    for w, p in zip(plan.windows, parts):
        if p.ndim == 0 or p.shape[0] != w.s.size or p.shape[1:] != trailing:
            raise ValueError(
                f"Fs for a window must have shape ({w.s.size},) + {trailing}, got {p.shape}"
            )
    return parts


def _combine_start(plan, Fs, plan_type, maker: str):
    """The per-window samples of a combine step, and its zeroed ``values`` and ``error`` arrays."""
    if not isinstance(plan, plan_type):
        raise ValueError(f"plan must be a {plan_type.__name__} from {maker}()")
    parts = _split_samples(plan, Fs)
    trailing = parts[0].shape[1:]
    values = np.zeros((plan.t.size,) + trailing, dtype=float if plan.real else complex)
    return parts, values, np.zeros((plan.t.size,) + trailing)


