"""Talbot's method on the Weideman–Trefethen hyperbola: plan (the contour nodes per window) and combine.

See :mod:`hexbem.ilt` for when to use it and its measured accuracy.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Callable

import numpy as np

from .ilt_plan import (_EPS, InverseResult, TalbotPlan, TalbotWindow, _check_positive, _check_times, _combine_start,
                       _evaluate, _geometric_windows)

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
    parts, values, error = _combine_start(plan, Fs, TalbotPlan, "talbot_plan")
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
        values[w.index] = main.reshape((tw.size,) + values.shape[1:])
        error[w.index] = err.reshape((tw.size,) + values.shape[1:])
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


