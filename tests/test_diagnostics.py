"""What a run did physically (hexbem.diagnostics): area and length ratios, the energy balance in time, the
largest jump of its residual, and their place in results files and in ``hexbem run``."""

import subprocess
import sys

import netCDF4
import numpy as np
import pytest

from hexbem import diagnostics as D
from hexbem.case import load_case
from hexbem.lattice import build_lattice
from hexbem.results import make_dataset, write_dataset
from hexbem.simulation import energy_balance, simulate

# An equilateral triangle and a scalene one, both positively oriented.
POSITION = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2], [1.7, 0.9]])
TRIANGLES = np.array([[0, 1, 2], [1, 3, 2]])
BONDS = np.array([[0, 1], [1, 2], [0, 2], [1, 3], [2, 3]])
# A handful of flops on O(1) numbers: rounding error is a few ulp, 1e-14 leaves a factor ~50.
EXACT = 1e-14


def _map(matrix):
    """The displacement that maps every particle x to ``matrix @ x`` (about the origin)."""
    return POSITION @ np.asarray(matrix).T - POSITION


def _rotation(theta):
    return [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]


def test_area_ratio_by_hand():
    # Rotation keeps every area; reflection x → −x reverses every orientation; a uniform stretch by a
    # multiplies areas by a²; a translation changes nothing.
    np.testing.assert_allclose(D.area_ratio(POSITION, TRIANGLES, _map(_rotation(0.7))), 1.0, atol=EXACT)
    np.testing.assert_allclose(D.area_ratio(POSITION, TRIANGLES, _map([[-1, 0], [0, 1]])), -1.0, atol=EXACT)
    np.testing.assert_allclose(D.area_ratio(POSITION, TRIANGLES, _map(1.3 * np.eye(2))), 1.69, atol=EXACT)
    np.testing.assert_allclose(D.area_ratio(POSITION, TRIANGLES, np.tile([0.4, -2.0], (4, 1))), 1.0, atol=EXACT)
    # Hand-computed: vertex 2 of the equilateral triangle moved down by √3/4 halves its height, so its area.
    u = np.zeros((4, 2))
    u[2, 1] = -np.sqrt(3) / 4
    assert D.area_ratio(POSITION, TRIANGLES, u)[0] == pytest.approx(0.5, abs=EXACT)
    # Time series broadcast: (n_time, P, 2) → (n_time, T).
    series = np.stack([np.zeros((4, 2)), _map([[-1, 0], [0, 1]]), _map(2 * np.eye(2))])
    r = D.area_ratio(POSITION, TRIANGLES, series)
    assert r.shape == (3, 2)
    np.testing.assert_allclose(r, [[1, 1], [-1, -1], [4, 4]], atol=EXACT)
    with pytest.raises(ValueError):
        D.area_ratio(POSITION, TRIANGLES, np.zeros((3, 2)))


def test_length_ratio_by_hand():
    # Rotation and reflection keep lengths; a uniform stretch by a multiplies them by a.
    for matrix in (_rotation(-1.1), [[-1, 0], [0, 1]]):
        np.testing.assert_allclose(D.length_ratio(POSITION, BONDS, _map(matrix)), 1.0, atol=EXACT)
    np.testing.assert_allclose(D.length_ratio(POSITION, BONDS, _map(0.6 * np.eye(2))), 0.6, atol=EXACT)
    u = np.zeros((2, 4, 2))
    u[1, 1, 0] = -0.25                           # particle 1 moves a quarter of bond 0 towards particle 0
    r = D.length_ratio(POSITION, BONDS, u)
    assert r.shape == (2, 5) and r[1, 0] == pytest.approx(0.75, abs=EXACT)
    np.testing.assert_allclose(r[0], 1.0, atol=EXACT)


def test_min_over_time_and_first_inversion():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    ratio = np.array([[1.0, 1.0], [0.9, 0.2], [-0.5, 0.1], [0.3, -0.2]])
    low, when = D.min_over_time(ratio, t)
    assert low.tolist() == [-0.5, -0.2] and when.tolist() == [1.0, 1.5]
    assert D.first_inversion(ratio, t) == (0, 1.0, -0.5)
    assert D.first_inversion(ratio[:2], t[:2]) is None


def _synthetic(residual, events=None):
    """A dataset whose balance residual (W − sum of the energies) / max|W| is ``residual`` at each time."""
    n = len(residual)
    t = np.arange(n) * 0.5
    w = 2.0 * np.linspace(0, 1, n)               # max |W| = 2
    kinetic = 0.25 * w
    stored = 0.25 * w
    dissipated = 0.5 * w - 2.0 * np.asarray(residual)
    en = {"work_input": w, "energy_kinetic": kinetic, "energy_stored": stored, "energy_dissipated": dissipated,
          "energy_radiated": np.zeros(n)}
    ds = make_dataset(time=t, time_scale=1e-3, mn=np.array([[0, 0], [2, 0], [1, 1]]),
                      bonds=np.array([[0, 1], [1, 2], [0, 2]]), displacement=np.zeros((n, 3, 2)), energies=en,
                      events=events or {"time": [], "element": [], "from": [], "to": []})
    ds.attrs["energy_balance_residual"] = energy_balance(ds)
    return ds


def test_balance_series_on_synthetic_dataset():
    residual = np.array([0.0, 1e-6, -3e-6, 2e-6, 0.0])
    ds = _synthetic(residual)
    # The energies are built from the residual, so it comes back to rounding of O(1) sums (1e-15).
    np.testing.assert_allclose(D.balance_residual_series(ds), residual, rtol=0, atol=1e-15)
    assert energy_balance(ds) == pytest.approx(3e-6, abs=1e-15)
    assert energy_balance(ds) == np.abs(D.balance_residual_series(ds)).max()


def test_largest_jump_names_the_interval_and_its_events():
    # Residual small and smooth except a jump of +4e-3 over (1.5, 2.0]; events before, inside (one exactly at
    # t_b, which counts with it), and after.
    residual = np.array([0.0, 1e-6, 2e-6, 3e-6, 4e-3 + 3e-6, 4e-3 + 2e-6, 4e-3])
    events = {"time": [1.0, 1.6, 2.0, 2.4], "element": [0, 1, 2, 0], "from": [0, 0, 2, 1], "to": [1, 2, 0, 0]}
    ds = _synthetic(residual, events)
    j = D.largest_jump(ds)
    assert (j.t_a, j.t_b) == (1.5, 2.0)
    assert j.size == pytest.approx(4e-3, abs=1e-15)       # built exactly; rounding only
    assert [(e.time, e.element, e.before, e.after) for e in j.events] == [(1.6, 1, "stick", "lock"),
                                                                            (2.0, 2, "lock", "stick")]
    text = D.energy_warning(ds, 1e-4)
    assert text.startswith(f"energy-balance residual {energy_balance(ds):.2e}")
    assert "(1.5, 2]" in text and "element 1 (2,0)-(1,1) stick→lock" in text and "\n" not in text
    assert D.energy_warning(ds, 1.0) is None               # within tolerance: no warning


CASE = """
[lattice]
N = 4
[nonlinearity]
enabled = false
geometry = "linear"
[load]
amplitude = {amplitude}
[time]
end = 5.0
output_interval = 0.25
[boundary]
kind = "fixed"
fixed_N = 6
[solver]
rtol = 1e-9
atol = 1e-13
{solver}
[output]
receivers = [[0, 0]]
"""


def _case(tmp_path, name, amplitude=1.0e5, solver=""):
    d = tmp_path / name
    d.mkdir()
    (d / "case.toml").write_text(CASE.format(amplitude=amplitude, solver=solver))
    return d


def test_small_run_records_geometry_and_no_warnings(tmp_path):
    ds, _ = simulate(load_case(_case(tmp_path, "small")))
    # The near field's own triangles (the half-hexagon holds 3N² = 48 for N = 4), in the local numbering.
    lat = build_lattice(4)
    assert ds.sizes["triangle"] == len(lat.triangles) == 48
    mn = np.stack([ds.m.values, ds.n.values], axis=1)
    assert sorted(map(tuple, mn[ds.triangle_vertices.values].reshape(-1, 6).tolist())) == \
        sorted(map(tuple, lat.mn[lat.triangles].reshape(-1, 6).tolist()))
    # 0.1 MN is 0.009 force units. Measured: the triangle under the load, (-1,1), (0,0), (1,1), shrinks most,
    # to 0.980 of its area (0.78 at 1 MN: the linear response scales with the load), its bond (0,0)-(-1,1) to
    # 0.982 d0. The 0.9 bounds leave a factor ~5 in strain.
    assert 0.9 < ds.attrs["min_area_ratio"] < 1.0
    assert 0.9 < ds.attrs["min_length_ratio"] < 1.0
    assert ds.attrs["min_area_ratio"] == float(ds.triangle_min_area_ratio.min())
    assert ds.attrs["min_length_ratio"] == float(ds.element_min_length_ratio.min())
    assert 0 < ds.attrs["min_area_time"] <= 5.0
    assert ds.attrs["inverted_triangles"] == 0
    assert "energy_warning" not in ds.attrs and "interpenetration_warning" not in ds.attrs
    path = write_dataset(ds, tmp_path / "small.nc")
    with netCDF4.Dataset(path) as nc:
        for name in ("triangle_min_area_ratio", "triangle_min_area_time", "element_min_length_ratio"):
            v = nc.variables[name]
            assert v.units == "1" and "long_name" in v.ncattrs() and "_FillValue" not in v.ncattrs(), name
        assert "output times" in nc.variables["triangle_min_area_ratio"].long_name
        assert nc.variables["triangle_vertices"].dimensions == ("triangle", "vertex")


def test_inverted_triangles_warn(tmp_path):
    # A linear lattice knows nothing of collisions: at 1000 MN (90 force units) the loaded particle is pushed
    # several ℓ into the medium within the pulse, through its neighbours.
    ds, _ = simulate(load_case(_case(tmp_path, "huge", amplitude=1.0e9)))
    assert ds.attrs["min_area_ratio"] < 0 and ds.attrs["inverted_triangles"] > 0
    text = ds.attrs["interpenetration_warning"]
    assert "passed through each other" in text and "outside its validity" in text and "\n" not in text
    assert text.startswith(f"{ds.attrs['inverted_triangles']} triangle")
    # The first inversion comes no later than the deepest point of any inverted triangle, and after the start.
    t_first = ds.attrs["first_inversion_time"]
    inverted = ds.triangle_min_area_ratio.values < 0
    assert 0 < t_first <= ds.triangle_min_area_time.values[inverted].min()
    assert f"at t = {t_first:g} " in text


def test_cli_warns_on_energy_tolerance_even_quiet(tmp_path):
    # The linear run balances to a few 1e-9 at rtol 1e-9 (measured 3.7e-9 to t = 3); a tolerance of 1e-14 is
    # below any achievable residual, so the warning must appear, on stderr, with --quiet, and the exit status stays 0.
    d = _case(tmp_path, "cli", solver="energy_tolerance = 1e-14")
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "run", str(d), "--t-end", "2", "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    import xarray as xr

    with xr.open_dataset(d / "results" / "cli.nc") as ds:
        residual = ds.attrs["energy_balance_residual"]
        assert "energy_warning" in ds.attrs
    assert f"hexbem: warning: energy-balance residual {residual:.2e}" in proc.stderr
    assert "energy_tolerance" in proc.stderr
