"""Results as CF-style :class:`xarray.Dataset` objects, written atomically to netCDF.

The schema (relied on by later stages and the validation report):

- coordinates ``time`` (dimensionless, with ``time_s`` in seconds), ``particle`` (index) with ``m`` and
  ``n`` on it, ``component`` = ["x", "z"], ``element`` (index) with ``element_i`` and ``element_j``
  (endpoint particle indices), and the event log's own dimension ``event``;
- variables ``displacement(time, particle, component)``, ``velocity(...)``, ``state(time, element)``
  (int8 with ``flag_values``/``flag_meanings``), the energies ``energy_kinetic``, ``energy_stored``,
  ``energy_dissipated``, ``energy_radiated``, ``work_input`` (all on ``time``), and the event log
  ``event_time``, ``event_element``, ``event_from``, ``event_to``;
- with ``triangles`` (a run's): the ``triangle`` dimension with ``triangle_vertices(triangle, vertex)``
  (particle indices), ``triangle_min_area_ratio`` and ``triangle_min_area_time`` on it, and
  ``element_min_length_ratio`` on ``element`` (:mod:`hexbem.diagnostics`; minima over the output times).

Dimensionless variables carry ``units = "1"`` and an ``si_scale``/``si_units`` pair of attributes
(PRACTICE.md, xarray and netCDF). Files are written to a temporary name in the target directory and
renamed, so a reader never sees a half-written file.

>>> import numpy as np
>>> ds = make_dataset(time=np.array([0.0, 1.0]), time_scale=1e-3, mn=np.array([[0, 0], [2, 0]]),
...                   bonds=np.array([[0, 1]]), displacement=np.zeros((2, 2, 2)))
>>> ds.displacement.dims
('time', 'particle', 'component')
"""

from __future__ import annotations

import os
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__

STATE_FLAGS = {"flag_values": np.array([0, 1, 2], dtype=np.int8), "flag_meanings": "stick slip lock"}

REFERENCE = ("J.S. Hoving, K.N. van Dalen, A.V. Metrikine, A boundary method for the dynamic response "
             "of discrete lattices")

ENERGY_NAMES = {
    "energy_kinetic": "kinetic energy of the near field",
    "energy_stored": "energy stored in Kelvin-Voigt and lock springs",
    "energy_dissipated": "energy dissipated (viscous, Bingham, friction, lock release)",
    "energy_radiated": "energy radiated into the far field through the interface",
    "work_input": "work done by the external load",
}


def _dimensionless(values, dims, long_name, scale=None, si_units=None, **extra):
    attrs = {"units": "1", "long_name": long_name}
    if scale is not None:
        attrs.update(si_scale=float(scale), si_units=si_units)
    attrs.update(extra)
    return xr.Variable(dims, values, attrs)


def make_dataset(*, time, time_scale, mn, bonds, displacement, velocity=None, state=None, energies=None,
                 events=None, length_scale=None, velocity_scale=None, energy_scale=None, attrs=None,
                 title="hexbem time-domain response", triangles=None, triangle_min_area_ratio=None,
                 triangle_min_area_time=None, element_min_length_ratio=None) -> xr.Dataset:
    """Assemble a results Dataset. Arrays are dimensionless; the ``*_scale`` give one unit in SI.

    ``events`` is a mapping with arrays ``time``, ``element``, ``from``, ``to`` (or None).
    ``triangles`` (T, 3) are particle indices (positively oriented in x, z); with them come
    ``triangle_min_area_ratio`` and ``triangle_min_area_time`` (T,), the smallest signed-area ratio of each
    triangle over the output times and when. ``element_min_length_ratio`` (E,) is the smallest d/d0 of each
    element over the output times.
    """
    time = np.asarray(time, dtype=float)
    mn = np.asarray(mn)
    bonds = np.asarray(bonds)
    coords = {
        "time": ("time", time, {"units": "1", "long_name": "dimensionless time t ω0"}),
        "time_s": ("time", time * time_scale, {"units": "s", "long_name": "time"}),
        "particle": ("particle", np.arange(len(mn)), {"long_name": "particle index"}),
        "m": ("particle", mn[:, 0].astype(np.int32), {"long_name": "lattice index m (x = m/2)"}),
        "n": ("particle", mn[:, 1].astype(np.int32), {"long_name": "lattice index n (z = n sqrt(3)/2)"}),
        "component": ("component", np.array(["x", "z"]), {"long_name": "displacement component"}),
        "element": ("element", np.arange(len(bonds)), {"long_name": "element index"}),
        "element_i": ("element", bonds[:, 0].astype(np.int32), {"long_name": "first particle of element"}),
        "element_j": ("element", bonds[:, 1].astype(np.int32), {"long_name": "second particle of element"}),
    }
    data = {"displacement": _dimensionless(displacement, ("time", "particle", "component"),
                                           "particle displacement / l", length_scale, "m")}
    if velocity is not None:
        data["velocity"] = _dimensionless(velocity, ("time", "particle", "component"),
                                          "particle velocity / (l omega0)", velocity_scale, "m s-1")
    if state is not None:
        data["state"] = xr.Variable(("time", "element"), np.asarray(state, dtype=np.int8),
                                    {"long_name": "element motion state", **STATE_FLAGS})
    for name, values in (energies or {}).items():
        data[name] = _dimensionless(values, ("time",), ENERGY_NAMES[name], energy_scale, "J")
    if events is not None:
        data["event_time"] = xr.Variable(("event",), np.asarray(events["time"], dtype=float),
                                         {"units": "1", "long_name": "dimensionless time of the state event"})
        data["event_element"] = xr.Variable(("event",), np.asarray(events["element"], dtype=np.int32),
                                            {"long_name": "element index of the state event"})
        for key in ("from", "to"):
            data[f"event_{key}"] = xr.Variable(("event",), np.asarray(events[key], dtype=np.int8),
                                               {"long_name": f"state {key} which the element switched",
                                                **STATE_FLAGS})
    if triangles is not None:
        triangles = np.asarray(triangles).reshape(-1, 3)
        coords["triangle"] = ("triangle", np.arange(len(triangles)), {"long_name": "triangle index"})
        coords["triangle_vertices"] = (("triangle", "vertex"), triangles.astype(np.int32),
                                       {"long_name": "particle indices of the triangle's vertices, positively "
                                                     "oriented in (x, z)"})
    if triangle_min_area_ratio is not None:
        data["triangle_min_area_ratio"] = _dimensionless(
            np.asarray(triangle_min_area_ratio, dtype=float), ("triangle",),
            "smallest signed-area ratio (deformed / reference) of the triangle over the run's output times "
            "(negative: inverted)")
    if triangle_min_area_time is not None:
        data["triangle_min_area_time"] = _dimensionless(
            np.asarray(triangle_min_area_time, dtype=float), ("triangle",),
            "dimensionless time t omega0 of the output time with the smallest signed-area ratio", time_scale, "s")
    if element_min_length_ratio is not None:
        data["element_min_length_ratio"] = _dimensionless(
            np.asarray(element_min_length_ratio, dtype=float), ("element",),
            "smallest length ratio d/d0 of the element over the run's output times")
    ds = xr.Dataset(data, coords={k: xr.Variable(*v) for k, v in coords.items()})
    ds.attrs.update({
        "Conventions": "CF-1.11",
        "title": title,
        "source": f"hexbem {__version__}",
        "history": f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} created by hexbem {__version__}",
        "references": REFERENCE,
        "hexbem_version": __version__,
    })
    ds.attrs.update(attrs or {})
    return ds


def write_dataset(ds: xr.Dataset, path) -> Path:
    """Write ``ds`` to netCDF at ``path`` atomically (temporary file in the same directory, then rename).

    Float variables get no ``_FillValue`` (nothing is missing) and attributes that netCDF cannot hold
    (booleans, None) are converted to int / string.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds = ds.copy()
    for obj in [ds, *ds.variables.values()]:
        for key, value in list(obj.attrs.items()):
            if isinstance(value, bool):
                obj.attrs[key] = int(value)
            elif value is None:
                obj.attrs[key] = "none"
    encoding = {name: {"_FillValue": None} for name, var in ds.variables.items()
                if np.issubdtype(var.dtype, np.floating)}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".nc.tmp")
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
        os.chmod(tmp, 0o644)   # mkstemp creates 0600; results are meant to be shared
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_dataset(path) -> xr.Dataset:
    """Open a hexbem results or kernel file fully into memory (the file is closed on return)."""
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()
