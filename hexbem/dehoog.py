"""The de Hoog, Knight & Stokes inverse Laplace transform: plan (the Bromwich-line samples per window),
combine with its error estimate and guards, and the adaptive driver. See :mod:`hexbem.ilt`.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Callable, Union

import numpy as np

from .dehoog_series import _dehoog_series, _dehoog_series_toeplitz
from .ilt_plan import (_EPS, DeHoogPlan, DeHoogWindow, InverseResult, _check_positive, _check_times, _combine_start,
                       _evaluate, _explicit_windows, _geometric_windows)

#: Entries whose de Hoog samples all lie below this fraction of the window's
#: largest sample are treated as rounding noise (see :func:`_guarded_series`).
NOISE_FLOOR = 1e-13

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
    parts, values, error = _combine_start(plan, Fs, DeHoogPlan, "dehoog_plan")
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
        values[w.index] = f_main.reshape((tw.size,) + values.shape[1:])
        error[w.index] = err.reshape((tw.size,) + values.shape[1:])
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
