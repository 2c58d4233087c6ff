r"""Numerical inverse Laplace transforms for many times at once.

Two methods are provided. Each is split into a *plan* (which Laplace
parameters ``s`` to sample, decided from the times alone) and a *combine*
step (how to turn the samples ``F(s)`` into ``f(t)``). The split lets a
caller evaluate an expensive transform once per node, cache it and reuse
it. :func:`talbot` and :func:`dehoog` are thin wrappers that call ``F``
exactly once per time window.

Conventions
-----------
* ``F`` is a vectorised callable: for a 1-D complex array ``s`` it returns
  an array of shape ``s.shape + trailing``; ``trailing`` may be ``()`` or a
  matrix shape such as ``(74, 74)``.
* ``t`` is a 1-D array of positive times, in whatever unit ``s`` is the
  reciprocal of (in hexbem: the dimensionless time of hexbem.conventions §1).
* Results are :class:`InverseResult` objects. ``values`` has shape
  ``(len(t),) + trailing``; ``error`` has the **same shape as values**: an
  estimate of the absolute error of each entry. With ``real=True`` (the
  default) the original is assumed real, i.e. ``F(conj(s)) = conj(F(s))``,
  only the upper half of each contour is sampled and ``values`` is real.

Which method to use
-------------------
**de Hoog** (:func:`dehoog`; de Hoog, Knight & Stokes, SIAM J. Sci. Stat.
Comput. 3 (1982) 357) samples ``F`` on a Bromwich line
``s = gamma + i*pi*k/T``, ``k = 0..2M``, and accelerates the Fourier series
with the quotient-difference (QD) continued fraction and the published
remainder ``R_2M = -h(1 - sqrt(1 + d_2M z / h^2))``,
``h = (1 + (d_{2M-1} - d_2M) z)/2``. It needs ``F`` only for
``Re s >= gamma > 0``, so it is safe for singularities **anywhere in
Re s <= 0**: on the imaginary axis (``1/sqrt(s^2+1)``), damped oscillators,
or the lattice's β(s), whose singular arc touches the imaginary axis at
``s = 0``. This is the method to use for hexbem's kernels.

**Talbot / Weideman–Trefethen** (:func:`talbot`; Weideman & Trefethen,
Math. Comp. 76 (2007) 1341) integrates along the hyperbola
``s = shift + mu*(1 + sin(i*u - alpha))`` with the midpoint rule. It
converges much faster per node but needs the analytic continuation of ``F``
into ``Re s < 0``: every singularity must lie in the sector
``|arg(-(s - shift))| <= sector`` (``sector = 0``: negative real axis, the
default). If a singularity lies outside the sector the contour may pass on
the wrong side of it, and that error can be invisible to any estimate
built from the contour's own samples (see Limits). Use
:func:`sector_angle` to compute the half-angle for a known singular set.

Parameter choices (defaults)
----------------------------
Both methods split ``[min(t), max(t)]`` into geometric windows of ratio at
most ``window_ratio`` and plan all windows up front; ``plan.s`` is the union
of the nodes, ``plan.slices[j]`` the part that belongs to window ``j``.

de Hoog, per window ``[t_lo, t_hi]``:

* ``T = T_factor * t_hi`` with ``T_factor = 1.25``: ``t/T <= 0.8``, so the
  damping factor ``exp(gamma*t)`` that multiplies every rounding error stays
  at most ``exp(0.8*gamma_T) ≈ 3e4``, while the Padé acceleration still
  resolves ``t_lo = t_hi/8``.
* ``gamma = abscissa + gamma_T/T`` with ``gamma_T = 13``: the aliasing error
  ``exp(-2*gamma*T) f(t + 2T)`` is ``5e-12`` relative.
* ``M = 64`` (129 samples per window), ``window_ratio = 8``. Oscillatory
  originals need ``M`` to grow with ``T``: about
  ``M >= 1.3 * T * Omega / pi`` where ``Omega`` is the highest angular
  frequency still present in the window (J0 on ``t <= 200`` needs
  ``M ≈ 120``). ``M`` may be a callable ``M(T) -> int`` for that purpose.
* The QD table and the continued-fraction polynomials are computed in
  double-double arithmetic (about 32 digits). In plain double precision
  they lose about nine digits on a damped oscillator
  (``1/((s+0.1)^2+4)``: ``1e-4`` instead of ``1e-12`` at ``t = 0.8 T``),
  because the QD rhombus rules difference slowly varying quotients. The
  resulting numerator and denominator polynomials are well conditioned on
  ``|z| = 1`` and are evaluated in double precision by matrix products, so
  the cost per time is ``O(M)`` per entry with BLAS speed.
* ``algorithm="toeplitz"`` finds the same convergents from Padé systems:
  one batched pivoted LU of the (M-1)x(M-1) Toeplitz block per level gives
  [M-1/M-1] and, by bordering, [M-1/M]; the remainder's d_2M comes from
  the residual of the latter, so no [M/M] solve is needed (entries where
  bordering breaks down are redone with three separate LU solves). About
  ``M^3`` flops per entry and level in double, 20-50x faster than the QD
  table for matrices, equally accurate in the tests. Recommended for
  matrix-valued F (the kernels of :mod:`hexbem.kernel`).
* Windows may also be given explicitly (``edges``), and
  :func:`dehoog_adaptive` raises each window's M (reusing its nodes: T and
  gamma stay, so the nodes ``k <= 2M`` are a subset of the larger set)
  until the estimate meets a relative tolerance.

Talbot, per window ``[t0, Λ t0]``:

* ``window_ratio = 8``; the effective ratio ``Λ`` is the geometric ratio
  after splitting ``[min t, max t]`` evenly.
* ``alpha``, the step ``h``, the truncation ``a = n h`` and ``mu`` come from
  minimising the larger of the three Weideman–Trefethen error terms
  (upper strip ``exp(mu t1 (1-cos(sector)) - 2 pi d+/h)``, lower strip
  ``exp(mu t1 - 2 pi alpha/h)`` and truncation
  ``exp(mu t0 (1 - sin(alpha) cosh(a)))``, ``d+ = pi/2 - sector - alpha``)
  over the window. For one time and ``sector = 0`` this reproduces their
  ``alpha = 1.1721``, ``mu = 4.492 n/t``, ``h = 1.0818/n``.
* The predicted convergence is ``exp(-rate*n)`` with ``rate ≈ 2.32, 1.36,
  1.08, 0.90`` for ``Λ = 1, 4, 8, 16`` (``sector = 0``) and ``0.57`` for
  ``Λ = 8, sector = 0.6``. ``n`` (nodes per window for the result) is chosen
  so that the *check* contour alone reaches ``tol = 1e-10``; the result
  itself is then typically 100-1000 times better.
* ``shift`` multiplies every error by ``exp(shift*t)``; keep
  ``shift*t_max`` below about 10.

Error estimates
---------------
``error`` is an estimate of the absolute error, per entry, never a bound.

* de Hoog: ``exp(gamma t) max exp(-gamma t')|f_M - f_M'|(t')`` over the
  window's times ``t'``, with ``M' = M - max(2, M//8)`` from the *same*
  samples (the continued fraction's coefficients ``d_0..d_n`` depend on the
  first ``n+1`` samples only), plus the aliasing term
  ``exp(-2 gamma T) (1 + 2T/t_hi) max|f|`` over the window, plus a rounding
  term ``16 eps exp(gamma t)/T sum|F_k|``. The check approximants are
  evaluated at up to 128 evenly spread times of the window (the maximum of
  a smooth difference). If ``|F_k|`` rises to 1.5 times its running minimum
  with the highest rise at some ``k > 0.8 M`` (a resonance near
  ``i pi k/T`` that M cannot follow; the Padé approximants then agree with
  each other on a wrong, non-oscillating value, often near zero), and the
  peak is prominent (among the largest samples, or at least 1.5 times the
  level before the dip that precedes it, which a resonance on a larger
  low-frequency background is), the estimate is ``inf`` and
  ``params["unresolved_resonance"]`` says which windows: increase ``M``.
  Not flagged are resonances whose measured width says they have died out
  before the window starts (below ``NOISE_FLOOR`` of one sample's
  contribution), and entries that are rounding noise of a matrix
  computation (all samples below ``NOISE_FLOOR = 1e-13`` of the window's
  largest sample; their error is bounded by their whole Fourier sum).
* Talbot: ``max |f_n - f_n'|`` over the window's times, where ``f_n'`` uses
  a second, smaller contour (``n' ≈ 0.8 n`` nodes, different ``mu`` and
  ``h``) for the same window, plus ``8 eps sum_k |w_k exp(s_k t) F_k|`` for
  rounding. The maximum over the window is taken because the difference
  of two oscillating errors has zeros in t. It is pessimistic
  by roughly ``exp(rate*(n - n'))`` when everything converges.

Both estimates are large when the method visibly fails (too few terms,
a singularity close to a contour, a window too long for ``M``). Talbot's
cannot see a singularity that lies outside the sector and to the right of
*both* of its contours: both then converge to the same wrong value. That is
a property of contour methods, not of the estimate; choose ``sector`` and
``shift`` from the singular set, or use de Hoog.

Accuracy measured (see tests/test_ilt.py): "relative" means the maximum
absolute error over the test times divided by ``max|f|`` over those times,
which for oscillating originals such as J0 is the only meaningful scale.

Limits
------
* de Hoog loses accuracy for ``t`` much below ``t_hi/8`` of a window, and
  near ``2T``; the windows keep every ``t`` in ``[t_hi/8, t_hi]``.
* Entries whose samples are all exactly zero give zero with zero error; a
  breakdown of the QD algorithm (a zero divisor) gives ``nan`` values with
  ``inf`` error.
* Talbot's absolute error is relative to the size of ``F`` on the contour,
  so an original that decays like ``exp(-t)`` cannot be resolved
  pointwise-relatively at large ``t`` by either method.
* The resonance check is a heuristic. A resonance that lies beyond
  ``k = M`` (where all approximants agree on a wrong value) and does not
  stand out from its neighbourhood is invisible to it and to
  ``|f_M - f_M'|``: measured for a pole at -0.2 ± 2i at T = 250, M = 128
  under 1/(s + 0.05) (estimate 4 times below the error). Where the
  singular set is known, choose ``M >= 1.25 Omega T / pi`` for the highest
  frequency Omega it still has in the window, as :mod:`hexbem.kernel`
  does; then every resonance sits at ``k <= 0.8 M`` and is resolved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping, Sequence, Union

import numpy as np

__all__ = [
    "InverseResult",
    "TalbotWindow",
    "TalbotPlan",
    "DeHoogWindow",
    "DeHoogPlan",
    "talbot_plan",
    "talbot_combine",
    "talbot",
    "dehoog_plan",
    "dehoog_combine",
    "dehoog",
    "dehoog_adaptive",
    "sector_angle",
    "hyperbola_parameters",
]

_EPS = np.finfo(float).eps

#: Entries whose de Hoog samples all lie below this fraction of the window's
#: largest sample are treated as rounding noise (see :func:`_guarded_series`).
NOISE_FLOOR = 1e-13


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


# ----------------------------------------------------------------------------
# Talbot: Weideman–Trefethen hyperbola
# ----------------------------------------------------------------------------


def _hyperbola_rate(alpha, a, ratio, sector):
    """Convergence rate per node and mu*t0/n for given alpha and a = n*h.

    The error exponents divided by n are affine in m = mu*t0/n:
    upper strip m*ratio*(1-cos sector) - 2*pi*d+/a, lower strip
    m*ratio - 2*pi*alpha/a, truncation -m*(sin(alpha)*cosh(a) - 1). The best
    m makes the decreasing one meet the first increasing one.
    """
    decay = np.sin(alpha) * np.cosh(a) - 1.0
    up_slope = ratio * (1.0 - np.cos(sector))
    up_gain = 2.0 * np.pi * (0.5 * np.pi - sector - alpha) / a
    lo_gain = 2.0 * np.pi * alpha / a
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.minimum(up_gain / (up_slope + decay), lo_gain / (ratio + decay))
    ok = (decay > 0) & (alpha > 0) & (alpha < 0.5 * np.pi - sector)
    return np.where(ok, decay * m, -np.inf), m


def hyperbola_parameters(window_ratio: float, sector: float = 0.0):
    """Weideman–Trefethen hyperbola parameters for a window [t0, Λ t0].

    Parameters
    ----------
    window_ratio : float
        Λ = t1/t0 >= 1.
    sector : float
        Half-angle (radians) around the negative real axis that contains all
        singularities of ``F(shift + z)``; ``0 <= sector < pi/2``.

    Returns
    -------
    alpha, a, m, rate : float
        Contour ``z = mu (1 + sin(i u - alpha))`` with ``h = a/n`` and
        ``mu = m n / t0``; predicted error ``exp(-rate n)`` relative to the
        size of ``F`` on the contour.
    """
    ratio = _check_positive("window_ratio", window_ratio, minimum=1.0, strict=False)
    sector = _check_positive("sector", sector, minimum=0.0, strict=False)
    if sector >= 0.5 * np.pi - 1e-3:
        raise ValueError(f"sector must be < pi/2 (about 1.57), got {sector!r}")
    top = 0.5 * np.pi - sector
    lo_a, hi_a, lo_x, hi_x = 1e-4 * top, top * (1 - 1e-4), 0.02, 8.0
    best = None
    # a coarse grid, then two finer ones around the best point: deterministic
    # and cheap, and the optimum is flat enough that grid resolution is moot
    for _ in range(3):
        al = np.linspace(lo_a, hi_a, 161)[:, None]
        ax = np.linspace(lo_x, hi_x, 161)[None, :]
        rate, m = _hyperbola_rate(al, ax, ratio, sector)
        i, j = np.unravel_index(np.argmax(rate), rate.shape)
        best = (float(al[i, 0]), float(ax[0, j]), float(m[i, j]), float(rate[i, j]))
        da, dx = (hi_a - lo_a) / 16, (hi_x - lo_x) / 16
        lo_a, hi_a = max(best[0] - da, 1e-4 * top), min(best[0] + da, top * (1 - 1e-4))
        lo_x, hi_x = max(best[1] - dx, 1e-3), best[1] + dx
    return best


def sector_angle(points, shift: float = 0.0) -> float:
    """Half-angle around the negative real axis, seen from ``shift``, of ``points``.

    ``points`` sample the singular set of ``F`` (complex). The result is
    ``max |pi - |arg(p - shift)||`` over the points, i.e. the smallest
    ``sector`` for :func:`talbot` with that ``shift``. Points equal to
    ``shift`` (a branch point at the vertex) are ignored.

    Example: the damped lattice's arc ``s = -z w ± i sqrt(w - z^2 w^2)``,
    ``w ∈ [0, w_max]``, touches the imaginary axis at ``s = 0``; its sector
    is ``pi/2`` for ``shift = 0`` (unusable) and, for ``z = 0.2``,
    about ``atan(1/(2 sqrt(z shift)))`` for ``shift > 0``.

    Raises
    ------
    ValueError
        If a point lies on or to the right of the line ``Re s = shift``.
    """
    p = np.asarray(points, dtype=complex).ravel() - float(shift)
    p = p[p != 0]
    if p.size == 0:
        return 0.0
    if np.any(p.real >= 0):
        raise ValueError(
            "points: some singularities lie on or right of Re s = shift; increase shift"
        )
    return float(np.max(np.pi - np.abs(np.angle(p))))


def _talbot_contour(n, alpha, a, m, t0, shift, real):
    h = a / n
    mu = m * n / t0
    k = np.arange(n) if real else np.arange(-n, n)
    u = (k + 0.5) * h
    z = mu * (1.0 + np.sin(1j * u - alpha))
    dz = 1j * mu * np.cos(1j * u - alpha)
    # f = (1/2πi)∫ e^{st}F ds; for real f the two halves pair to 2i·Im, so
    # the upper half alone with weight h z'/(iπ) gives f as a real part
    w = h * dz / (1j * np.pi) if real else h * dz / (2j * np.pi)
    return shift + z, w, mu, h


def talbot_plan(
    t,
    *,
    n: int | None = None,
    tol: float = 1e-10,
    window_ratio: float = 8.0,
    sector: float = 0.0,
    shift: float = 0.0,
    real: bool = True,
) -> TalbotPlan:
    """Plan the Weideman–Trefethen hyperbolic contours for the times ``t``.

    Parameters
    ----------
    t : array_like, 1-D
        Positive times.
    n : int, optional
        Nodes per window of the result contour (upper half when ``real``).
        Default: the smallest ``n`` whose *check* contour
        (``n' = n - max(3, n//5)`` nodes) has predicted error ``<= tol``.
    tol : float
        Target of the predicted error of the check contour, relative to the
        size of ``F`` on it. Ignored when ``n`` is given.
    window_ratio : float
        Largest ratio t_hi/t_lo of one window (Λ), > 1.
    sector : float
        Half-angle in radians, ``0 <= sector < pi/2``, of the sector around
        the negative real axis (vertex ``shift``) that contains every
        singularity of ``F``. 0 for singularities on the negative real axis
        (poles, branch points and cuts on (-inf, 0]).
    shift : float
        Vertex of the sector; the contour is shifted right by it. Every
        error is multiplied by ``exp(shift*t)``.
    real : bool
        Assume a real original (``F(conj s) = conj F(s)``) and sample only
        the upper half contour.

    Returns
    -------
    TalbotPlan
    """
    t = _check_times(t)
    tol = _check_positive("tol", tol, minimum=0.0)
    if tol >= 1:
        raise ValueError(f"tol must be < 1, got {tol!r}")
    window_ratio = _check_positive("window_ratio", window_ratio, minimum=1.0)
    sector = _check_positive("sector", sector, minimum=0.0, strict=False)
    if sector >= 0.5 * np.pi - 1e-3:
        raise ValueError(f"sector must be < pi/2 (about 1.57), got {sector!r}")
    shift = _check_positive("shift", shift)
    if n is not None:
        n = _check_positive("n", n, integer=True, minimum=6, strict=False)
    edges, groups = _geometric_windows(t, window_ratio)
    ratio = float(edges[1] / edges[0])
    alpha, a, m, rate = hyperbola_parameters(max(ratio, 1.0), sector)
    windows = []
    for j, idx in enumerate(groups):
        if idx.size == 0:
            continue
        t0, t1 = float(edges[j]), float(edges[j + 1])
        if n is None:
            # the shift multiplies every error by exp(shift*t): pay for it
            budget = -math.log(tol) + max(shift, 0.0) * t1
            n_check = max(4, math.ceil(budget / rate))
            n_main = n_check + max(3, n_check // 4)
        else:
            n_main, n_check = n, n - max(3, n // 5)
        s1, w1, mu1, h1 = _talbot_contour(n_main, alpha, a, m, t0, shift, real)
        s2, w2, mu2, h2 = _talbot_contour(n_check, alpha, a, m, t0, shift, real)
        windows.append(
            TalbotWindow(
                t_lo=t0, t_hi=t1, index=idx,
                s=np.concatenate([s1, s2]), weights=np.concatenate([w1, w2]),
                n=s1.size, n_check=s2.size, alpha=alpha, mu=mu1, h=h1,
                mu_check=mu2, h_check=h2, rate=rate,
            )
        )
    return TalbotPlan(t=t, real=bool(real), windows=tuple(windows),
                      sector=sector, shift=shift, tol=tol)


def talbot_combine(plan: TalbotPlan, Fs) -> InverseResult:
    """Combine samples ``Fs = F(plan.s)`` into ``f(plan.t)``.

    Parameters
    ----------
    plan : TalbotPlan
    Fs : array_like or sequence of array_like
        Either one array of shape ``(len(plan.s),) + trailing`` aligned with
        ``plan.s``, or one array per window aligned with ``window.s``.

    Returns
    -------
    InverseResult
    """
    if not isinstance(plan, TalbotPlan):
        raise ValueError("plan must be a TalbotPlan from talbot_plan()")
    parts = _split_samples(plan, Fs)
    trailing = parts[0].shape[1:]
    dtype = float if plan.real else complex
    values = np.zeros((plan.t.size,) + trailing, dtype=dtype)
    error = np.zeros((plan.t.size,) + trailing)
    for w, Fw in zip(plan.windows, parts):
        tw = plan.t[w.index]
        Fw = np.asarray(Fw, dtype=complex).reshape(w.s.size, -1)
        with np.errstate(under="ignore"):
            E = w.weights[None, :] * np.exp(np.multiply.outer(tw, w.s))
        main = E[:, : w.n] @ Fw[: w.n]
        check = E[:, w.n:] @ Fw[w.n:]
        if plan.real:
            main, check = main.real, check.real
        rounding = 8 * _EPS * (np.abs(E[:, : w.n]) @ np.abs(Fw[: w.n]))
        # the two contours' errors oscillate in t and their difference has
        # zeros; the window's largest difference is the honest level
        diff = np.max(np.abs(main - check), axis=0, keepdims=True)
        err = diff + rounding
        err = np.where(np.isfinite(main), err, np.inf)
        values[w.index] = main.reshape((tw.size,) + trailing)
        error[w.index] = err.reshape((tw.size,) + trailing)
    params = MappingProxyType({
        "windows": len(plan.windows),
        "nodes_per_window": tuple(w.s.size for w in plan.windows),
        "n": tuple(w.n for w in plan.windows),
        "n_check": tuple(w.n_check for w in plan.windows),
        "window_ratio": plan.windows[0].t_hi / plan.windows[0].t_lo,
        "alpha": plan.windows[0].alpha,
        "rate": plan.windows[0].rate,
        "sector": plan.sector,
        "shift": plan.shift,
        "real": plan.real,
    })
    return InverseResult(t=plan.t, values=values, error=error, method="talbot", params=params)


def talbot(F: Callable, t, **options) -> InverseResult:
    """Inverse Laplace transform by Weideman–Trefethen hyperbolic contours.

    ``F`` is called once per window with all of that window's nodes (result
    and check contours). Options are those of :func:`talbot_plan`. Use it
    when all singularities of ``F`` lie in a known sector around the negative
    real axis; otherwise use :func:`dehoog`.

    Examples
    --------
    >>> import numpy as np
    >>> r = talbot(lambda s: 1 / (s + 1), [1.0])
    >>> print(f"{r.values[0]:.10f}")  # exp(-1)
    0.3678794412
    >>> bool(r.error[0] < 1e-9)
    True
    """
    plan = talbot_plan(t, **options)
    return talbot_combine(plan, [_evaluate(F, w.s) for w in plan.windows])


# ----------------------------------------------------------------------------
# double-double complex arithmetic for the QD table
# ----------------------------------------------------------------------------
# A complex double-double array is an ndarray X with X[0] + X[1] the real
# part and X[2] + X[3] the imaginary part (|X[1]| <= ulp(X[0])/2). Only what
# the QD algorithm and the continued-fraction recurrences need is provided.

_SPLITTER = 134217729.0  # 2**27 + 1, Veltkamp splitting for two_prod


def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _fast_two_sum(a, b):
    s = a + b
    return s, b - (s - a)


def _two_prod(a, b):
    p = a * b
    c = _SPLITTER * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLITTER * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _dd_add(xh, xl, yh, yl):
    # the accurate variant: QD subtracts nearly equal quotients all the time
    s1, s2 = _two_sum(xh, yh)
    t1, t2 = _two_sum(xl, yl)
    s1, s2 = _fast_two_sum(s1, s2 + t1)
    return _fast_two_sum(s1, s2 + t2)


def _dd_mul(xh, xl, yh, yl):
    p, e = _two_prod(xh, yh)
    return _fast_two_sum(p, e + (xh * yl + xl * yh))


def _dd_div(xh, xl, yh, yl):
    q1 = xh / yh
    ph, pl = _dd_mul(yh, yl, q1, 0.0)
    rh, rl = _dd_add(xh, xl, -ph, -pl)
    q2 = rh / yh
    ph, pl = _dd_mul(yh, yl, q2, 0.0)
    rh, rl = _dd_add(rh, rl, -ph, -pl)
    q3 = rh / yh
    s, e = _fast_two_sum(q1, q2)
    return _dd_add(s, e, q3, 0.0)


def _cdd(z):
    z = np.asarray(z, dtype=complex)
    out = np.zeros((4,) + z.shape)
    out[0], out[2] = z.real, z.imag
    return out


def _cdd_value(X):
    return (X[0] + X[1]) + 1j * (X[2] + X[3])


def _cdd_add(X, Y):
    return np.stack(_dd_add(X[0], X[1], Y[0], Y[1]) + _dd_add(X[2], X[3], Y[2], Y[3]))


def _cdd_sub(X, Y):
    return np.stack(_dd_add(X[0], X[1], -Y[0], -Y[1]) + _dd_add(X[2], X[3], -Y[2], -Y[3]))


def _cdd_mul(X, Y):
    a = _dd_mul(X[0], X[1], Y[0], Y[1])
    b = _dd_mul(X[2], X[3], Y[2], Y[3])
    c = _dd_mul(X[0], X[1], Y[2], Y[3])
    d = _dd_mul(X[2], X[3], Y[0], Y[1])
    return np.stack(_dd_add(a[0], a[1], -b[0], -b[1]) + _dd_add(c[0], c[1], d[0], d[1]))


def _cdd_div(X, Y):
    a = _dd_mul(Y[0], Y[1], Y[0], Y[1])
    b = _dd_mul(Y[2], Y[3], Y[2], Y[3])
    nh, nl = _dd_add(a[0], a[1], b[0], b[1])
    num = _cdd_mul(X, np.stack((Y[0], Y[1], -Y[2], -Y[3])))
    return np.stack(_dd_div(num[0], num[1], nh, nl) + _dd_div(num[2], num[3], nh, nl))


# ----------------------------------------------------------------------------
# de Hoog, Knight & Stokes
# ----------------------------------------------------------------------------


def _qd_coefficients(a: np.ndarray) -> np.ndarray:
    """Continued-fraction coefficients d_0..d_2M of sum_k a_k z^k (QD algorithm).

    ``a`` has shape (2M+1, E); the result is complex double-double,
    shape (4, 2M+1, E). Rhombus rules:
    e_r^(i) = q_r^(i+1) - q_r^(i) + e_{r-1}^(i+1),
    q_{r+1}^(i) = q_r^(i+1) e_r^(i+1) / e_r^(i), with d_{2r-1} = -q_r^(0),
    d_{2r} = -e_r^(0).
    """
    K = a.shape[0]
    M = (K - 1) // 2
    A = _cdd(a)
    d = np.zeros((4,) + a.shape)
    d[:, 0] = A[:, 0]
    q = _cdd_div(A[:, 1:], A[:, :-1])
    e = np.zeros_like(q)
    for r in range(1, M + 1):
        e = _cdd_add(_cdd_sub(q[:, 1:], q[:, :-1]), e[:, 1: q.shape[1]])
        d[:, 2 * r - 1] = -q[:, 0]
        d[:, 2 * r] = -e[:, 0]
        if r < M:
            q = _cdd_div(_cdd_mul(q[:, 1: e.shape[1]], e[:, 1:]), e[:, :-1])
    return d


def _convergent_polynomials(d: np.ndarray, orders: Sequence[int]) -> dict:
    """Coefficients (in z) of A_n, B_n of the continued fraction for n in orders.

    A_{-1} = 0, B_{-1} = 1, A_0 = d_0, B_0 = 1,
    A_n = A_{n-1} + d_n z A_{n-2} (same for B). Run in double-double because
    the cancellation between consecutive convergents is severe; the
    resulting coefficients are returned in double, shape (2, L, E) with
    [0] = A and [1] = B, coefficient of z^j at index j.
    """
    n_max = max(orders)
    E = d.shape[2]
    L = n_max // 2 + 2
    prev = np.zeros((4, 2, L, E))
    prev[0, 1, 0] = 1.0
    cur = np.zeros((4, 2, L, E))
    cur[:, 0, 0] = d[:, 0]
    cur[0, 1, 0] = 1.0
    out = {}
    if 0 in orders:
        out[0] = _cdd_value(cur)
    if -1 in orders:
        out[-1] = _cdd_value(prev)
    for n in range(1, n_max + 1):
        zprev = np.zeros_like(prev)
        zprev[:, :, 1:] = prev[:, :, :-1]
        dn = np.broadcast_to(d[:, n][:, None, None, :], zprev.shape)
        prev, cur = cur, _cdd_add(cur, _cdd_mul(dn, zprev))
        if n in orders:
            out[n] = _cdd_value(cur)
    return out


def _dehoog_series(a: np.ndarray, zs: Sequence[np.ndarray], M_list: Sequence[int]) -> list:
    """Accelerated sums sum_{k=0}^{2M} a_k z^k for each M in M_list, at the points zs[i].

    ``a``: (2M_max+1, E) complex; ``zs[i]``: (nt_i,) on the unit circle.
    Returns a list of (nt_i, E) complex arrays. Uses the de Hoog–Knight–Stokes
    remainder A_2M = A_{2M-1} + R A_{2M-2} (same for B) with
    R = -h (1 - sqrt(1 + d_2M z/h^2)) = d_2M z / (h (1 + sqrt(1 + d_2M z/h^2))).
    """
    d = _qd_coefficients(a)
    orders = sorted({n for M in M_list for n in (2 * M - 1, 2 * M - 2)})
    polys = _convergent_polynomials(d, orders)
    dv = _cdd_value(d)
    L = max(p.shape[1] for p in polys.values())
    results = []
    for M, z in zip(M_list, zs):
        powers = z[:, None] ** np.arange(L)[None, :]
        p1, p2 = polys[2 * M - 1], polys[2 * M - 2]
        A1, B1 = powers[:, : p1.shape[1]] @ p1[0], powers[:, : p1.shape[1]] @ p1[1]
        A2, B2 = powers[:, : p2.shape[1]] @ p2[0], powers[:, : p2.shape[1]] @ p2[1]
        zc = z[:, None]
        h = 0.5 * (1.0 + (dv[2 * M - 1] - dv[2 * M])[None, :] * zc)
        x = dv[2 * M][None, :] * zc
        R = x / (h * (1.0 + np.sqrt(1.0 + x / h**2)))
        results.append((A1 + R * A2) / (B1 + R * B2))
    return results


def _bordered_pade(a: np.ndarray, M: int):
    """Denominators of the [M-1/M-1] and [M-1/M] Padé forms of sum_k a_k z^k, B(0) = 1.

    ``a``: (K, E) with K >= 2M. The [M-1/M] system
    sum_{j=1..M} b_j a_{k-j} = -a_k, k = M..2M-1, has the [M-1/M-1] system
    (k = M..2M-2, j = 1..M-1) as its leading block, so one batched LU
    with partial pivoting of that (M-1)x(M-1) Toeplitz block, applied to
    two right-hand sides (its own and the border column), gives both by
    bordering. LU with pivoting is backward stable; as accurate here as the
    QD table in double-double (tests/test_ilt.py). Returns ``b2`` (M, E)
    and ``b1`` (M+1, E), coefficient of z^j at index j.
    """
    E = a.shape[1]
    n = M - 1
    i = np.arange(n)
    C = np.moveaxis(a[M - 1 + i[:, None] - i[None, :]], -1, 0)  # (E, n, n): a_{M-1+i-j}
    rhs = np.empty((E, n, 2), dtype=complex)
    rhs[:, :, 0] = -a[M: 2 * M - 1].T  # -a_{M+i}
    rhs[:, :, 1] = a[:n].T  # border column a_i (j = M)
    try:
        sol = np.linalg.solve(C, rhs)
    except np.linalg.LinAlgError:
        sol = np.full((E, n, 2), np.nan, dtype=complex)
        for e in range(E):  # isolate the singular entries; rare
            try:
                sol[e] = np.linalg.solve(C[e], rhs[e])
            except np.linalg.LinAlgError:
                pass
    x2, y = sol[:, :, 0], sol[:, :, 1]
    r = a[2 * M - 2 - i].T  # border row (k = 2M-1): a_{2M-1-j}, j = 1..M-1
    xi = (-a[2 * M - 1] - np.einsum("ej,ej->e", r, x2)) / (a[M - 1] - np.einsum("ej,ej->e", r, y))
    ones = np.ones((1, E), dtype=complex)
    b2 = np.concatenate([ones, x2.T])
    b1 = np.concatenate([ones, (x2 - xi[:, None] * y).T, xi[None, :]])
    return b2, b1


def _pade(a: np.ndarray, L: int, N: int):
    """[L/N] Padé form of sum_k a_k z^k with B(0) = 1, batched over entries.

    ``a``: (K, E). Solves sum_{j=1..N} b_j a_{k-j} = -a_k, k = L+1..L+N by
    LU with pivoting. Returns numerator (L+1, E) and denominator (N+1, E).
    Used where the bordered form (:func:`_bordered_pade`) breaks down.
    """
    E = a.shape[1]
    apad = np.concatenate([np.zeros((N, E), dtype=a.dtype), a])  # a_{-N}..a_{K-1}
    rows = np.arange(L + 1, L + N + 1)[:, None] - np.arange(1, N + 1)[None, :]
    C = np.moveaxis(apad[rows + N], -1, 0)  # (E, N, N)
    rhs = -a[L + 1: L + N + 1].T[..., None]  # (E, N, 1)
    b = np.empty((E, N), dtype=complex)
    try:
        b[:] = np.linalg.solve(C, rhs)[..., 0]
    except np.linalg.LinAlgError:
        for e in range(E):  # isolate the singular entries; rare
            try:
                b[e] = np.linalg.solve(C[e], rhs[e])[:, 0]
            except np.linalg.LinAlgError:
                b[e] = np.nan
    den = np.concatenate([np.ones((1, E), dtype=complex), b.T])  # (N+1, E)
    return _numerator(a, den, L), den


def _remainder_sum(n1, b1, n2, b2, d2M1, d2M, powers, zc, M):
    """(A_{2M-1} + R A_{2M-2}) / (B_{2M-1} + R B_{2M-2}) with the de Hoog remainder R."""
    A1, B1 = powers[:, :M] @ n1, powers[:, : M + 1] @ b1
    A2, B2 = powers[:, :M] @ n2, powers[:, :M] @ b2
    h = 0.5 * (1.0 + (d2M1 - d2M)[None, :] * zc)
    x = d2M[None, :] * zc
    R = x / (h * (1.0 + np.sqrt(1.0 + x / h**2)))
    return (A1 + R * A2) / (B1 + R * B2)


def _numerator(a: np.ndarray, b: np.ndarray, L: int) -> np.ndarray:
    """Numerator coefficients sum_{j<=k} b_j a_{k-j}, k = 0..L, of a Padé form with denominator b."""
    N = b.shape[0] - 1
    out = np.zeros((L + 1, a.shape[1]), dtype=complex)
    for j in range(min(N, L) + 1):
        out[j:] += b[j] * a[: L + 1 - j]
    return out


def _dehoog_series_toeplitz(a: np.ndarray, zs: Sequence[np.ndarray], M_list: Sequence[int],
                            chunk: int = 256) -> list:
    """Same as :func:`_dehoog_series`, with the convergents from Padé solves.

    A_{2M-1}/B_{2M-1} = [M-1/M] and A_{2M-2}/B_{2M-2} = [M-1/M-1], both from
    one bordered LU (:func:`_bordered_pade`). The remainder needs d_{2M-1}
    and d_2M: d_{2M-1} is the difference of the z^1 coefficients of the two
    denominators (B_n - B_{n-1} = d_n z B_{n-2}, B(0) = 1), and
    d_2M = -rho_{2M-1}/rho_{2M-2}, where rho_n is the leading coefficient
    of the residual a(z) B_n(z) - A_n(z) = rho_n z^{n+1} + ... (from
    r_n = r_{n-1} + d_n z r_{n-2}). Entries are processed in chunks to bound
    the memory of the (E, M, M) systems.

    Bordering needs the [M-1/M-1] block to be well conditioned; where the
    Padé table is (nearly) degenerate there and the result is not finite,
    those entries are redone with separate pivoted LU solves of the
    [M-1/M], [M-1/M-1] and [M/M] systems (d_2M from the [M/M] denominator).
    """
    E = a.shape[1]
    out = [np.empty((z.size, E), dtype=complex) for z in zs]
    L = max(M_list) + 1
    all_powers = [z[:, None] ** np.arange(L)[None, :] for z in zs]
    for lo in range(0, E, chunk):
        ac = a[:, lo: lo + chunk]
        for i, M in enumerate(M_list):
            powers, zc = all_powers[i], zs[i][:, None]
            b2, b1 = _bordered_pade(ac, M)
            n1 = _numerator(ac, b1, M - 1)
            n2 = _numerator(ac, b2, M - 1)
            d2M1 = b1[1] - b2[1]
            rho1 = np.einsum("je,je->e", b1, ac[2 * M - np.arange(M + 1)])
            rho2 = np.einsum("je,je->e", b2, ac[2 * M - 1 - np.arange(M)])
            with np.errstate(all="ignore"):
                d2M = -rho1 / rho2
                val = _remainder_sum(n1, b1, n2, b2, d2M1, d2M, powers, zc, M)
            bad = ~np.all(np.isfinite(val), axis=0)
            if np.any(bad):
                ab = ac[:, bad]
                n1, b1 = _pade(ab, M - 1, M)
                n2, b2 = _pade(ab, M - 1, M - 1)
                _, b0 = _pade(ab, M, M)
                with np.errstate(all="ignore"):
                    val[:, bad] = _remainder_sum(n1, b1, n2, b2, b1[1] - b2[1], b0[1] - b1[1],
                                                 powers, zc, M)
            out[i][:, lo: lo + chunk] = val
    return out


def _resolve_M(M, T):
    value = M(T) if callable(M) else M
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    return _check_positive("M", value, integer=True, minimum=4, strict=False)


def dehoog_plan(
    t,
    *,
    M: Union[int, Callable[[float], int]] = 64,
    window_ratio: float = 8.0,
    T_factor: float = 1.25,
    gamma_T: float = 13.0,
    abscissa: float = 0.0,
    real: bool = True,
    algorithm: str = "qd",
    resonance_check: bool = True,
    edges=None,
) -> DeHoogPlan:
    """Plan the de Hoog Bromwich-line samples for the times ``t``.

    Parameters
    ----------
    t : array_like, 1-D
        Positive times.
    M : int or callable
        Number of continued-fraction levels; each window samples 2M+1
        points (4M+1 if not ``real``). A callable receives the window's
        ``T`` and returns M, e.g. ``lambda T: max(64, int(1.3*T*Omega/pi))``
        for originals that oscillate at angular frequency up to ``Omega``.
    window_ratio : float
        Largest ratio t_hi/t_lo of one window, > 1.
    T_factor : float
        Half-period T = T_factor * t_hi; must be > 0.5 (t < 2T).
    gamma_T : float
        gamma*T above the abscissa; the aliasing error is exp(-2 gamma_T).
    abscissa : float
        Real part of the rightmost singularity of F (0 for decaying or
        bounded originals).
    real : bool
        Assume a real original and sample only k >= 0.
    algorithm : {"qd", "toeplitz"}
        How the continued fraction's convergents are found from the samples.
        ``"qd"``: the quotient-difference algorithm in double-double
        arithmetic (the published method; cost about ``M^2`` double-double
        operations per entry, some seconds per window for a 74x74 matrix).
        ``"toeplitz"``: the same Padé convergents from batched LU solves in
        double (about 20 times faster for large matrices, equally accurate in
        the tests). Both use the published remainder.
    resonance_check : bool
        Report ``error = inf`` for entries whose samples show a resonance
        that ``M`` cannot resolve (see the module docstring). Set False if a
        matrix entry's samples rise for another reason and you accept the
        |f_M - f_M'| estimate alone.
    edges : sequence of float, optional
        Explicit window edges e_0 < e_1 < ... (positive), with
        e_0 <= min(t) and e_last >= max(t); window j serves the times in
        (e_j, e_{j+1}] (the first also e_0) and has T = T_factor * e_{j+1}.
        Overrides ``window_ratio``. Windows without times are dropped.

    Returns
    -------
    DeHoogPlan
    """
    t = _check_times(t)
    window_ratio = _check_positive("window_ratio", window_ratio, minimum=1.0)
    T_factor = _check_positive("T_factor", T_factor, minimum=0.5)
    gamma_T = _check_positive("gamma_T", gamma_T, minimum=0.0)
    abscissa = _check_positive("abscissa", abscissa)
    if algorithm not in ("qd", "toeplitz"):
        raise ValueError(f"algorithm must be 'qd' or 'toeplitz', got {algorithm!r}")
    if not callable(M):
        _resolve_M(M, 1.0)
    if edges is None:
        edges, groups = _geometric_windows(t, window_ratio)
    else:
        edges, groups = _explicit_windows(t, edges)
    windows = []
    for j, idx in enumerate(groups):
        if idx.size == 0:
            continue
        t_hi = float(edges[j + 1])
        T = T_factor * t_hi
        Mw = _resolve_M(M, T)
        gamma = abscissa + gamma_T / T
        k = np.arange(2 * Mw + 1) if real else np.arange(-2 * Mw, 2 * Mw + 1)
        windows.append(
            DeHoogWindow(
                t_lo=float(edges[j]), t_hi=t_hi, index=idx,
                s=gamma + 1j * np.pi * k / T, T=T, gamma=gamma,
                M=Mw, M_check=Mw - max(2, Mw // 8),
            )
        )
    return DeHoogPlan(t=t, real=bool(real), windows=tuple(windows), algorithm=algorithm,
                      resonance_check=bool(resonance_check))


def dehoog_combine(plan: DeHoogPlan, Fs) -> InverseResult:
    """Combine samples ``Fs = F(plan.s)`` into ``f(plan.t)`` (de Hoog).

    Parameters
    ----------
    plan : DeHoogPlan
    Fs : array_like or sequence of array_like
        One array of shape ``(len(plan.s),) + trailing`` aligned with
        ``plan.s``, or one array per window aligned with ``window.s``.

    Returns
    -------
    InverseResult
    """
    if not isinstance(plan, DeHoogPlan):
        raise ValueError("plan must be a DeHoogPlan from dehoog_plan()")
    parts = _split_samples(plan, Fs)
    trailing = parts[0].shape[1:]
    dtype = float if plan.real else complex
    values = np.zeros((plan.t.size,) + trailing, dtype=dtype)
    error = np.zeros((plan.t.size,) + trailing)
    flagged = []
    for w, Fw in zip(plan.windows, parts):
        tw = plan.t[w.index]
        Fw = np.asarray(Fw, dtype=complex).reshape(w.s.size, -1)
        z = np.exp(1j * np.pi * tw / w.T)
        if plan.real:
            series = [_guarded_series(Fw, z, w, plan.algorithm, plan.resonance_check)]
        else:
            K = 2 * w.M
            up = Fw[K:].copy()  # k = 0..2M
            down = Fw[K::-1].copy()  # k = 0, -1, .., -2M
            series = [_guarded_series(up, z, w, plan.algorithm, plan.resonance_check),
                      _guarded_series(down, np.conj(z), w, plan.algorithm,
                                      plan.resonance_check)]
        scale = (np.exp(w.gamma * tw) / w.T)[:, None]
        if plan.real:
            (main, check, sub, absum, unresolved, noise), = series
            f_main, f_check = scale * main.real, scale[sub] * check.real
        else:
            (m1, c1, sub, s1, u1, n1), (m2, c2, _, s2, u2, n2) = series
            f_main, f_check = 0.5 * scale * (m1 + m2), 0.5 * scale[sub] * (c1 + c2)
            absum, unresolved, noise = 0.5 * (s1 + s2), u1 | u2, n1 | n2
        alias = np.exp(-2.0 * (w.gamma * w.T)) * (1.0 + 2.0 * w.T / w.t_hi)
        with np.errstate(invalid="ignore"):
            peak = np.max(np.abs(np.nan_to_num(f_main, nan=0.0)), axis=0, keepdims=True)
            # |f_M - f_M'| has zeros in t; take the window's largest
            # difference at series level (before the growth exp(gamma t)),
            # over the check times
            diff = np.abs(f_main[sub] - f_check) / scale[sub]
            diff = scale * np.max(np.nan_to_num(diff, nan=np.inf), axis=0, keepdims=True)
            err = diff + alias * peak + 16 * _EPS * scale * absum[None, :]
            # noise entries: the whole result may be rounding noise
            err = np.where(noise[None, :], np.maximum(err, scale * absum[None, :]), err)
        # an unresolved resonance may be missing from the result entirely,
        # which then carries no information about its size: say "unknown"
        err = np.where(unresolved[None, :], np.inf, err)
        err = np.where(np.isfinite(f_main), err, np.inf)
        flagged.append(bool(np.any(unresolved)))
        values[w.index] = f_main.reshape((tw.size,) + trailing)
        error[w.index] = err.reshape((tw.size,) + trailing)
    w0 = plan.windows[-1]
    params = MappingProxyType({
        "windows": len(plan.windows),
        "nodes_per_window": tuple(w.s.size for w in plan.windows),
        "M": tuple(w.M for w in plan.windows),
        "M_check": tuple(w.M_check for w in plan.windows),
        "T": tuple(w.T for w in plan.windows),
        "gamma_T": w0.gamma * w0.T,
        "window_ratio": w0.t_hi / w0.t_lo,
        "real": plan.real,
        "algorithm": plan.algorithm,
        "unresolved_resonance": tuple(flagged),
    })
    return InverseResult(t=plan.t, values=values, error=error, method="dehoog", params=params)


def _second_check(M):
    return max(2, M - max(4, M // 4))


def _dead_resonance(mag, k_peak, w, candidates):
    """True for candidate entries whose resonance has died out before the window starts.

    A pole at s_p = sigma + i*omega next to the line Re s = gamma makes |a_k|
    a peak r/|d + i x| with d = gamma - sigma, x = pi k/T - omega, whose
    half-width at 1/sqrt(2) of its height is d. From the peak (the first
    local maximum at or after the largest rise) the narrower measured side
    gives d (too narrow a d errs towards "alive"), hence sigma, and the
    resonance contributes at most r*exp(sigma*t_lo), r = |a_peak| d, to the
    window. It is dead if that is below NOISE_FLOOR times the largest
    sample of the window times pi/T (the size of one sample's contribution).
    A branch point (|a| ~ |d + i x|^(-1/2)) gives d about 1.7 times too big,
    still alive for J0 at t >= 25 with T = 250. Entries whose peak has no
    measurable side stay flagged.
    """
    K = mag.shape[0]
    dead = np.zeros(mag.shape[1], dtype=bool)
    level = NOISE_FLOOR * float(mag.max()) * np.pi / w.T
    for e in np.flatnonzero(candidates):
        col = mag[:, e]
        p = int(k_peak[e])
        while p + 1 < K and col[p + 1] >= col[p]:
            p += 1
        half = col[p] / np.sqrt(2.0)
        left = np.flatnonzero(col[:p] <= half)
        right = np.flatnonzero(col[p + 1:] <= half)
        widths = []
        if left.size:
            widths.append(p - left[-1])
        if right.size:
            widths.append(right[0] + 1)
        if not widths:
            continue
        d = np.pi * min(widths) / w.T
        sigma = w.gamma - d
        dead[e] = col[p] * d * math.exp(min(sigma * w.t_lo, 0.0)) <= level and sigma < 0
    return dead


def _guarded_series(a, z, w, algorithm, check_resonance=True):
    """Main and check accelerated sums for one window, sum|a_k| and a flag.

    Entries whose samples are all zero are skipped (zero result): the QD
    quotients a_{k+1}/a_k would be 0/0 there.

    The flag marks entries whose samples show a resonance the continued
    fraction cannot follow: |a_k| rises to 1.5 times its running minimum or
    more, with the largest rise at some k > 0.8 M. (A gentle rise, as the
    lattice's strongly damped band edge gives, is not flagged.) A singularity
    near i*omega shows up as such a rise at k = omega*T/pi, the number of
    oscillations per period 2T; the [M/M] Padé approximants then all
    converge to the same wrong, non-oscillating value, so |f_M - f_M'|
    alone would be silently small.

    Entries of a matrix-valued F whose samples all lie below
    ``NOISE_FLOOR`` times the largest sample of any entry in the window are
    rounding noise of the matrix computation (e.g. a lattice kernel between
    particles a wave has not yet connected): their |a_k| rise and fall at
    random, so they are not flagged (that was a false positive), and the
    returned ``noise`` mask makes the caller bound their error by the whole
    Fourier sum, sum|a_k|, instead.
    """
    a = a.copy()
    a[0] = 0.5 * a[0]
    mag = np.abs(a)
    absum = np.sum(mag, axis=0)
    live = absum > 0
    entry_max = np.max(mag, axis=0)
    noise = live & (entry_max <= NOISE_FLOOR * (entry_max.max() if entry_max.size else 0.0))
    # a_0 was halved, so the running minimum starts at k = 1
    running_min = np.minimum.accumulate(mag[1:], axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rise = mag[2:] / running_min[:-1]  # k = 2..2M
    rise = np.nan_to_num(rise, nan=np.inf)
    k_peak = 2 + np.argmax(rise, axis=0)
    # the peak must also be among the largest samples: a rise after a
    # cancellation zero of an off-diagonal entry is not a resonance
    peak_mag = np.take_along_axis(mag, k_peak[None, :], axis=0)[0]
    prominent = peak_mag >= 0.5 * np.max(mag[1:], axis=0)
    # a peak at the rounding level of the window (the noise tail of a small entry) is no resonance
    significant = peak_mag > NOISE_FLOOR * (float(mag.max()) if mag.size else 0.0)
    rising = (live & ~noise & significant & (np.max(rise, axis=0) >= 1.5) & (k_peak > 0.8 * w.M)
              & check_resonance)
    # ... or stand out locally: a resonance on top of a larger low-frequency background (a branch
    # point at s = 0, say) is not among the largest samples, but it rises to 1.5 times or more the
    # level the samples had before the dip that precedes it; a recovery after a cancellation zero
    # only returns to the trend, which is lower than before the dip.
    for e in np.flatnonzero(rising & ~prominent):
        col, p = mag[:, e], int(k_peak[e])
        while p + 1 < col.size and col[p + 1] >= col[p]:
            p += 1
        lo = max(1, p // 2)
        dip = lo + int(np.argmin(col[lo: p + 1]))
        if dip > lo and col[p] >= 1.5 * np.max(col[lo: dip]):
            prominent[e] = True
    unresolved = rising & prominent
    if np.any(unresolved):
        unresolved &= ~_dead_resonance(mag, k_peak, w, unresolved)
    main = np.zeros((z.size, a.shape[1]), dtype=complex)
    sub = _check_times_index(z.size)
    check = np.zeros((sub.size, a.shape[1]), dtype=complex)
    if np.any(live):
        with np.errstate(all="ignore"):
            series = _dehoog_series if algorithm == "qd" else _dehoog_series_toeplitz
            # two checks: Padé values are erratic in M when M is too small,
            # and one lucky coincidence of f_M and f_M' must not hide that
            zs = z[sub]
            m, c1, c2 = series(a[:, live], [z, zs, zs], [w.M, w.M_check, _second_check(w.M)])
        main[:, live] = m
        ms = m[sub]
        check[:, live] = np.where(np.abs(c1 - ms) >= np.abs(c2 - ms), c1, c2)
    return main, check, sub, absum, unresolved, noise


#: The check approximants are evaluated at no more than this many times per window.
CHECK_TIMES = 128


def _check_times_index(nt: int) -> np.ndarray:
    """Every k-th time of a window (and its last), at most about CHECK_TIMES of them.

    The estimate takes the largest |f_M - f_M'| over the window, and the
    difference varies on the scale of the original's oscillations, which a
    window's 128 evenly spread times resolve; evaluating the two check
    approximants at every time would triple the cost for long windows.
    """
    stride = max(1, math.ceil(nt / CHECK_TIMES))
    idx = np.arange(0, nt, stride)
    if idx[-1] != nt - 1:
        idx = np.append(idx, nt - 1)
    return idx


def dehoog(F: Callable, t, **options) -> InverseResult:
    """Inverse Laplace transform by de Hoog, Knight & Stokes (1982).

    ``F`` is called once per window with its 2M+1 Bromwich-line nodes.
    Options are those of :func:`dehoog_plan`. Safe for singularities
    anywhere in ``Re s <= abscissa``.

    Examples
    --------
    >>> r = dehoog(lambda s: 1 / (s + 1), [1.0])
    >>> print(f"{r.values[0]:.10f}")  # exp(-1)
    0.3678794412
    >>> bool(r.error[0] < 1e-9)
    True
    """
    plan = dehoog_plan(t, **options)
    return dehoog_combine(plan, [_evaluate(F, w.s) for w in plan.windows])


def dehoog_adaptive(
    F: Callable,
    t,
    *,
    tol: float = 1e-8,
    M: Union[int, Callable[[float], int]] = 64,
    M_max: int = 512,
    growth: float = 1.5,
    groups: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    batch: int | None = None,
    **options,
) -> InverseResult:
    """de Hoog with each window's M raised until its error estimate meets ``tol``.

    The windows are planned up front (``options`` are those of
    :func:`dehoog_plan`: ``edges`` or ``window_ratio``, ``T_factor``,
    ``gamma_T``, ``abscissa``, ``real``, ``algorithm``,
    ``resonance_check``); ``M`` (an int or a callable of T) is each
    window's first M. Raising a window's M to M' keeps its T and gamma, so
    the nodes ``k <= 2M`` are reused and ``F`` is called only on the new
    nodes ``2M < k <= 2M'``: every node is evaluated once.

    The tolerance is relative: ``scale`` is the largest ``|f|`` over all
    times and entries, or, with ``groups = g``, over all times and all
    entries with the same index along trailing axis ``g`` (e.g. three
    kernels stacked along trailing axis 0, each judged against its own
    size). After a first pass over all windows, a window is refined
    (``M <- min(M_max, ceil(growth*M))``) while its largest
    ``error/scale`` exceeds ``tol``, ``M < M_max`` and the previous step
    reduced it at least twofold; a step that does not (the estimate has
    reached its floor: aliasing, rounding or sample noise, which more
    terms cannot remove) ends that window's refinement, and the better of
    the last two results is kept.

    ``progress(done, total)`` is called after every call of ``F`` and after
    every window's combination, in units of nodes: each sampled node counts
    one, and combining a window counts as many as it has nodes (so the
    combination, often the larger cost for matrices, also moves a progress
    bar). ``total`` grows when a window is refined; at the end
    ``done == total``. ``batch`` limits the nodes per call of ``F``
    (default: all new nodes of a window at once).

    Returns an :class:`InverseResult` whose ``params`` add ``tol``,
    ``scale``, ``estimate`` (the largest ``error/scale``), ``reached``
    (``estimate <= tol``), ``refinements`` per window and ``nodes`` (the
    number of distinct samples of ``F``).
    """
    tol = _check_positive("tol", tol, minimum=0.0)
    M_max = _check_positive("M_max", M_max, integer=True, minimum=4, strict=False)
    growth = _check_positive("growth", growth, minimum=1.0)
    plan = dehoog_plan(t, M=M, **options)
    real = plan.real
    state = {"done": 0, "total": 2 * plan.n_nodes}

    def report(units):
        state["done"] += units
        if progress is not None:
            progress(state["done"], state["total"])

    def nodes(w, Mw):
        k = np.arange(2 * Mw + 1) if real else np.arange(-2 * Mw, 2 * Mw + 1)
        return k, w.gamma + 1j * np.pi * k / w.T

    if batch is not None:
        batch = _check_positive("batch", batch, integer=True, minimum=1, strict=False)

    def sample(ks, s):
        step = s.size if batch is None else batch
        parts = []
        for lo in range(0, s.size, step):
            parts.append(_evaluate(F, s[lo: lo + step]))
            report(parts[-1].shape[0])
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    tw_all = plan.t
    cache = []      # per window: (k array, samples aligned with k)
    results = []    # per window: (M, values, error)

    def combine_window(j, Mw):
        w = plan.windows[j]
        k_have, F_have = cache[j]
        k_need, s_need = nodes(w, Mw)
        missing = ~np.isin(k_need, k_have)
        if np.any(missing):
            new = sample(k_need[missing], s_need[missing])
            k_have = np.concatenate([k_have, k_need[missing]])
            F_have = np.concatenate([F_have, new]) if F_have is not None else new
            order = np.argsort(k_have)
            k_have, F_have = k_have[order], F_have[order]
            cache[j] = (k_have, F_have)
        pos = np.searchsorted(k_have, k_need)
        win = DeHoogWindow(t_lo=w.t_lo, t_hi=w.t_hi, index=np.arange(w.index.size), s=s_need,
                           T=w.T, gamma=w.gamma, M=Mw, M_check=Mw - max(2, Mw // 8))
        sub = DeHoogPlan(t=tw_all[w.index], real=real, windows=(win,), algorithm=plan.algorithm,
                         resonance_check=plan.resonance_check)
        r = dehoog_combine(sub, F_have[pos])
        report(s_need.size)
        return r, bool(r.params["unresolved_resonance"][0])

    for j, w in enumerate(plan.windows):
        cache.append((np.zeros(0, dtype=np.int64), None))
    flagged = []
    for j, w in enumerate(plan.windows):
        r, flag = combine_window(j, w.M)
        results.append((w.M, r.values, r.error))
        flagged.append(flag)
    trailing = results[0][1].shape[1:]

    def scale_of(values_list):
        mags = [np.abs(v) for v in values_list]
        if groups is None:
            s = max(float(np.max(m)) if m.size else 0.0 for m in mags)
            return np.asarray(s if s > 0 else 1.0)
        g = int(groups)
        if not 0 <= g < len(trailing):
            raise ValueError(f"groups = {groups!r} is not a trailing axis of F's values {trailing}")
        axes = tuple(i for i in range(1 + len(trailing)) if i != g + 1)
        s = np.max([np.max(m, axis=axes) for m in mags], axis=0)
        s = np.where(s > 0, s, 1.0)
        shape = [1] * (1 + len(trailing))
        shape[g + 1] = s.size
        return s.reshape(shape)

    scale = scale_of([v for _, v, _ in results])

    def estimate(err):
        return float(np.max(err / scale)) if err.size else 0.0

    refinements = [0] * len(plan.windows)
    for j in range(len(plan.windows)):
        Mw, vals, err = results[j]
        est = estimate(err)
        M_try = Mw
        while est > tol and M_try < M_max:
            M_new = min(M_max, max(M_try + 1, math.ceil(growth * M_try)))
            state["total"] += (2 if real else 4) * (M_new - M_try) + (2 * M_new + 1 if real else 4 * M_new + 1)
            M_try = M_new
            r, flag = combine_window(j, M_new)
            refinements[j] += 1
            est_new = estimate(r.error)
            unknown = not math.isfinite(est)        # no estimate yet: keep refining
            improved = est_new <= 0.5 * est
            if est_new < est or unknown:
                Mw, vals, err, est = M_new, r.values, r.error, est_new
                flagged[j] = flag
            if not improved and not unknown:
                break
        results[j] = (Mw, vals, err)

    values = np.zeros((tw_all.size,) + trailing, dtype=float if real else complex)
    error = np.zeros((tw_all.size,) + trailing)
    for w, (_, vals, err) in zip(plan.windows, results):
        values[w.index] = vals
        error[w.index] = err
    scale = scale_of([values])
    est = estimate(error)
    w0 = plan.windows[-1]
    params = MappingProxyType({
        "windows": len(plan.windows),
        "edges": tuple((w.t_lo, w.t_hi) for w in plan.windows),
        "nodes_per_window": tuple(int(c[0].size) for c in cache),
        "nodes": int(sum(c[0].size for c in cache)),
        "M": tuple(r[0] for r in results),
        "M_check": tuple(r[0] - max(2, r[0] // 8) for r in results),
        "T": tuple(w.T for w in plan.windows),
        "gamma_T": w0.gamma * w0.T,
        "real": real,
        "algorithm": plan.algorithm,
        "unresolved_resonance": tuple(flagged),
        "tol": tol,
        "scale": tuple(np.ravel(scale).tolist()),
        "estimate": est,
        "reached": bool(est <= tol),
        "refinements": tuple(refinements),
    })
    return InverseResult(t=tw_all, values=values, error=error, method="dehoog", params=params)
