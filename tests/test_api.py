"""The top-level Python API: cases from dicts and edits, in-memory runs, results files, the Laplace solve."""

import numpy as np
import pytest

import hexbem
from hexbem.case import CaseError

SMALL = {"lattice": {"N": 3}, "boundary": {"kind": "fixed", "fixed_N": 5}, "time": {"end": 4.0},
         "load": {"amplitude": 1.0e6}}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    case = hexbem.Case.from_dict(SMALL, directory=d)
    return case, d, hexbem.simulate(case)


def test_the_api_names_are_documented():
    for name in hexbem.__all__[1:]:
        obj = getattr(hexbem, name)
        assert obj.__doc__ and len(obj.__doc__) > 40, name
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        hexbem.simulat


def test_from_dict_is_validated_like_a_case_file():
    with pytest.raises(CaseError, match=r"^<dict>: \[load\] amplitude = -1.0 is out of range; it must be > 0$"):
        hexbem.Case.from_dict({"load": {"amplitude": -1.0}})
    with pytest.raises(CaseError, match=r"^<dict>: unknown section 'lattise'; did you mean 'lattice'\?$"):
        hexbem.Case.from_dict({"lattise": {}})
    with pytest.raises(CaseError, match="a case is a dict of sections, got list"):
        hexbem.Case.from_dict([1, 2])


def test_replace_changes_keys_and_keeps_the_rest():
    case = hexbem.load_case(hexbem.shipped_case_path("nonlinear-N8-2MN"))
    new = case.replace({"load.amplitude": 1.5e6, "time.end": 30.0}, lattice={"N": 6, "perturbation": 0.0})
    assert (new.load.amplitude, new.time.end, new.lattice.N, new.lattice.perturbation) == (1.5e6, 30.0, 6, 0.0)
    assert new.nonlinearity == case.nonlinearity and new.directory == case.directory
    assert case.load.amplitude == 2.0e6            # the original is untouched
    # The edited case's TOML is its own, and reads back to the same case.
    again = hexbem.Case.from_dict(__import__("tomllib").loads(new.to_toml()), directory=new.directory)
    assert again.load == new.load and again.lattice == new.lattice
    with pytest.raises(CaseError, match=r"\[time\] end = 0.0 is out of range"):
        case.replace({"time.end": 0.0})
    with pytest.raises(CaseError, match="'load.amplitude' is a value, not a section"):
        case.replace({"load.amplitude.x": 1.0})


def test_default_receivers_fit_every_near_field():
    # The paper's (8, 4) does not exist for N <= 5; such a case must not fail on a key the user never wrote.
    for N in range(1, 13):
        case = hexbem.Case.from_dict({"lattice": {"N": N}})
        m, n = case.output.receivers[-1]
        assert (m + n) % 2 == 0 and 0 <= n <= N and abs(m) <= 2 * N - n
        assert case.output.receivers[0] == (0, 0)
        assert ((8, 4) in case.output.receivers) == (N >= 6)


def test_simulate_runs_in_memory(small_run, tmp_path, monkeypatch):
    case, d, ds = small_run
    assert ds.attrs["complete"] == 1 and float(ds.time[-1]) == 4.0
    assert sorted(p.name for p in d.iterdir()) == []            # nothing written beside the case
    # The receivers are a coordinate the analyst selects by name.
    assert list(ds.receiver.values) == ["(0, 0)", "(3, 1)"]
    u = ds.receiver_displacement.sel(receiver="(0, 0)", component="z")
    k = int(ds.receiver_particle.sel(receiver="(0, 0)"))
    np.testing.assert_array_equal(u.values, ds.displacement.isel(particle=k).sel(component="z").values)
    assert (int(ds.m[k]), int(ds.n[k])) == (0, 0)
    assert float(u[-1]) > 0                                     # the load pushes into the ground
    with pytest.raises(CaseError, match="t_end must be a number > 0"):
        hexbem.simulate(case, t_end=-1.0)
    with pytest.raises(CaseError, match="expected a hexbem.Case"):
        hexbem.simulate({"lattice": {"N": 3}})


def test_energy_dissipation_by_kind_adds_up(small_run):
    _, _, ds = small_run
    kinds = sum(ds[f"energy_dissipated_{k}"] for k in ("viscous", "bingham", "friction", "lock"))
    np.testing.assert_allclose(kinds.values, ds.energy_dissipated.values, rtol=0, atol=1e-15)
    assert float(ds.energy_dissipated_viscous[-1]) > 0


def test_output_variables_select_the_fields(tmp_path):
    case = hexbem.Case.from_dict({**SMALL, "output": {"variables": ["displacement"], "receivers": [[0, 0]]}},
                                 directory=tmp_path)
    ds = hexbem.simulate(case, t_end=1.0)
    assert "displacement" in ds and "receiver_displacement" in ds
    for gone in ("velocity", "receiver_velocity", "state", "energy_kinetic", "work_input"):
        assert gone not in ds, gone
    assert "energy_balance_residual" in ds.attrs          # computed before the fields were dropped
    path = hexbem.write_results(ds, tmp_path / "out" / "run.nc")
    back = hexbem.open_results(path)
    assert set(back.data_vars) == set(ds.data_vars) and list(back.receiver.values) == ["(0, 0)"]


def test_open_results_refuses_what_is_not_results(tmp_path):
    with pytest.raises(ValueError, match="no such results file"):
        hexbem.open_results(tmp_path / "missing.nc")
    (tmp_path / "junk.nc").write_bytes(b"not netcdf")
    with pytest.raises(ValueError, match="not a readable netCDF file"):
        hexbem.open_results(tmp_path / "junk.nc")


def test_to_si_uses_the_medium_scales(small_run):
    case, _, ds = small_run
    si = hexbem.to_si(ds)
    med = case.medium
    assert si.time.attrs == {"units": "s", "standard_name": "time", "axis": "T", "long_name": "time"}
    np.testing.assert_allclose(si.time.values, ds.time.values / med.omega0, rtol=1e-14)
    np.testing.assert_allclose(si.displacement.values, ds.displacement.values * med.spacing, rtol=1e-14)
    np.testing.assert_allclose(si.energy_kinetic.values, ds.energy_kinetic.values * med.scale("energy"), rtol=1e-14)
    assert si.displacement.attrs["units"] == "m" and si.displacement.attrs["long_name"] == "particle displacement"
    assert si.velocity.attrs["units"] == "m s-1" and "si_scale" not in si.velocity.attrs
    np.testing.assert_array_equal(si.time_dimensionless.values, ds.time.values)


def test_laplace_response_of_fixed_and_bem_agree(tmp_path):
    # Independent check: for Re s > 0 a big lattice with fixed edges converges exponentially to the half-plane
    # (hexbem.conventions §5). Measured here: 9.5e-13 relative at fixed_N = 20, 1e-16 at 30; 1e-11 leaves a
    # margin of 10 for rounding in the sparse solve, and would fail for a wrong β or a wrong Γ closure.
    base = hexbem.Case.from_dict({"lattice": {"N": 3}, "output": {"receivers": [[0, 0], [3, 1]]}},
                                 directory=tmp_path)
    s = np.array([0.5 + 0.3j, 1.0 - 1.0j, 2.0])
    bem = hexbem.laplace_response(base, s)
    fixed = hexbem.laplace_response(base.replace({"boundary.kind": "fixed", "boundary.fixed_N": 20}), s)
    assert bem.shape == (3, 2, 2)
    err = np.abs(bem - fixed).max() / np.abs(bem).max()
    assert err < 1e-11, err
    # Linear in the load, and reciprocal: a load at (3, 1) in z gives at (0, 0) what (0, 0) gives at (3, 1).
    twice = hexbem.laplace_response(base.replace({"load.amplitude": 2 * base.load.amplitude}), s)
    np.testing.assert_allclose(twice, 2 * bem, rtol=1e-12)
    other = hexbem.laplace_response(base.replace({"load.particle": [3, 1]}), s, receivers=[(0, 0)])
    np.testing.assert_allclose(other[:, 0, 1], bem[:, 1, 1], rtol=1e-9)
    with pytest.raises(CaseError, match="Re s > 0"):
        hexbem.laplace_response(base, [-1.0])
    with pytest.raises(CaseError, match=r"receivers must be \(m, n\) pairs"):
        hexbem.laplace_response(base, 1.0, receivers=[(0,)])


def test_shipped_cases_are_found():
    names = hexbem.shipped_cases()
    assert {"linear-N8", "nonlinear-N8-2MN", "nonlinear-N24-2MN"} <= set(names)
    assert hexbem.load_case(hexbem.shipped_case_path("linear-N8")).name == "linear-N8"
