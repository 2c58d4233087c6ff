"""Tests for hexbem.kernel: the time-domain compliance kernels β, β̇, β̈ on Γ.

Referees, all independent of the de Hoog inversion under test:

* mpmath quadrature (20 digits) of the inverse-Laplace integral along a parabola
  s = γ + iy − c y² that stays right of β's singular arc (Re s ≤ −ζ (Im s)²), with β(s) from
  :func:`hexbem.boundary.compliance` — direct Green's functions, no moment series, no de Hoog;
* the exact modal kernel of a finite far field (:func:`hexbem.farfield.finite_far_field_kernel`),
  which equals the half-plane kernel until reflections from its fixed edge return;
* the short-time Taylor series of the kernels from the far field's moments.

"Relative" means max |difference| / max |kernel| over the whole grid (the error measure of the
kernel's own estimate). Kernels are computed at N = 2 or 4 to keep the file well under a minute.
"""

from __future__ import annotations

import math
from pathlib import Path

import mpmath
import numpy as np
import pytest

from hexbem import boundary as bd
from hexbem import kernel as K
from hexbem import kernelstore as KS
from hexbem.case import parse_case
from hexbem.farfield import finite_far_field_kernel


@pytest.fixture(scope="module")
def k2():
    return K.compute_kernel(2, zeta=0.2, t_end=30.0, dt=0.05)


@pytest.fixture(scope="module")
def k4():
    return K.compute_kernel(4, zeta=0.2, t_end=40.0, dt=0.05)


def kernels(r):
    return [r.kernel.beta, r.kernel.beta_dot, r.kernel.beta_ddot]


# ---------------------------------------------------------------------------------------------
# (a) against mpmath
# ---------------------------------------------------------------------------------------------

def mp_kernels(N, zeta, times, entries, gamma=0.1, c=0.15):
    """β, β̇, β̈ entries at ``times`` by mpmath.quad of (1/π) Im ∫_0^∞ e^{st} F(s) s'(y) dy on the
    parabola s(y) = γ + iy − c y² (c < ζ keeps it right of the arc; the integrand decays like
    e^{−c y² t}); F from hexbem.boundary.compliance (double precision, tol 1e-13), cached per y.

    The referee's own error is the samples' rounding times e^{γt}: keep γt ≲ 3 (measured at N = 12,
    t = 150: γ = 0.1 gives 5e-11 of max, γ = 0.02 or 0.04 give 1e-13)."""
    minv = np.repeat(1.0 / bd.far_field_masses(N), 2)
    cache = {}

    def beta(y):
        if y not in cache:
            s = gamma + 1j * y - c * y * y
            cache[y] = (s, bd.compliance(s, N, zeta, 1e-13))
        return cache[y]

    out = {}
    with mpmath.workdps(20):
        for t in times:
            Y = math.sqrt(40.0 / (c * t)) + 2.0
            pts = [0, 0.5, 1, 1.5, 2] + ([4, 8] if Y > 8 else []) + [Y]
            for q in range(3):
                for i, j in entries:
                    def g(y):
                        s, b = beta(float(y))
                        v = b[i, j] * s**q if q < 2 else s * s * b[i, j] - (minv[i] if i == j else 0.0)
                        sm = mpmath.mpc(s.real, s.imag)
                        return mpmath.im(mpmath.exp(sm * t) * mpmath.mpc(v.real, v.imag)
                                         * mpmath.mpc(-2 * c * float(y), 1))
                    out[(t, q, i, j)] = float(mpmath.quad(g, pts) / mpmath.pi)
    return out


def test_against_mpmath(k2):
    # Measured: 1e-15..1e-12 of max|kernel|; the referee's own accuracy is that of the double-precision
    # samples (~1e-13). The bound 1e-9 is 10x under the target 1e-8 and far above both; the estimate
    # must also cover the measured difference (it is ~1e-10, pessimistic by 100x).
    times = (2.0, 10.0, 30.0)
    entries = [(0, 0), (1, 4), (3, 10)]
    ref = mp_kernels(2, 0.2, times, entries)
    ks = kernels(k2)
    for (t, q, i, j), v in ref.items():
        jt = int(round(t / k2.kernel.dt))
        peak = np.abs(ks[q]).max()
        diff = abs(ks[q][jt, i, j] - v)
        assert diff < 1e-9 * peak, (t, q, i, j, diff / peak)
        assert diff <= k2.error_history[K.KERNELS[q]][jt], (t, q, i, j)


# ---------------------------------------------------------------------------------------------
# (b) against the exact kernel of a finite far field
# ---------------------------------------------------------------------------------------------

def test_against_finite_far_field(k4):
    # The finite far field (regular lattice between Γ_4 and a fixed Γ_30) is the half-plane until
    # waves reflected at Γ_30 return. Measured on this grid: ≤ 2e-11 (β, β̇) and 7e-11 (β̈) of max
    # for t ≤ 40; the difference first exceeds 1e-8 at t ≈ 45 (the lattice's precursor travels
    # faster than c_P = 0.612, so this is earlier than 2·26·0.866/0.612 ≈ 74). Bound 1e-9 for
    # t ≤ 40: 10x under the target, with margin over the measured value; the estimate (≈ 6e-10)
    # must cover the measured difference.
    ff = finite_far_field_kernel(4, 30, 0.2, 0.05, 40.0)
    J = int(round(40.0 / 0.05)) + 1
    for name, ours in zip(K.KERNELS, kernels(k4)):
        exact = getattr(ff, name)[:J]
        peak = np.abs(ours).max()
        diff = np.abs(ours[:J] - exact).max(axis=(1, 2))
        assert diff.max() < 1e-9 * peak, (name, diff.max() / peak)
        # (at t = 0 both are exact; the modal sum carries 3e-15 of rounding there)
        assert np.all(diff <= k4.error_history[name][:J] + 1e-14 * peak), name
        assert k4.errors[name] < 1e-8


# ---------------------------------------------------------------------------------------------
# (c) t = 0, the high-frequency limit, symmetry, short times
# ---------------------------------------------------------------------------------------------

def test_initial_values_and_symmetry(k2):
    N, zeta = 2, 0.2
    minv = np.repeat(1.0 / bd.far_field_masses(N), 2)
    k = k2.kernel
    assert k.beta.dtype == np.float64 and k.beta.shape == (601, 14, 14)
    assert np.all(k.beta[0] == 0)
    np.testing.assert_array_equal(k.beta_dot[0], np.diag(minv))
    # β̈(0+) = −2ζ M_F⁻¹ K_F,ΓΓ M_F⁻¹ with K_F,ΓΓ from the far-field triangles touching Γ
    mn, KF, MF, rows = bd.far_field_matrices(N)
    g = (2 * rows[:, None] + np.arange(2)).ravel()
    KG = KF.toarray()[np.ix_(g, g)]
    np.testing.assert_allclose(k.beta_ddot[0], -2 * zeta * (minv[:, None] * KG * minv[None, :]),
                               rtol=0, atol=1e-15)
    for a in kernels(k2):
        assert np.array_equal(a, a.transpose(0, 2, 1))   # exactly symmetric (upper triangle mirrored)


def test_high_frequency_limit_numerically():
    # s (s²β(s) − M_F⁻¹) → −2ζ m_1 as s → ∞, from the direct compliance (not the moment series).
    # The correction is O(1/s): Richardson on s and 2s leaves O(1/s²) ≈ 1e-5 relative at s = 400,
    # so 1e-4 checks the limit, not the precision.
    N, zeta = 2, 0.2
    ms = K.MomentSeries(N)
    minv = np.diag(ms.m[0])
    vals = []
    for s in (400.0, 800.0):
        b = bd.compliance(s, N, zeta, 1e-13)
        vals.append(s * (s * s * b - np.diag(minv)))
    limit = 2 * vals[1] - vals[0]
    target = -2 * zeta * ms.m[1]
    assert np.abs(limit - target).max() < 1e-4 * np.abs(target).max()


def test_moment_series_against_compliance():
    # The large-|w| samples come from the moment series; it must equal the direct β0 there. Measured
    # 3e-16..6e-16 relative at |w| ≥ 40; 1e-14 allows rounding of the direct route.
    N = 2
    ms = K.MomentSeries(N)
    for w in (-16.0, -40.0 + 30j, -1000.0, 20j):
        direct = bd.compliance0(w, N, 1e-13)
        assert np.abs(ms.beta0(w)[0] - direct).max() < 1e-14 * np.abs(direct).max(), w


def test_short_times_and_checks(k2):
    # The inverse transforms on t ≤ 1 against the moments' Taylor series (exact to rounding there):
    # measured ≤ 7e-12 of max; 1e-10 is the margin. beta_dot at the first grid points extrapolated
    # to t = 0 must give M_F⁻¹: limited by the extrapolation (∝ dt⁶), measured 2e-8 at dt = 0.05.
    c = k2.params["checks"]
    for name in K.KERNELS:
        assert c[f"short_time_series_{name}"] < 1e-10, name
        assert c[f"extrapolated_t0_{name}"] < 1e-7, name
    assert c["beta_dot0_minus_inverse_far_mass"] < 1e-7
    assert c["high_s_series"] < 1e-14 and c["series_tail"] < 1e-20
    assert k2.params["reached"] and k2.error < 1e-8


# ---------------------------------------------------------------------------------------------
# (d) reuse by hash, (e) netCDF, (f) refusal
# ---------------------------------------------------------------------------------------------

def make_case(tmp_path, N=2, zeta=0.2, end=3.0, tol=1e-8, dt=0.05):
    data = {
        "medium": {"damping_ratio": zeta},
        "lattice": {"N": N},
        "time": {"end": end, "output_interval": 0.1},
        "boundary": {"kernel_tolerance": tol, "kernel_dt": dt},
        "output": {"receivers": [[0, 0]]},
    }
    return parse_case(data, tmp_path)


class Counter:
    def __init__(self, monkeypatch):
        self.calls = []
        real = K.compute_kernel

        def counted(*args, **kwargs):
            self.calls.append((args, kwargs))
            return real(*args, **kwargs)

        monkeypatch.setattr(KS, "compute_kernel", counted)


def test_kernel_for_case_reuses_and_recomputes(tmp_path, monkeypatch, private_store):
    count = Counter(monkeypatch)
    case = make_case(tmp_path)
    a = KS.kernel_for_case(case)
    path = KS.kernel_store_path(case)
    assert path.is_file() and path.parent == private_store / "kernel" and a.params["path"] == str(path)
    assert a.params["origin"] == "computed" and len(count.calls) == 1 and not (tmp_path / "kernels").exists()
    b = KS.kernel_for_case(case)
    assert b.params["origin"] == "reused" and len(count.calls) == 1
    np.testing.assert_array_equal(a.kernel.beta_ddot, b.kernel.beta_ddot)
    # a shorter run is served by slicing the stored kernel
    c = KS.kernel_for_case(case, t_end=1.0)
    assert c.params["origin"] == "reused" and len(c.kernel.beta) == 21 and len(count.calls) == 1
    np.testing.assert_array_equal(c.kernel.beta, a.kernel.beta[:21])
    # a longer one (which then replaces the shorter file), another ζ or another N recomputes
    KS.kernel_for_case(case, t_end=4.0)
    assert len(count.calls) == 2 and not path.exists() and KS.kernel_store_path(case).name.endswith("-T4.0.nc")
    KS.kernel_for_case(make_case(tmp_path, zeta=0.25, end=4.0))
    assert len(count.calls) == 3
    d = KS.kernel_for_case(make_case(tmp_path, zeta=0.25, end=4.0))
    assert d.params["origin"] == "reused" and len(count.calls) == 3
    e = KS.kernel_for_case(make_case(tmp_path, N=1, zeta=0.25, end=4.0))
    assert e.kernel.n == 8 and len(count.calls) == 4
    assert Path(e.params["path"]).name.startswith("kernel-N1-")
    assert len(list((private_store / "kernel").glob("*.nc"))) == 3


def test_hash_covers_parameters():
    base = K.kernel_hash(8, 0.2, 0.05, 1e-8)
    assert base == K.kernel_hash(8, 0.2, 0.05, 1e-8, **K.DEFAULT_OPTIONS)
    for other in (K.kernel_hash(12, 0.2, 0.05, 1e-8), K.kernel_hash(8, 0.21, 0.05, 1e-8),
                  K.kernel_hash(8, 0.2, 0.1, 1e-8), K.kernel_hash(8, 0.2, 0.05, 1e-9),
                  K.kernel_hash(8, 0.2, 0.05, 1e-8, M=80)):
        assert other != base
    assert len(base) == 64


def test_netcdf_round_trip(tmp_path, k2):
    import xarray as xr

    path = KS.save_kernel(k2, tmp_path / "k.nc")
    with xr.open_dataset(path) as ds:
        for name in K.KERNELS:
            var = ds[name]
            assert var.dims == ("time", "row", "col") and var.dtype == np.float64
            assert var.attrs["units"] == "1" and var.attrs["long_name"]
            assert "_FillValue" not in var.encoding or var.encoding["_FillValue"] is None
        assert ds["time"].attrs["units"] == "1"
        a = ds.attrs
        assert a["N"] == 2 and a["zeta"] == 0.2 and a["method"] == "dehoog"
        assert a["kernel_hash"] == k2.kernel_hash and a["hexbem_version"]
        assert a["error"] == k2.error and a["error_beta"] == k2.errors["beta"]
        assert "windows" in a["method_params"] and a["Conventions"] == "CF-1.11"
        np.testing.assert_array_equal(ds["dof_m"].values[::2], [m for m, _ in bd.interface(2)])
    back = KS.load_kernel(path)
    for name in K.KERNELS:
        np.testing.assert_array_equal(getattr(back.kernel, name), getattr(k2.kernel, name))
        np.testing.assert_array_equal(back.error_history[name], k2.error_history[name])
    assert back.kernel.dt == k2.kernel.dt and back.kernel_hash == k2.kernel_hash
    assert back.errors == dict(k2.errors) and back.params["windows"] == k2.params["windows"]


def test_refuses_unattainable_tolerance(tmp_path, private_store):
    # 1e-14 is below the estimate's floor (aliasing e^{-26} and rounding, ~1e-10): refinement stops
    # when it no longer helps, and nothing is written.
    case = make_case(tmp_path, end=2.0, tol=1e-14)
    with pytest.raises(ValueError, match=r"requested accuracy not reached: estimated .* > tolerance 1\.00e-14"):
        KS.kernel_for_case(case)
    assert KS.kernel_store_path(case) is None and not list((private_store / "kernel").glob("*.nc"))


def test_talbot_is_refused_with_reason():
    with pytest.raises(ValueError, match="talbot.*dehoog"):
        K.compute_kernel(2, t_end=1.0, method="talbot")


def test_bad_inputs():
    for kwargs in ({"dt": 0.0}, {"t_end": -1.0}, {"tol": 2.0}, {"zeta": -0.1}, {"dt": 2.0, "t_end": 1.0}):
        with pytest.raises(ValueError):
            K.compute_kernel(2, **{"t_end": 1.0, **kwargs})
    with pytest.raises(ValueError, match="unknown kernel option"):
        K.compute_kernel(2, t_end=1.0, Mx=3)


def test_progress_is_reported():
    seen = []
    K.compute_kernel(1, t_end=1.0, dt=0.1, progress=lambda done, total: seen.append((done, total)))
    assert seen and seen[-1][0] == seen[-1][1]
    assert all(d2 >= d1 for (d1, _), (d2, _) in zip(seen, seen[1:]))
