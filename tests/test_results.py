"""Results files: CF attributes, the schema, atomic writing and a round trip through xarray.open_dataset."""

import netCDF4
import numpy as np
import pytest
import xarray as xr

from hexbem.results import make_dataset, read_dataset, write_dataset


def _example():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 2, 5)
    return make_dataset(
        time=t, time_scale=1.118e-3, mn=np.array([[0, 0], [2, 0], [1, 1]]), bonds=np.array([[0, 1], [1, 2]]),
        displacement=rng.standard_normal((5, 3, 2)), velocity=rng.standard_normal((5, 3, 2)),
        state=np.array([[0, 0], [1, 0], [1, 2], [0, 2], [0, 0]]),
        energies={"energy_kinetic": rng.random(5), "work_input": rng.random(5)},
        events={"time": [0.4, 0.9], "element": [0, 1], "from": [0, 0], "to": [1, 2]},
        length_scale=0.2, velocity_scale=178.9, energy_scale=2.2e6, attrs={"complete": True, "case": "x"})


def test_round_trip(tmp_path):
    ds = _example()
    path = write_dataset(ds, tmp_path / "results" / "run.nc")
    back = xr.open_dataset(path)
    try:
        for name in ("displacement", "velocity", "state", "energy_kinetic", "event_time", "event_to"):
            np.testing.assert_array_equal(back[name].values, ds[name].values)
        assert back.state.dtype == np.int8 and back.state.attrs["flag_meanings"] == "stick slip lock"
        assert back.attrs["Conventions"] == "CF-1.11" and back.attrs["complete"] == 1
        assert back.time_s.attrs["units"] == "s" and np.issubdtype(back.time_s.dtype, np.floating)
        assert list(back.component.values) == ["x", "z"]
        for name, var in back.data_vars.items():
            assert "long_name" in var.attrs, name
            if var.dtype.kind == "f":
                assert "units" in var.attrs, name
    finally:
        back.close()
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["run.nc"]   # no temporary left
    with netCDF4.Dataset(path) as nc:   # nothing is missing, so no float variable carries a fill value
        assert "_FillValue" not in nc.variables["displacement"].ncattrs()


def test_failed_write_leaves_old_file(tmp_path, monkeypatch):
    path = write_dataset(_example(), tmp_path / "run.nc")
    before = path.read_bytes()

    def boom(self, *a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", boom)
    changed = _example()
    changed["displacement"] = changed.displacement + 1.0
    # The failure reaches the caller (a run must not believe its results were written) ...
    with pytest.raises(OSError, match="disk full"):
        write_dataset(changed, path)
    # ... and the old file is intact, byte for byte, with no temporary left beside it.
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["run.nc"]
    monkeypatch.undo()
    back = read_dataset(path)
    np.testing.assert_array_equal(back.displacement.values, _example().displacement.values)
    assert back.attrs["case"] == "x" and back.attrs["complete"] == 1
