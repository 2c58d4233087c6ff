r"""The far field's time-domain compliance kernels β(t), β̇(t), β̈(t) on Γ, with error estimates.

The boundary equation (Eqs. 45–46, :mod:`hexbem.convolution`) needs, on the uniform grid
t_j = j·dt, j = 0..J (J = ceil(t_end/dt)),

    β(t) = L⁻¹[β(s)],   β̇(t) = L⁻¹[s β(s)],   β̈(t) = L⁻¹[s² β(s) − M_F⁻¹],

each an (n, n) matrix, n = 2(3N+1), in the canonical Γ order (hexbem.conventions §2). Everything is
dimensionless (hexbem.conventions §1). :func:`compute_kernel` computes them; :mod:`hexbem.kernelstore` stores them as netCDF and keeps them
in the far-field store (:mod:`hexbem.cache`), which every case shares.

Method
------
*Samples.* By the correspondence principle (hexbem.conventions §4) β(s) = β0(w)/(1+2ζs) with
w = −s²/(1+2ζs), so the three transforms are

    β(s) = β0(w)/(1+2ζs),   sβ(s) = s β0(w)/(1+2ζs),   s²β(s) − M_F⁻¹ = −w β0(w) − M_F⁻¹,

the last one exactly (s²/(1+2ζs) = −w), without forming s² or dividing by 1+2ζs. β0 is evaluated
once per node and serves all three kernels, every refinement step and the checks. Only the upper
triangle (n(n+1)/2 entries) is transformed; β is symmetric (reciprocity), so the lower triangle is
its mirror.

*No cancellation at large |s|.* −wβ0 − M_F⁻¹ is O(1/w) while each term is O(1): from β0 computed
to relative accuracy ε the difference has absolute error ≈ ε|M_F⁻¹|, i.e. relative ε|w|
(measured: 4e-13 at w = −1000), and de Hoog multiplies sample errors by up to e^{γt}/T·Σ_k.
For |w| ≥ :data:`W_SERIES` the samples therefore come from the high-frequency (moment) series of
the far field's Γ-block resolvent instead,

    β0(w) = −Σ_{j≥0} m_j / w^{j+1},   −wβ0(w) − M_F⁻¹ = Σ_{j≥1} m_j / w^j,
    m_j = [(M⁻¹K)^j M⁻¹]_ΓΓ  (far-field triangles, undamped),

which has no cancellation (m_0 = M_F⁻¹ drops out analytically). m_j involves only particles within
j/2 hops of Γ, so a finite far field with a fixed edge L ≥ N + j/2 + 2 gives them exactly
(sparse products). The series converges for |w| > 2.05 (the far field's spectrum, including its
Γ-localised modes, :data:`hexbem.greens.W_MAX_INTERFACE`); at |w| ≥ 16 the ratio is ≤ 0.13 and
:data:`N_MOMENTS` = 40 terms leave < 1e-30. Measured against :func:`hexbem.boundary.compliance0`:
≤ 6e-16 relative in β0 at |w| ≥ 40. Below W_SERIES, β0 comes from
:func:`hexbem.boundary.interface_solution` with quadrature tolerance ``beta_tol`` (1e-12), and
the cancellation costs at most a factor |w| ≤ 16.

*Inverse transform.* de Hoog, Knight & Stokes on the Bromwich line (:func:`hexbem.ilt.dehoog_adaptive`
with ``algorithm="toeplitz"``): β(s) is singular on an arc through s = 0 in Re s ≤ 0 and at
Γ-localised poles near s ≈ −0.40 ± 1.36i (ζ = 0.2), which excludes Talbot contours over the whole
range (see :func:`compute_kernel`). The windows are planned up front (:func:`window_edges`): ratio 4
for windows ending by t = 64, ratio 2 beyond, starting at t = dt (N = 8 to t = 100: 6 windows,
N = 12 to t = 200: 7), with T = 1.25 t_hi and γT = 13. The first M of a window is
``max(64, ceil(0.57 T))``: every singularity of β(s) is the image of a real w ∈ [0, 2.05], so
|Im s| ≤ √2.05 = 1.432, and 0.57 T puts that frequency at k = 1.432 T/π ≤ 0.8 M, where the Padé
acceleration resolves it (the J0-calibrated rule of :mod:`hexbem.ilt`) and where the resonance check
does not look; with fewer terms a resonance beyond k = M can go unnoticed by every estimate built
from the samples (hexbem.ilt, Limits). Only windows with T > 112 (t ≥ 90) are affected.
:func:`hexbem.ilt.dehoog_adaptive` then raises a window's M (×1.5, reusing its nodes) while any
kernel's estimate exceeds ``tol``. Measured: no window needed it for N = 4, 8, 12 at tol = 1e-8.

*Error estimate.* Per entry and time, from the samples themselves (:mod:`hexbem.ilt`): the largest
of |f_M − f_M'| over the window for two reduced resolutions M' = M − M/8 and M − M/4 (so the result
at M is judged by resolutions up to 25 % coarser; measured pessimistic by 10–100× against mpmath
and the finite far field, see tests/test_kernel.py), plus the
aliasing term e^{−2γT}(1 + 2T/t_hi) max|f| and a rounding term. Reported per kernel as max abs error
/ max |kernel|; ``error`` is the one of β̈. The samples' own error (the quadrature over θ at
``beta_tol`` = 1e-12) was measured separately: changing ``beta_tol`` from 1e-12 to 1e-8 changes
β̈ by ≤ 3e-11 of max|β̈| (N = 4), well inside the estimate.

*t = 0.* The grid starts at t_0 = 0, where the kernels are set analytically: β(0) = 0,
β̇(0) = M_F⁻¹ (diag of 1/far-field mass, interleaved), and β̈(0⁺) = lim s(s²β − M_F⁻¹) =
−2ζ m_1 = −2ζ M_F⁻¹ K_F,ΓΓ M_F⁻¹ (K_F,ΓΓ the far-field triangles' stiffness on Γ); this follows
from s m_1/w → −2ζ m_1 and s m_j/w^j → 0 for j ≥ 2 (and is checked against the direct compliance
by Richardson extrapolation in s in tests/test_kernel.py). Every run records checks in
``params["checks"]`` (relative to each kernel's max):

* ``high_s_series``: the moment series against :func:`hexbem.boundary.compliance0` at w = −64 − 32i
  (measured 5e-16);
* ``short_time_series_*``: the inverse transforms on 0 < t ≤ 1 against the kernels' Taylor series
  from the moments (:meth:`MomentSeries.taylor`, whose t = 0 values are exactly 0, M_F⁻¹ and
  −2ζ m_1; measured ≤ 7e-12);
* ``extrapolated_t0_*``: the inverse transforms at t = dt..6dt extrapolated to t = 0 against the
  t = 0 values (limited by the extrapolation, ∝ dt⁶: measured 2e-8..5e-8 at dt = 0.05);
  ``beta_dot0_minus_inverse_far_mass`` is the one of β̇, i.e. "L⁻¹[sβ](t) → M_F⁻¹ as t → 0".

Cost (validation/bench_kernel.py, this 2-core machine under a load average of 3, OPENBLAS_NUM_THREADS=1)
---------------------------------------------------------------------------------------------------
N = 8 to t = 100: 790 nodes (319 direct), 28 s wall / 14 s CPU (sampling 4.5 s, inverse transform
23 s), estimate 3.5e-9 of max|β̈|. N = 12 to t = 200: 1079 nodes (608 direct), 75 s wall / 54 s CPU
(12.5 s + 62 s), estimate 1.4e-9. The inverse transform is dominated by the batched LU solves
(about M³ per entry and level; numpy holds the GIL there, so threads do not help). With more than
one BLAS thread on a loaded machine a 215x215 solve was measured 90x slower: pin
OPENBLAS_NUM_THREADS=1 (the CLI and the tests do).

Example
-------
>>> r = compute_kernel(1, t_end=2.0, dt=0.1)
>>> r.kernel.beta.shape, bool(r.error < 1e-8)
((21, 8, 8), True)
"""

from __future__ import annotations

import hashlib
import json
import math
import time as _time
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from . import boundary as bd
from .boundary import inverse_far_mass
from . import geometry as geo
from . import greens as gr
from . import ilt
from .convolution import SampledKernel
from .farfield import far_field_patch

__all__ = ["KERNEL_CODE_VERSION", "KernelResult", "compute_kernel", "kernel_hash", "window_edges", "MomentSeries"]

#: Bumped whenever the numerics of the kernel change (part of :func:`kernel_hash`).
KERNEL_CODE_VERSION = "kernel-1 (de Hoog toeplitz, moment series |w|>=16, ratio 4/2 windows)"
#: |w| above which β0 and −wβ0 − M_F⁻¹ come from the moment series (no cancellation).
W_SERIES = 16.0
#: Moments m_0..m_N_MOMENTS of the far field's Γ-block resolvent.
N_MOMENTS = 40
#: Names of the three kernels, in the order of the transforms.
KERNELS = ("beta", "beta_dot", "beta_ddot")

_LONG_NAMES = {
    "beta": "far-field compliance kernel beta(t) on Gamma (inverse Laplace transform of beta(s))",
    "beta_dot": "time derivative of the compliance kernel, inverse Laplace transform of s beta(s)",
    "beta_ddot": "convolution kernel beta_ddot(t), inverse Laplace transform of s^2 beta(s) - M_F^-1",
}

#: Default options of :func:`compute_kernel` (all part of the hash).
DEFAULT_OPTIONS = MappingProxyType({
    "M": 64,            # first M of a window: max(M, ceil(M_per_T * T))
    "M_per_T": 0.57,
    "M_max": 384,
    "growth": 1.5,
    "gamma_T": 13.0,
    "T_factor": 1.25,
    "ratio_early": 4.0,
    "ratio_late": 2.0,
    "t_switch": 64.0,
    "beta_tol": 1e-12,
    "w_series": W_SERIES,
})


# ---------------------------------------------------------------------------------------------
# The high-frequency (moment) series
# ---------------------------------------------------------------------------------------------

class MomentSeries:
    """Moments m_j = [(M⁻¹K)^j M⁻¹]_ΓΓ of the undamped far field (with its cavity), j = 0..n_moments.

    β0(w) = −Σ m_j / w^{j+1} for |w| > 2.05. ``K_gamma`` is the far-field stiffness on Γ (K_F,ΓΓ)
    and ``m[1] = M_F⁻¹ K_F,ΓΓ M_F⁻¹``.

    >>> ms = MomentSeries(1)
    >>> bool(np.allclose(ms.beta0(-50.0), bd.compliance0(-50.0, 1), rtol=0, atol=1e-15))
    True
    """

    def __init__(self, N: int, n_moments: int = N_MOMENTS):
        N = geo._check_dimension(N)
        # A patch reaching n_moments/2 + 2 rows past Γ: the j-th moment only sees j/2 rows, so the
        # truncation does not enter the moments used.
        K, m_patch, n = far_field_patch(N, N + n_moments // 2 + 2)
        minv = 1.0 / m_patch
        V = np.zeros((len(minv), n))
        V[np.arange(n), np.arange(n)] = minv[:n]
        m = [V[:n].copy()]
        for _ in range(n_moments):
            V = minv[:, None] * (K @ V)
            m.append(V[:n].copy())
        self.N = N
        self.m = np.array(m)                       # (n_moments + 1, n, n)
        self.m = 0.5 * (self.m + self.m.transpose(0, 2, 1))
        # m_0 is M_F⁻¹ by construction; use the exact reciprocals of far_field_masses
        self.m[0] = np.diag(inverse_far_mass(N))
        self.K_gamma = K[:n, :n].toarray()
        self.n_moments = n_moments

    def _powers(self, w):
        w = np.asarray(w, dtype=complex).ravel()
        if np.any(np.abs(w) <= 4.0):
            raise ValueError("the moment series needs |w| > 4 (it converges for |w| > 2.05)")
        return (1.0 / w)[:, None] ** np.arange(self.n_moments + 2)[None, :]   # (P, J+2): w^-j

    def beta0(self, w) -> np.ndarray:
        """β0(w) = −Σ_j m_j w^{−(j+1)}, shape (P, n, n)."""
        p = self._powers(w)
        return -np.einsum("pj,jab->pab", p[:, 1:], self.m)

    def s2beta_minus(self, w) -> np.ndarray:
        """−wβ0(w) − M_F⁻¹ = Σ_{j≥1} m_j w^{−j}, shape (P, n, n)."""
        p = self._powers(w)
        return np.einsum("pj,jab->pab", p[:, 1: self.n_moments + 1], self.m[1:])

    def taylor(self, t, zeta: float):
        """Short-time series of (β, β̇, β̈)(t) from the moments, each (len(t), n, n).

        With 1/w = −(1+2ζs)/s², β(s) = β0(w)/(1+2ζs) = Σ_j (−1)^j m_j (1+2ζs)^j / s^{2j+2}, so
        β(t) = Σ_j Σ_{k≤j} (−1)^j C(j,k) (2ζ)^k m_j t^{p}/p!, p = 2j+1−k (an entire series; the
        derivatives lower p). Accurate to rounding for t ≲ 2 with the default 40 moments; used to
        check the inverse transforms at short times (it shares only the moments with them).
        """
        t = np.asarray(t, dtype=float).ravel()
        out = [np.zeros((t.size,) + self.m.shape[1:]) for _ in range(3)]
        for j in range(self.n_moments + 1):
            for k in range(j + 1):
                c = (-1) ** j * math.comb(j, k) * (2.0 * zeta) ** k
                if c == 0.0:
                    continue
                p = 2 * j + 1 - k
                for d in range(3):
                    q = p - d
                    if q < 0:
                        continue
                    coef = c * np.exp(q * np.log(np.maximum(t, 1e-300)) - math.lgamma(q + 1)) if q > 0 \
                        else np.full(t.size, c)
                    out[d] += coef[:, None, None] * self.m[j]
        return tuple(out)

    def tail(self, w) -> np.ndarray:
        """Size of the first omitted term relative to the leading one, per w."""
        w = np.abs(np.asarray(w, dtype=complex).ravel())
        mm = np.abs(self.m).max(axis=(1, 2))
        return (mm[-1] / w ** self.n_moments) / (mm[1] / w)


# ---------------------------------------------------------------------------------------------
# Samples of the three transforms, once per node
# ---------------------------------------------------------------------------------------------

class _Samples:
    """F(s) → (P, 3, E): upper triangles of β(s), sβ(s), s²β(s) − M_F⁻¹, from one β0 per node.

    ``cache`` maps w (complex) to the upper triangle of β0(w) (direct nodes only); the series nodes
    are cheap. Timing and counts are accumulated for the report.
    """

    def __init__(self, N, zeta, beta_tol, w_series, moments: MomentSeries, cache=None):
        self.N, self.zeta, self.beta_tol, self.w_series = N, zeta, beta_tol, w_series
        self.moments = moments
        n = moments.m.shape[1]
        self.iu = np.triu_indices(n)
        self.minv = inverse_far_mass(N)
        self.cache = {} if cache is None else cache
        self.seconds = 0.0
        self.direct = 0
        self.series = 0
        self.max_tail = 0.0

    def beta0_upper(self, w: np.ndarray):
        """Upper triangles of β0(w) and of −wβ0 − M_F⁻¹, each (P, E)."""
        w = np.asarray(w, dtype=complex)
        E = self.iu[0].size
        b0 = np.empty((w.size, E), dtype=complex)
        d = np.empty((w.size, E), dtype=complex)
        big = np.abs(w) >= self.w_series
        if np.any(big):
            ms = self.moments
            self.max_tail = max(self.max_tail, float(ms.tail(w[big]).max()))
            b0[big] = ms.beta0(w[big])[:, self.iu[0], self.iu[1]]
            d[big] = ms.s2beta_minus(w[big])[:, self.iu[0], self.iu[1]]
            self.series += int(big.sum())
        for i in np.flatnonzero(~big):
            key = complex(w[i])
            if key not in self.cache:
                B = bd.interface_solution(key, self.N, self.beta_tol).beta
                B = 0.5 * (B + B.T)
                self.cache[key] = B[self.iu]
                self.direct += 1
            b0[i] = self.cache[key]
            d[i] = -key * b0[i] - self.minv[self.iu[0]] * (self.iu[0] == self.iu[1])
        return b0, d

    def __call__(self, s: np.ndarray) -> np.ndarray:
        t0 = _time.perf_counter()
        s = np.asarray(s, dtype=complex)
        k = 1.0 + 2.0 * self.zeta * s
        w = -(s * s) / k
        b0, d = self.beta0_upper(w)
        out = np.empty((s.size, 3, b0.shape[1]), dtype=complex)
        out[:, 0] = b0 / k[:, None]
        out[:, 1] = out[:, 0] * s[:, None]
        out[:, 2] = d
        self.seconds += _time.perf_counter() - t0
        return out


# ---------------------------------------------------------------------------------------------
# Windows and results
# ---------------------------------------------------------------------------------------------

def window_edges(t_min: float, t_max: float, ratio_early: float = 4.0, ratio_late: float = 2.0,
                 t_switch: float = 64.0) -> np.ndarray:
    """de Hoog window edges for [t_min, t_max]: ratio ``ratio_early`` for windows ending by ``t_switch``, then ``ratio_late``.

    A last window shorter than a quarter of its ratio's span is merged into the previous one.

    >>> window_edges(0.05, 200.0).round(2).tolist()
    [0.05, 0.2, 0.8, 3.2, 12.8, 51.2, 102.4, 200.0]
    """
    edges = [float(t_min)]
    while edges[-1] < t_max * (1 - 1e-12):
        nxt = edges[-1] * ratio_early
        if nxt > t_switch * (1 + 1e-12):
            nxt = edges[-1] * ratio_late
        edges.append(min(nxt, float(t_max)))
    if len(edges) > 2 and edges[-1] / edges[-2] < 1.25:
        edges.pop(-2)
    if len(edges) == 1:
        edges.append(float(t_max) * (1 + 1e-12))
    return np.asarray(edges)


@dataclass(frozen=True, eq=False)
class KernelResult:
    """The sampled kernels with their error estimates and provenance.

    Attributes
    ----------
    kernel : SampledKernel
        β, β̇, β̈ on t_j = j·dt, j = 0..J, each (J+1, n, n) float64, canonical Γ order.
    error : float
        Estimated max abs error of β̈ over 0 < t ≤ t_end, relative to max|β̈|.
    errors : mapping
        The same for each kernel: ``{"beta": …, "beta_dot": …, "beta_ddot": …}``.
    error_history : mapping
        Per kernel, the estimated abs error per time (max over entries), shape (J+1,); 0 at t = 0.
    method : str
        "dehoog".
    params : mapping
        N, zeta, t_end, dt, tol, options, kernel_hash, windows, M per window, nodes, refinements,
        timings (``time_beta``: sampling, ``time_combine``: inverse transform), checks.
    wall_time : float
        Seconds for the computation (0 for a loaded kernel; see ``params["wall_time_computed"]``).
    """

    kernel: SampledKernel
    error: float
    errors: Mapping
    error_history: Mapping
    method: str
    params: Mapping
    wall_time: float

    @property
    def t(self) -> np.ndarray:
        return self.kernel.dt * np.arange(len(self.kernel.beta))

    @property
    def N(self) -> int:
        return int(self.params["N"])

    @property
    def kernel_hash(self) -> str:
        return str(self.params["kernel_hash"])

    def sliced(self, t_end: float) -> "KernelResult":
        """The same kernel on 0..ceil(t_end/dt)·dt, with its error estimates over that range."""
        J = _grid_points(t_end, self.kernel.dt)
        if J + 1 > len(self.kernel.beta):
            raise ValueError(f"kernel reaches t = {self.kernel.t_max:g}, not {t_end:g}")
        k = self.kernel
        ker = SampledKernel(dt=k.dt, beta=k.beta[: J + 1], beta_dot=k.beta_dot[: J + 1],
                            beta_ddot=k.beta_ddot[: J + 1])
        hist = {name: np.asarray(v)[: J + 1] for name, v in self.error_history.items()}
        errors = {name: _relative(hist[name], getattr(ker, name)) for name in KERNELS}
        params = dict(self.params)
        params["t_end"] = float(t_end)
        return KernelResult(kernel=ker, error=errors["beta_ddot"], errors=MappingProxyType(errors),
                            error_history=MappingProxyType(hist), method=self.method,
                            params=MappingProxyType(params), wall_time=self.wall_time)


def _relative(hist, arr) -> float:
    peak = float(np.abs(arr).max())
    return float(np.max(hist)) / (peak if peak > 0 else 1.0)


def _grid_points(t_end: float, dt: float) -> int:
    return max(1, int(math.ceil(float(t_end) / float(dt) - 1e-9)))


def _check_inputs(N, zeta, t_end, dt, tol, method):
    N = geo._check_dimension(N)
    zeta = gr.check_zeta(zeta)
    for name, v in (("t_end", t_end), ("dt", dt), ("tol", tol)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if dt > t_end:
        raise ValueError(f"dt = {dt:g} must not exceed t_end = {t_end:g}")
    if tol >= 1:
        raise ValueError(f"tol must be < 1 (relative accuracy), got {tol!r}")
    if method == "talbot":
        raise ValueError(
            "method 'talbot' cannot deliver the half-plane kernels: beta(s) is singular on an arc "
            "through s = 0 that touches the imaginary axis (hexbem.conventions §4), so any Talbot contour "
            "must be shifted right by sigma and then amplifies its errors by exp(sigma t), which "
            "only works for small t; use method 'dehoog' (set [boundary] ilt = \"dehoog\")")
    if method != "dehoog":
        raise ValueError(f"method must be 'dehoog', got {method!r}")
    return N, zeta, float(t_end), float(dt), float(tol)


def _options(options) -> dict:
    unknown = set(options) - set(DEFAULT_OPTIONS)
    if unknown:
        raise ValueError(f"unknown kernel option(s) {sorted(unknown)}; valid: {sorted(DEFAULT_OPTIONS)}")
    out = dict(DEFAULT_OPTIONS)
    out.update(options)
    return out


def kernel_hash(N: int, zeta: float, dt: float, tol: float, method: str = "dehoog", **options) -> str:
    """SHA-256 (hex) of everything that determines the kernel values on its grid (not its length).

    Includes :data:`KERNEL_CODE_VERSION` and the full option set (defaults filled in), so a change of
    a default or of the numerics changes the hash.

    >>> kernel_hash(8, 0.2, 0.05, 1e-8) == kernel_hash(8, 0.2, 0.05, 1e-8, M=64)
    True
    >>> kernel_hash(8, 0.2, 0.05, 1e-8) == kernel_hash(8, 0.25, 0.05, 1e-8)
    False
    """
    opts = _options(options)
    doc = {"code": KERNEL_CODE_VERSION, "N": int(N), "zeta": repr(float(zeta)), "dt": repr(float(dt)),
           "tol": repr(float(tol)), "method": str(method),
           "options": {k: repr(v) for k, v in sorted(opts.items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _extrapolate_to_zero(values: np.ndarray, points: int = 6) -> np.ndarray:
    """Polynomial extrapolation to t = 0 from values at t = dt, 2dt, …, points·dt (axis 0)."""
    x = np.arange(1, points + 1, dtype=float)
    # Lagrange weights at 0
    wts = np.array([np.prod([(-xm) / (xj - xm) for xm in x if xm != xj]) for xj in x])
    return np.tensordot(wts, values[:points], axes=(0, 0))


def _full(upper: np.ndarray, iu, n) -> np.ndarray:
    """(P, E) upper triangles → (P, n, n) symmetric matrices."""
    out = np.empty((upper.shape[0], n, n))
    out[:, iu[0], iu[1]] = upper
    out[:, iu[1], iu[0]] = upper
    return out


def invert_kernels(samples, t, tol, opts, progress, init, iu):
    """de Hoog (:func:`hexbem.ilt.dehoog_adaptive`) of the three transforms ``samples(s)`` (upper triangles
    ``iu``) on the grid ``t`` = dt, 2dt, …, over the windows of ``opts``; ``init`` holds the t = 0 values.
    Returns ``(res, arrays, hist)``: the inverse transform's result, the (J+1, n, n) kernels and their
    estimated max abs errors per time."""
    edges = window_edges(t[0], t[-1], opts["ratio_early"], opts["ratio_late"], opts["t_switch"])
    M0, per_T = int(opts["M"]), float(opts["M_per_T"])
    res = ilt.dehoog_adaptive(
        samples, t, tol=tol, M=lambda T: max(M0, int(math.ceil(per_T * T))), M_max=int(opts["M_max"]),
        growth=float(opts["growth"]), groups=0, progress=progress, batch=16, edges=edges,
        T_factor=float(opts["T_factor"]), gamma_T=float(opts["gamma_T"]), algorithm="toeplitz",
        resonance_check=True)
    n = init["beta"].shape[0]
    arrays, hist = {}, {}
    for q, name in enumerate(KERNELS):
        full = np.empty((len(t) + 1, n, n))
        full[0] = init[name]
        full[1:] = _full(res.values[:, q], iu, n)
        arrays[name] = full
        h = np.zeros(len(t) + 1)
        h[1:] = res.error[:, q].max(axis=1)
        hist[name] = h
    return res, arrays, hist


def time_checks(arrays, init, t, taylor) -> dict:
    """Checks of inverse-transformed kernels ``arrays`` (each (J+1, n, n), t = 0 first) relative to each
    kernel's max: ``extrapolated_t0_*``, the values at t = dt … 6dt extrapolated to t = 0 against ``init``,
    and ``short_time_series_*``, the values on t ≤ 1 against ``taylor(t)`` (β, β̇, β̈ from a series)."""
    checks = {}
    if len(t) >= 6:
        for name in KERNELS:
            ext = _extrapolate_to_zero(arrays[name][1:])
            checks[f"extrapolated_t0_{name}"] = float(np.abs(ext - init[name]).max()) / float(np.abs(arrays[name]).max())
    short = t <= 1.0 + 1e-12
    if np.any(short):
        series = taylor(t[short])
        for q, name in enumerate(KERNELS):
            checks[f"short_time_series_{name}"] = float(np.abs(arrays[name][1:][short] - series[q]).max()) \
                / float(np.abs(arrays[name]).max())
    return checks


def compute_kernel(N: int, zeta: float = 0.2, t_end: float = 100.0, dt: float = 0.05, tol: float = 1e-8,
                   method: str = "dehoog", progress: Callable[[int, int], None] | None = None,
                   cache: dict | None = None, **options) -> KernelResult:
    """β(t), β̇(t), β̈(t) of the half-plane far field on Γ for t_j = j·dt, j = 0..ceil(t_end/dt).

    Parameters
    ----------
    N : near-field dimension (n = 2(3N+1) Γ dofs).
    zeta : damping ratio.
    t_end, dt : the grid (dimensionless time).
    tol : target: every kernel's estimated max abs error ≤ tol × its max (windows are refined until
        then, up to ``M_max``; whether it was reached is ``result.errors`` vs tol — this function
        does not refuse, :func:`kernel_for_case` does).
    method : "dehoog" (the only method that serves the whole range; "talbot" raises ``ValueError``
        with the reason).
    progress : ``progress(done, total)`` after each batch of 16 nodes and after each window's inverse
        transform (units: nodes; see :func:`hexbem.ilt.dehoog_adaptive`); ends with done == total.
    cache : optional dict w → β0 upper triangle, shared between calls with the same N (not hashed).
    options : see :data:`DEFAULT_OPTIONS` (M, M_per_T, M_max, growth, gamma_T, T_factor,
        ratio_early, ratio_late, t_switch, beta_tol, w_series).

    Returns
    -------
    KernelResult
    """
    t_start = _time.perf_counter()
    N, zeta, t_end, dt, tol = _check_inputs(N, zeta, t_end, dt, tol, method)
    opts = _options(options)
    J = _grid_points(t_end, dt)
    t = dt * np.arange(1, J + 1)
    moments = MomentSeries(N)
    n = moments.m.shape[1]
    samples = _Samples(N, zeta, float(opts["beta_tol"]), float(opts["w_series"]), moments, cache)
    minv = inverse_far_mass(N)
    init = {"beta": np.zeros((n, n)), "beta_dot": np.diag(minv), "beta_ddot": -2.0 * zeta * moments.m[1]}
    res, arrays, hist = invert_kernels(samples, t, tol, opts, progress, init, samples.iu)
    errors = {name: _relative(hist[name], arrays[name]) for name in KERNELS}
    # checks of the t = 0 values and of the high-frequency expansion
    checks = time_checks(arrays, init, t, lambda tt: moments.taylor(tt, zeta))
    w_chk = -4.0 * float(opts["w_series"]) * (1 + 0.5j)
    direct = bd.compliance0(w_chk, N, float(opts["beta_tol"]))
    direct = 0.5 * (direct + direct.T)
    checks["high_s_series"] = float(np.abs(direct - moments.beta0(w_chk)[0]).max() / np.abs(direct).max())
    checks["series_tail"] = samples.max_tail
    checks["beta_dot0_minus_inverse_far_mass"] = checks.get("extrapolated_t0_beta_dot", float("nan"))
    wall = _time.perf_counter() - t_start
    params = {
        "N": N, "zeta": zeta, "t_end": t_end, "dt": dt, "tol": tol, "method": "dehoog",
        "options": dict(opts), "kernel_hash": kernel_hash(N, zeta, dt, tol, "dehoog", **options),
        "kernel_code_version": KERNEL_CODE_VERSION,
        "windows": [list(e) for e in res.params["edges"]], "M": list(res.params["M"]),
        "T": list(res.params["T"]), "refinements": list(res.params["refinements"]),
        "nodes": int(res.params["nodes"]), "nodes_direct": samples.direct, "nodes_series": samples.series,
        "reached": bool(max(errors.values()) <= tol),
        "unresolved_resonance": list(res.params["unresolved_resonance"]),
        "time_beta": samples.seconds, "time_combine": wall - samples.seconds, "checks": checks,
        "wall_time_computed": wall,
    }
    kernel = SampledKernel(dt=dt, beta=arrays["beta"], beta_dot=arrays["beta_dot"],
                           beta_ddot=arrays["beta_ddot"])
    return KernelResult(kernel=kernel, error=errors["beta_ddot"], errors=MappingProxyType(errors),
                        error_history=MappingProxyType(hist), method="dehoog",
                        params=MappingProxyType(params), wall_time=wall)
