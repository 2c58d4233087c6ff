"""General loads (hexbem.loads): exact transforms, value/rate, case files, and three checks in time.

The time-domain checks run the *linear* lattice (no friction or lock, frozen geometry) with N = 2 in a
fixed N = 4 lattice: the loads are the point, not the far field, and the Laplace-domain solve of that
lattice (:func:`hexbem.api.laplace_response`, ``kind = "fixed"``) shares nothing with the time
integration but the matrices. Tolerances rtol 1e-10 / atol 1e-14 (displacements ~1e-2 ℓ).

- superposition: two loads against the sum of their single-load runs;
- a Ricker and a ramped harmonic load against the inverse Laplace transform (de Hoog) of the solve;
- a fine cubic table sampled from the sine pulse (in SI units) against the sine itself.
"""

import subprocess
import sys

import mpmath as mp
import numpy as np
import pytest

from hexbem import ilt
from hexbem.api import laplace_response
from hexbem.case import CaseError, from_dict, load_case
from hexbem.loads import Harmonic, Load, Ricker, Signal, Sine, Table, describe_loads, stop_times
from hexbem.simulation import simulate

BASE = {"lattice": {"N": 2}, "boundary": {"kind": "fixed", "fixed_N": 4},
        "nonlinearity": {"enabled": False, "geometry": "linear"},
        "time": {"end": 10.0, "output_interval": 0.05}, "solver": {"rtol": 1e-10, "atol": 1e-14}}
SINE = {"particle": [0, 0], "direction": [0.0, 1.0], "shape": "sine", "amplitude": 1e6, "frequency": 1.0}
RICKER = {"particle": [2, 0], "direction": [1.0, 1.0], "shape": "ricker", "amplitude": 2e6, "frequency": 2.0}
HARMONIC = {"particle": [0, 0], "direction": [0.0, 1.0], "shape": "harmonic", "amplitude": 1e6, "frequency": 1.0,
            "ramp_periods": 0.5}
RECEIVERS = [(0, 0), (2, 0), (1, 1)]


def _case(tmp_path=None, **sections):
    return from_dict({**BASE, **sections}, directory=tmp_path)


def _run(case):
    ds, hist = simulate(case)
    assert hist.complete, hist.message
    return ds


def _at(ds, receivers):
    """u (time, receiver, component) at ``receivers`` for t > 0."""
    return np.stack([ds.displacement.sel(particle=ds.particle[(ds.m == m) & (ds.n == n)]).values[1:, 0]
                     for m, n in receivers], axis=1)


@pytest.fixture(scope="module")
def runs():
    cases = {"both": _case(loads=[SINE, RICKER]), "sine": _case(load=SINE), "ricker": _case(load=RICKER),
             "harmonic": _case(load=HARMONIC)}
    return {k: (c, _run(c)) for k, c in cases.items()}


# --- the signals ------------------------------------------------------------------------------------

def _table():
    rng = np.random.default_rng(0)
    t = np.concatenate([[0.5], 0.5 + np.cumsum(rng.uniform(0.05, 1.0, 15))])
    return t, np.concatenate([[0.0], rng.standard_normal(14), [0.0]])


SIGNALS = {
    "sine": Sine(1.3, 0.5, periods=1.25),
    "ricker": Ricker(1.0, 0.8),
    "harmonic": Harmonic(0.7, 0.5, ramp_periods=1.5),
    **{f"table-{k}": Table(*_table(), interpolation=k) for k in ("linear", "cubic", "pchip")},
}


def _mp_value(sig):
    """F(t) of ``sig`` in mpmath, written from its definition (tables: from the interpolant's pieces)."""
    if isinstance(sig, Sine):
        return lambda t: sig.amplitude * mp.sin(sig.frequency * t) if t <= sig.duration else mp.mpf(0)
    if isinstance(sig, Ricker):
        b = mp.mpf(sig.frequency) / 2
        return lambda t: sig.amplitude * (1 - 2 * (b * (t - sig.delay)) ** 2) * mp.exp(-(b * (t - sig.delay)) ** 2)
    if isinstance(sig, Harmonic):
        Tr = mp.mpf(sig.ramp_time)
        return lambda t: (sig.amplitude * (mp.sin(mp.pi * t / (2 * Tr)) ** 2 if t < Tr else 1)
                          * mp.sin(sig.frequency * t))
    c, x = sig._poly.c, sig._poly.x

    def f(t):
        i = min(max(int(np.searchsorted(x, float(t), side="right")) - 1, 0), len(x) - 2)
        k = c.shape[0] - 1                              # degree; c[j] multiplies (t − x_i)^(k − j)
        return sum(mp.mpf(float(c[j, i])) * (t - mp.mpf(float(x[i]))) ** (k - j) for j in range(k + 1))
    return f


def _breaks(sig, s):
    """Quadrature breakpoints: the kinks (or a table's segments) and steps of 2 in t up to where the rest is
    below 1e-25: the support's end, the Ricker's Gaussian at a > 9.6, or e^{−Re(s) t} < 1e-25."""
    if isinstance(sig, Table):
        return [mp.mpf(float(v)) for v in sig._poly.x]
    if isinstance(sig, Ricker):
        end = sig.delay + 30.0 / sig.frequency
    elif np.isfinite(sig.support_end):
        end = sig.support_end
    else:
        end = max(sig.kinks, default=0.0) + 58.0 / s.real
    return [mp.mpf(p) for p in sorted({0.0, end, *[k for k in sig.kinks if k < end], *np.arange(2.0, end, 2.0)})]


S_VALUES = [0.3, 0.4 + 0.02j, 0.3 + 0.5j, 1 + 2j, 2 + 10j, 0.5 - 3j, 4 + 8j]


@pytest.mark.parametrize("name", list(SIGNALS))
def test_laplace_transform_against_mpmath_quad(name):
    # ∫_0^∞ F(t) e^{−st} dt by mpmath (20 digits) on the pieces between kinks. Measured max relative
    # error over S_VALUES: sine 2e-15, ricker 5e-15, tables ≤ 1.4e-15, harmonic 1.4e-12 at 4 + 8i (where
    # F̃ ~ 6e-5 F̂/|s|: the large-s cancellation of test_laplace_at_large_s_is_accurate_in_absolute_terms).
    sig = SIGNALS[name]
    assert isinstance(sig, Signal)
    f = _mp_value(sig)
    mp.mp.dps = 20
    for s in S_VALUES:
        ref = complex(mp.quad(lambda t: f(t) * mp.exp(-mp.mpc(s) * t), _breaks(sig, s)))
        got = complex(sig.laplace(np.array([s]))[0])
        assert abs(got - ref) <= 1e-10 * abs(ref), (s, got, ref)
    # Conjugate symmetry of a real signal, and scalar in -> 0-d out.
    s = 0.7 + 1.9j
    assert abs(sig.laplace(np.conj(s)) - np.conj(sig.laplace(s))) <= 1e-14 * abs(sig.laplace(s))
    assert np.shape(sig.laplace(s)) == ()


def test_laplace_at_large_s_is_accurate_in_absolute_terms():
    # Where F̃ decays faster than 1/s (F(0) = 0: the harmonic ramp's F ~ t³ gives A·6c/s⁴) the pieces'
    # 1/s parts cancel; the error stays at rounding of A/|s| (measured ≤ 9e-15 A/|s| up to |s| = 1000)
    # while the relative error grows like |s|³ (3e-10 at |s| = 40, 4e-4 at |s| = 1000). Reference: the
    # harmonic's closed form in mpmath (sine segments S(ω) = [ω − e^{−sT}(ω cos ωT + s sin ωT)]/(s² + ω²)).
    h = SIGNALS["harmonic"]
    A, W, Tr = mp.mpf(h.amplitude), mp.mpf(h.frequency), mp.mpf(h.ramp_time)
    mp.mp.dps = 40
    for s in [5 + 40j, 1 + 100j, 0.2 + 1e3j]:
        z, a = mp.mpc(s), mp.pi / Tr

        def seg(w):
            return (w - mp.exp(-z * Tr) * (w * mp.cos(w * Tr) + z * mp.sin(w * Tr))) / (z * z + w * w)
        ref = complex(A * W / (z * z + W * W) - A * (seg(W) / 2 + seg(W + a) / 4 + seg(W - a) / 4))
        assert abs(complex(h.laplace(s)) - ref) <= 5e-14 * float(A) / abs(s)


def test_sine_transform_has_no_singularity_at_its_frequency():
    # s = iΩ is a removable singularity of the closed form A[Ω − e^{−sT}(…)]/(s² + Ω²); the pieces have none.
    sig = Sine(1.0, 0.5)
    mp.mp.dps = 20
    for s in (0.5j, 0.5j + 1e-9, 0.5j + 1e-6, -0.5j + 1e-7j):
        exact = complex(mp.quad(lambda t: mp.sin(0.5 * t) * mp.exp(-mp.mpc(s) * t), [0, sig.duration]))
        assert abs(complex(sig.laplace(s)) - exact) <= 1e-14 * abs(exact)


@pytest.mark.parametrize("name", list(SIGNALS))
def test_value_and_rate_are_consistent(name):
    # rate = dF/dt by the fourth-order central difference (h = 1e-4), away from the kinks and a table's
    # samples: exact for the cubic pieces of a table, ~h⁴ F⁽⁵⁾/30 for the others, plus rounding
    # ~eps F̂/h. Measured ≤ 6e-12 of max|rate| for every shape; zero before t = 0 and after the support.
    sig = SIGNALS[name]
    end = sig.support_end if np.isfinite(sig.support_end) else 30.0
    t = np.linspace(-1.0, end + 1.0, 2001)
    kinks = np.array([0.0, *sig.kinks, *(sig.time if isinstance(sig, Table) else [])])
    t = t[np.abs(t[:, None] - kinks[None, :]).min(axis=1) > 1e-3]
    h = 1e-4
    fd = (8 * (sig.value(t + h) - sig.value(t - h)) - (sig.value(t + 2 * h) - sig.value(t - 2 * h))) / (12 * h)
    rate = sig.rate(t)
    assert np.abs(rate - fd).max() <= 1e-10 * np.abs(rate).max()
    outside = (t < 0) | (t > sig.support_end)
    assert np.all(sig.value(t[outside]) == 0) and np.all(sig.rate(t[outside]) == 0)


def test_ricker_parameters():
    r = Ricker(1.0, 2 * np.pi)                        # f_p = 1
    assert r.delay == pytest.approx(1.5) and abs(r.value(0.0)) < 1e-8
    assert float(r.value(r.delay)) == 1.0 and float(r.rate(r.delay)) == 0.0
    assert abs(Ricker(1.0, 2 * np.pi, delay=1.3251763074617886).value(0.0)) == pytest.approx(1e-6, rel=1e-9)
    with pytest.raises(ValueError, match=r"delay = 1.0 must be >= 1.3252/f_p = 1.32518"):
        Ricker(1.0, 2 * np.pi, delay=1.0)
    # Side lobes −2 e^{−3/2} at a = ±√(3/2).
    a = np.sqrt(1.5) / np.pi
    assert float(r.value(r.delay + a)) == pytest.approx(-2 * np.exp(-1.5), rel=1e-14)


def test_harmonic_is_c1_and_reaches_full_amplitude():
    h = Harmonic(2.0, 1.0, ramp_periods=1.0)
    Tr = h.ramp_time
    assert h.kinks == (Tr,) and h.support_end == np.inf
    assert float(h.value(0.0)) == 0.0 and float(h.rate(0.0)) == 0.0
    eps = 1e-9
    assert float(h.rate(Tr - eps)) == pytest.approx(float(h.rate(Tr + eps)), abs=1e-8)
    t = Tr + np.linspace(0, 20, 200)
    assert np.allclose(h.value(t), 2.0 * np.sin(t), atol=1e-15)
    assert complex(Harmonic(2.0, 1.0, 0.0).laplace(0.5 + 1j)) == pytest.approx(2.0 / ((0.5 + 1j) ** 2 + 1))


def test_table_interpolates_its_samples():
    t, f = _table()
    for k in ("linear", "cubic", "pchip"):
        tab = Table(t, f, interpolation=k)
        assert np.allclose(tab.value(t), f, atol=1e-14)
        assert tab.kinks == (t[0], t[-1]) and tab.support_end == t[-1]
        assert tab.amplitude == np.abs(f).max()


def test_stop_times_merge_the_kinks():
    loads = [Load((0, 0), (0.0, 1.0), Sine(1.0, 0.5)), Load((2, 0), (1.0, 0.0), Harmonic(1.0, 0.5, 1.0)),
             Load((2, 0), (1.0, 0.0), Ricker(1.0, 0.5))]
    assert stop_times(loads) == (4 * np.pi,)


# --- time-domain verifications -------------------------------------------------------------------------

def test_two_loads_superpose(runs):
    # Linear lattice: u[sine + ricker] = u[sine] + u[ricker]. The three runs take their own steps, so each
    # carries its own integration error; at rtol 1e-10 this short, damped run's global error is about
    # 2e-10 of max|u| (measured: 2.3e-10 in the norm over all particles and times), and 1e-9 leaves a 4×
    # margin. The energy balance closes with the work of both loads (measured 1.3e-9 of the input work).
    both, one, two = (runs[k][1].displacement.values for k in ("both", "sine", "ricker"))
    assert np.linalg.norm(both - one - two) / np.linalg.norm(both) <= 1e-9
    assert runs["both"][1].attrs["energy_balance_residual"] <= 1e-7


@pytest.mark.parametrize("name", ["ricker", "harmonic"])
def test_time_run_against_inverse_laplace(runs, name):
    # de Hoog (Bromwich line, Re s > 0) of laplace_response(case, s); its own estimate: ricker 2e-11,
    # harmonic 1.4e-9 (poles at ±iΩ: the load never ends). Measured: ricker 4.6e-10, harmonic 2.3e-10
    # (relative norm over the receivers and times): the time integration's error at rtol 1e-10. The
    # bound 1e-5 is the issue's.
    case, ds = runs[name]
    t = ds.time.values[1:]
    ref = ilt.dehoog_adaptive(lambda s: laplace_response(case, s, RECEIVERS), t, tol=1e-10, M=64)
    assert ref.params["estimate"] < 1e-8
    u = _at(ds, RECEIVERS)
    assert np.linalg.norm(u - ref.values) / np.linalg.norm(ref.values) <= 1e-5


def test_table_sampled_from_the_sine_reproduces_it(runs, tmp_path):
    # The sine pulse sampled every dt = 0.001 (6284 samples, written in SI units: s and N) and interpolated by
    # a cubic spline (error ~ h⁴ F''''/384 ≈ 1e-14 F̂): the run equals the sine run to the integration error
    # (measured 4.4e-11; bound 1e-6; the same file interpolated linearly: 8.4e-8, pchip 3.1e-10).
    case, ds = runs["sine"]
    sig = case.pulse()
    med = case.medium
    t = np.linspace(0.0, sig.duration, int(round(sig.duration / 1e-3)) + 1)
    f = sig.value(t)
    f[[0, -1]] = 0.0                                    # sin(0) and sin(2π): exactly zero at the ends
    np.savetxt(tmp_path / "load.csv", np.c_[med.to_si(t, "time"), med.to_si(f, "force")], delimiter=",",
               header="time_s,force_N", comments="", fmt="%.17g")
    table = _case(tmp_path, load={**{k: SINE[k] for k in ("particle", "direction")}, "shape": "table",
                                  "file": "load.csv", "interpolation": "cubic"})
    tab = table.pulse()
    assert tab.kinks == pytest.approx(sig.kinks, rel=1e-14)
    s = np.array([0.3, 1 + 2j, 0.2 + 5j])
    assert np.abs(tab.laplace(s) - sig.laplace(s)).max() <= 1e-12 * np.abs(sig.laplace(s)).max()
    u = _run(table).displacement.values
    ref = ds.displacement.values
    assert np.linalg.norm(u - ref) / np.linalg.norm(ref) <= 1e-6


# --- case files -----------------------------------------------------------------------------------------

def test_several_loads_in_a_case(tmp_path):
    case = _case(loads=[SINE, RICKER, HARMONIC])
    assert [ld.signal.shape for ld in case.loads()] == ["sine", "ricker", "harmonic"]
    assert case.load.particle == (0, 0) and case.load.shape == "sine"          # case.load: the first
    assert case.load_amplitude == pytest.approx(case.medium.to_dimensionless(2e6, "force"))   # F̂: largest
    d = case.loads()[1].direction
    assert d == pytest.approx((2 ** -0.5, 2 ** -0.5))
    with pytest.raises(CaseError, match=r"has 3 loads .*use case.loads\(\)"):
        case.pulse()
    lines = describe_loads(case)
    assert [line[:16] for line in lines] == ["load 1          ", "load 2          ", "load 3          "]
    assert "Ricker wavelet at (2, 0)" in lines[1] and "ms" in lines[1] and "Hz" in lines[1]
    changed = case.replace({"loads.1.amplitude": 4e6})
    assert changed.load_specs[1].amplitude == 4e6 and changed.load_amplitude > case.load_amplitude
    # The DAE carries all three.
    from hexbem.simulation import build_dae
    dae = build_dae(case)[0]
    assert len(dae.loads) == 3 and dae.pulse is None
    f = dae.external_force(case.loads()[1].signal.delay)
    assert np.count_nonzero(np.abs(f).sum(axis=1)) == 2


def _write(tmp_path, text, table=None, name="load.csv"):
    d = tmp_path / "case"
    d.mkdir(exist_ok=True)
    # ``text`` first: it may hold top-level keys (loads = [...]).
    (d / "case.toml").write_text(text + "\n[lattice]\nN = 2\n[boundary]\nkind = \"fixed\"\nfixed_N = 4\n"
                                 "[time]\nend = 10.0\n")
    if table is not None:
        (d / name).write_text(table)
    return d


TABLE = '[load]\nshape = "table"\nfile = "load.csv"\nunits = "dimensionless"\n'
BAD_TABLES = [
    ("missing", TABLE, None, r"\[load\] file = 'load.csv': no such file \(.*load.csv\)"),
    ("columns", TABLE, "time,force\n0,0\n1,2,3\n",
     r"file = 'load.csv': line 3 has 3 column\(s\); a load table has two"),
    ("text", TABLE, "time,force\n0,0\n1,x\n", r"file = 'load.csv': line 3 is not two numbers"),
    ("empty", TABLE, "time,force\n", r"file = 'load.csv': holds no samples"),
    ("decreasing", TABLE, "0,0\n2,1\n1,0\n", r"file = 'load.csv': times must increase: sample 3 \(t = 1\)"),
    ("repeated", TABLE, "0,0\n1,1\n1,0\n", r"file = 'load.csv': times must increase: sample 3"),
    ("nonzero start", TABLE, "0,0.5\n1,1\n2,0\n", r"file = 'load.csv': the table does not start at zero force"),
    ("negative time", TABLE, "-1,0\n1,1\n2,0\n", r"file = 'load.csv': times must start at t >= 0"),
    ("after the run", TABLE, "11,0\n12,1\n13,0\n", r"file = 'load.csv': the table starts at t = 11 .*outside the run"),
    ("ends nonzero", TABLE, "0,0\n1,1\n2,1\n", r"file = 'load.csv': the table ends at t = 2 .*not zero.*cover the run"),
    ("all zero", TABLE, "0,0\n1,0\n", r"file = 'load.csv': the force is zero at every sample"),
    ("too short for cubic", TABLE + 'interpolation = "cubic"\n', "0,0\n1,1\n2,0\n",
     r"file = 'load.csv': needs at least 4 samples"),
    ("no file key", '[load]\nshape = "table"\n', None, r"\[load\] file: shape = 'table' needs file = "),
    ("nan", TABLE, "0,0\n1,nan\n2,0\n", r"file = 'load.csv': sample 2 is not finite"),
]


@pytest.mark.parametrize("label, text, table, message", BAD_TABLES, ids=[b[0] for b in BAD_TABLES])
def test_bad_tables_are_one_line_errors(tmp_path, label, text, table, message):
    d = _write(tmp_path, text, table)
    with pytest.raises(CaseError, match=message) as info:
        load_case(d)
    msg = str(info.value)
    assert msg.startswith(str(d / "case.toml") + ": [load] file") and "\n" not in msg


def test_a_table_that_covers_the_run_may_end_nonzero(tmp_path):
    case = load_case(_write(tmp_path, TABLE, "0,0\n5,1\n10,1\n"))
    assert case.pulse().kinks == (10.0,) and case.load.amplitude == pytest.approx(case.medium.to_si(1.0, "force"))


BAD_CASES = [
    ('[load]\nshape = "sine"\ndelay = 3.0\n', r"\[load\] delay is not a key of shape = 'sine'; its keys are "
     r"particle, direction, shape, amplitude, frequency, periods"),
    ('[load]\nshape = "ricker"\nfrequency = 1.0\ndelay = 3.0\n',
     r"\[load\] delay = 3.0 must be >= 1.3252/f_p = 8.32633 \(f_p = Ω_p/2π = 0.159155\)"),
    ('[load]\nshape = "ricker"\nperiods = 2.0\n', r"\[load\] periods is not a key of shape = 'ricker'"),
    ('[load]\nshape = "square"\n', r"\[load\] shape = 'square' is not allowed; choose one of 'sine', 'ricker'"),
    ('[load]\nshape = "table"\nfile = "x.csv"\ninterpolation = "spline"\n', r"interpolation = 'spline' is not allowed"),
    ('[load]\namplitude = 1e6\n[[loads]]\namplitude = 1e6\n', r"\[load\] and \[\[loads\]\] are mutually exclusive"),
    ('loads = []\n', r"\[\[loads\]\] must be a non-empty array of tables"),
    ('[loads]\namplitude = 1e6\n', r"\[\[loads\]\] must be a non-empty array of tables"),
    ('[[loads]]\namplitude = 1e6\n[[loads]]\nparticle = [1, 0]\n',
     r"\[loads\[1\]\] particle \(1, 0\): m \+ n must be even"),
    ('[[loads]]\namplitud = 1e6\n', r"\[loads\[0\]\]: unknown key 'amplitud'; did you mean 'amplitude'\?"),
    ('[[loads]]\nshape = "harmonic"\nramp_periods = -1.0\n', r"\[loads\[0\]\] ramp_periods = -1.0 is out of range"),
]


@pytest.mark.parametrize("text, message", BAD_CASES)
def test_load_keys_errors(tmp_path, text, message):
    d = _write(tmp_path, text)
    with pytest.raises(CaseError, match=message) as info:
        load_case(d)
    assert "\n" not in str(info.value) and str(d / "case.toml") in str(info.value)


def test_netcdf_table_equals_the_csv_one(tmp_path):
    import netCDF4

    t = np.linspace(0.0, 8.0, 81)
    f = np.sin(np.pi * t / 8.0) ** 2 * 1e5
    d = _write(tmp_path, '[load]\nshape = "table"\nfile = "load.nc"\ninterpolation = "pchip"\n',
               "\n".join(f"{a:.17g},{b:.17g}" for a, b in zip(t * 1e-3, f)), name="load.csv")
    with netCDF4.Dataset(d / "load.nc", "w") as nc:
        nc.createDimension("sample", t.size)
        for name, v in (("time", t * 1e-3), ("force", f)):
            nc.createVariable(name, "f8", ("sample",))[:] = v
    from_nc = load_case(d)
    from_csv = from_nc.replace({"load.file": "load.csv"})
    s = np.array([0.5, 1 + 1j])
    assert np.array_equal(from_nc.pulse().laplace(s), from_csv.pulse().laplace(s))
    assert from_nc.load.amplitude == pytest.approx(1e5)           # SI (the default units), F̂ = max|F| in N
    assert from_nc.pulse().support_end == pytest.approx(from_nc.medium.to_dimensionless(8e-3, "time"))
    with netCDF4.Dataset(d / "bad.nc", "w") as nc:
        nc.createDimension("sample", 3)
        nc.createVariable("time", "f8", ("sample",))[:] = [0.0, 1.0, 2.0]
    with pytest.raises(CaseError, match=r"file = 'bad.nc': has no variable 'force'"):
        from_nc.replace({"load.file": "bad.nc"})


def test_bad_table_through_the_cli_exits_2(tmp_path):
    d = _write(tmp_path, TABLE, "0,0\n2,1\n1,0\n")
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "info", str(d)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    assert "[load] file = 'load.csv': times must increase" in proc.stderr
