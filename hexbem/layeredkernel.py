r"""The time-domain kernels β(t), β̇(t), β̈(t) of a layered far field (``kernel = "direct"``, issue 15).

As for the half-plane (:mod:`hexbem.kernel`), the boundary equation needs on t_j = j·dt

    β(t) = L⁻¹[β(s)],   β̇(t) = L⁻¹[s β(s)],   β̈(t) = L⁻¹[s² β(s) − M_F⁻¹],

now of the layered far field (:class:`hexbem.layers.Layering`), in the top layer's units.

Method
------
*Samples.* β(s) comes from :func:`hexbem.boundary.layered_interface_solution` (the layered Green's
function, on the medium's "w" or "s" path), at the de Hoog nodes on the Bromwich line (Re s > 0, where
it is defined for every medium; Talbot contours are refused as for the half-plane).

*High |s|.* There s²β − M_F⁻¹ would cancel, so the samples come from the far field's Γ-block resolvent
expanded in 1/s instead (:class:`PencilSeries`): with the far field's Z(s) = s²M + sC + K,
B = M⁻¹C, D = M⁻¹K,

    β(s) = Σ_{j≥0} c_j s^{−(j+2)},   c_j = [P_j M⁻¹]_ΓΓ,   P_0 = I, P_1 = −B, P_j = −B P_{j−1} − D P_{j−2},

so s²β − M_F⁻¹ = Σ_{j≥1} c_j s^{−j} without cancellation. This holds for any damping, proportional or
not (for C = 2ζK it is the half-plane's moment series regrouped in s). c_j sees only particles within j/2
hops of Γ, so a patch with a fixed edge N + n/2 + 2 gives them exactly. It converges for |s| beyond the
pencil's spectral radius ρ ≤ ‖B‖∞ + √‖D‖∞ (the norm of a scaled companion matrix); it is used for
|s| ≥ :data:`SERIES_FACTOR`·ρ, where its terms fall at least twofold each (measured: it agrees with
the Green's function to 1e-15 already at 1.5ρ for the half-plane and the two-layer medium, N = 8).

*t = 0.* β(0) = 0, β̇(0) = M_F⁻¹ = c_0 and β̈(0⁺) = c_1 = −M_F⁻¹ C_F,ΓΓ M_F⁻¹ (the far-field triangles'
damping on Γ); and β, β̇, β̈ near t = 0 are the entire series Σ c_j t^{j+1}/(j+1)! and its derivatives,
which check the inverse transforms on t ≤ 1 (``short_time_series_*``).

*A ringing layer.* On a rigid base the far field has no radiation below its first cut-off
(:meth:`hexbem.layers.Layering.cutoffs`): those modes lose energy only by damping, at rate ζ′ω², so the
kernels decay slowly and their poles lie close to the imaginary axis. de Hoog's windows need no decay;
the error estimate (M against coarser M, aliasing, rounding) decides, and each window's M is raised until
it meets the tolerance, exactly as for the half-plane.
"""

from __future__ import annotations

import hashlib
import json
import math
import time as _time
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp

from . import boundary as bd
from . import geometry as geo
from .convolution import SampledKernel
from .farfield import layered_far_field_patch
from .kernel import (KERNELS, KernelResult, _check_inputs, _grid_points, _options, _relative, invert_kernels,
                     time_checks)

__all__ = ["PencilSeries", "compute_layered_kernel", "layered_kernel_hash", "LAYERED_KERNEL_CODE_VERSION"]

#: Bumped whenever the numerics change (part of :func:`layered_kernel_hash`).
LAYERED_KERNEL_CODE_VERSION = "layered-kernel-1 (de Hoog toeplitz, 1/s series |s| >= 2 rho)"
#: Coefficients c_0 … c_N_TERMS of the 1/s series.
N_TERMS = 64
#: The series serves |s| ≥ SERIES_FACTOR · ρ (ρ the bound on the pencil's spectral radius).
SERIES_FACTOR = 2.0


class PencilSeries:
    """c_j = [P_j M⁻¹]_ΓΓ of the layered far field (see the module docstring), j = 0 … ``n_terms``.

    >>> from hexbem.layers import Layer, Layering
    >>> ps = PencilSeries(1, Layering((Layer(3), Layer(3, stiffness=4.0)), base="rigid"))
    >>> s = 2 * ps.radius * (1 + 0.5j)
    >>> direct = bd.compliance(s, 1, medium=ps.layering)
    >>> bool(np.abs(ps.beta(s)[0] - direct).max() < 1e-13 * np.abs(direct).max())
    True
    """

    def __init__(self, N: int, layering, n_terms: int = N_TERMS):
        N = geo._check_dimension(N)
        K, C, m, n = layered_far_field_patch(N, N + n_terms // 2 + 2, layering)
        minv = 1.0 / m
        B = sp.diags(minv) @ C
        D = sp.diags(minv) @ K
        X = np.zeros((len(m), n))
        X[np.arange(n), np.arange(n)] = minv[:n]
        prev, cur = None, X
        c = [cur[:n].copy()]
        for j in range(1, n_terms + 1):
            nxt = -(B @ cur) if prev is None else -(B @ cur) - (D @ prev)
            prev, cur = cur, nxt
            c.append(cur[:n].copy())
        self.c = np.array(c)
        self.c = 0.5 * (self.c + self.c.transpose(0, 2, 1))
        self.c[0] = np.diag(minv[:n])
        self.N, self.layering, self.n_terms = N, layering, n_terms
        self.inverse_far_mass = minv[:n].copy()
        norm = lambda A: float(abs(A).sum(axis=1).max())  # noqa: E731  (∞-norm of a sparse matrix)
        self.radius = norm(B) + math.sqrt(norm(D))

    def _powers(self, s):
        s = np.asarray(s, dtype=complex).ravel()
        if np.any(np.abs(s) <= self.radius):
            raise ValueError(f"the 1/s series needs |s| > {self.radius:.3g} (the bound on the far field's spectrum)")
        return (1.0 / s)[:, None] ** np.arange(self.n_terms + 3)[None, :]

    def beta(self, s) -> np.ndarray:
        """β(s) = Σ_j c_j s^{−(j+2)}, shape (P, n, n)."""
        return np.einsum("pj,jab->pab", self._powers(s)[:, 2:], self.c)

    def s2beta_minus(self, s) -> np.ndarray:
        """s²β(s) − M_F⁻¹ = Σ_{j≥1} c_j s^{−j}, shape (P, n, n)."""
        return np.einsum("pj,jab->pab", self._powers(s)[:, 1: self.n_terms + 1], self.c[1:])

    def tail(self, s) -> np.ndarray:
        """Size of the last term relative to the first of s²β − M_F⁻¹, per s."""
        s = np.abs(np.asarray(s, dtype=complex).ravel())
        cc = np.abs(self.c).max(axis=(1, 2))
        return (cc[-1] / s ** self.n_terms) / (cc[1] / s)

    def taylor(self, t):
        """(β, β̇, β̈)(t) from the series Σ c_j t^{j+1}/(j+1)! and its derivatives, each (len(t), n, n)."""
        t = np.asarray(t, dtype=float).ravel()
        out = [np.zeros((t.size,) + self.c.shape[1:]) for _ in range(3)]
        logt = np.log(np.maximum(t, 1e-300))
        for j in range(self.n_terms + 1):
            for d in range(3):
                q = j + 1 - d
                if q < 0:
                    continue
                coef = np.exp(q * logt - math.lgamma(q + 1)) if q > 0 else np.ones(t.size)
                out[d] += coef[:, None, None] * self.c[j]
        return tuple(out)


class _LayeredSamples:
    """s → (P, 3, E): upper triangles of β(s), sβ(s), s²β(s) − M_F⁻¹, from the series at high |s| and
    from the layered Green's function elsewhere (one solve per node, cached by s)."""

    def __init__(self, N, layering, beta_tol, series: PencilSeries):
        self.N, self.layering, self.beta_tol, self.series = N, layering, beta_tol, series
        n = series.c.shape[1]
        self.iu = np.triu_indices(n)
        self.s_series = SERIES_FACTOR * series.radius
        self.cache = {}
        self.seconds = 0.0
        self.direct = 0
        self.from_series = 0
        self.max_tail = 0.0

    def __call__(self, s):
        t0 = _time.perf_counter()
        s = np.asarray(s, dtype=complex).ravel()
        E = self.iu[0].size
        out = np.empty((s.size, 3, E), dtype=complex)
        big = np.abs(s) >= self.s_series
        if np.any(big):
            ps = self.series
            self.max_tail = max(self.max_tail, float(ps.tail(s[big]).max()))
            out[big, 0] = ps.beta(s[big])[:, self.iu[0], self.iu[1]]
            out[big, 2] = ps.s2beta_minus(s[big])[:, self.iu[0], self.iu[1]]
            self.from_series += int(big.sum())
        minv = self.series.inverse_far_mass[self.iu[0]] * (self.iu[0] == self.iu[1])
        for i in np.flatnonzero(~big):
            key = complex(s[i])
            if key not in self.cache:
                B = bd.layered_interface_solution(key, self.N, self.layering, self.beta_tol).beta
                self.cache[key] = (0.5 * (B + B.T))[self.iu]
                self.direct += 1
            out[i, 0] = self.cache[key]
            out[i, 2] = key * key * out[i, 0] - minv
        out[:, 1] = out[:, 0] * s[:, None]
        self.seconds += _time.perf_counter() - t0
        return out


def layered_kernel_hash(N: int, layering, dt: float, tol: float, **options) -> str:
    """SHA-256 (hex) of everything that determines a layered kernel's values on its grid."""
    opts = _options(options)
    doc = {"code": LAYERED_KERNEL_CODE_VERSION, "N": int(N), **layering.fingerprint(),
           "dt": repr(float(dt)), "tol": repr(float(tol)), "method": "dehoog",
           "options": {k: repr(v) for k, v in sorted(opts.items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def compute_layered_kernel(N: int, layering, t_end: float = 100.0, dt: float = 0.05, tol: float = 1e-8,
                           progress=None, **options) -> KernelResult:
    """β(t), β̇(t), β̈(t) of a layered far field on Γ for t_j = j·dt, j = 0 … ceil(t_end/dt).

    Parameters as :func:`hexbem.kernel.compute_kernel` (``options`` the same, ``w_series`` unused), with
    ``layering`` a :class:`hexbem.layers.Layering` instead of ζ. ``params["checks"]`` holds the series
    against the Green's function at |s| = s_series (``high_s_series``), the inverse transforms against the
    short-time series on t ≤ 1 and against their extrapolation to t = 0.
    """
    t_start = _time.perf_counter()
    N, _, t_end, dt, tol = _check_inputs(N, layering.layers[0].damping_ratio, t_end, dt, tol, "dehoog")
    bd._setup(N, layering)                    # Γ above a rigid base, checked before any work
    opts = _options(options)
    J = _grid_points(t_end, dt)
    t = dt * np.arange(1, J + 1)
    series = PencilSeries(N, layering)
    n = series.c.shape[1]
    samples = _LayeredSamples(N, layering, float(opts["beta_tol"]), series)
    init = {"beta": np.zeros((n, n)), "beta_dot": np.diag(series.inverse_far_mass), "beta_ddot": series.c[1]}
    res, arrays, hist = invert_kernels(samples, t, tol, opts, progress, init, samples.iu)
    errors = {name: _relative(hist[name], arrays[name]) for name in KERNELS}
    checks = time_checks(arrays, init, t, series.taylor)
    s_chk = samples.s_series * (1 + 0.5j)
    direct = bd.layered_interface_solution(s_chk, N, layering, float(opts["beta_tol"])).beta
    direct = 0.5 * (direct + direct.T)
    checks["high_s_series"] = float(np.abs(direct - series.beta(s_chk)[0]).max() / np.abs(direct).max())
    checks["series_tail"] = samples.max_tail
    wall = _time.perf_counter() - t_start
    params = {
        "N": N, "zeta": layering.layers[0].damping_ratio, "t_end": t_end, "dt": dt, "tol": tol, "method": "dehoog",
        "medium": layering.describe(), "options": dict(opts),
        "kernel_hash": layered_kernel_hash(N, layering, dt, tol, **options),
        "kernel_code_version": LAYERED_KERNEL_CODE_VERSION,
        "windows": [list(e) for e in res.params["edges"]], "M": list(res.params["M"]),
        "T": list(res.params["T"]), "refinements": list(res.params["refinements"]),
        "nodes": int(res.params["nodes"]), "nodes_direct": samples.direct, "nodes_series": samples.from_series,
        "s_series": samples.s_series, "reached": bool(max(errors.values()) <= tol),
        "unresolved_resonance": list(res.params["unresolved_resonance"]),
        "time_beta": samples.seconds, "time_combine": wall - samples.seconds, "checks": checks,
        "wall_time_computed": wall,
    }
    kernel = SampledKernel(dt=dt, beta=arrays["beta"], beta_dot=arrays["beta_dot"], beta_ddot=arrays["beta_ddot"])
    return KernelResult(kernel=kernel, error=errors["beta_ddot"], errors=MappingProxyType(errors),
                        error_history=MappingProxyType(hist), method="dehoog", params=MappingProxyType(params),
                        wall_time=wall)

