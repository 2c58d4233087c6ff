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
import re
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__
from .atomic import atomic_path

STATE_FLAGS = {"flag_values": np.array([0, 1, 2], dtype=np.int8), "flag_meanings": "stick slip lock"}

REFERENCE = ("J.S. Hoving, K.N. van Dalen, A.V. Metrikine, A boundary method for the dynamic response "
             "of discrete lattices")

ENERGY_NAMES = {
    "energy_kinetic": "kinetic energy of the near field",
    "energy_stored": "energy stored in Kelvin-Voigt and lock springs",
    "energy_dissipated": "energy dissipated (viscous, Bingham, friction, lock impacts)",
    "energy_dissipated_viscous": "energy dissipated by the Kelvin-Voigt dashpots C_e",
    "energy_dissipated_bingham": "energy dissipated by the Bingham dashpots C_f of slipping elements",
    "energy_dissipated_friction": "energy dissipated by friction F_cr of slipping elements",
    "energy_dissipated_lock": "kinetic energy lost in the inelastic lock impacts",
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
                 triangle_min_area_time=None, element_min_length_ratio=None, receivers=None, loads=None,
                 force_scale=None) -> xr.Dataset:
    """Assemble a results Dataset. Arrays are dimensionless; the ``*_scale`` give one unit in SI.

    ``events`` is a mapping with arrays ``time``, ``element``, ``from``, ``to`` (or None).
    ``triangles`` (T, 3) are particle indices (positively oriented in x, z); with them come
    ``triangle_min_area_ratio`` and ``triangle_min_area_time`` (T,), the smallest signed-area ratio of each
    triangle over the output times and when. ``element_min_length_ratio`` (E,) is the smallest d/d0 of each
    element over the output times. ``receivers`` ((m, n) pairs of particles among ``mn``) adds the
    ``receiver`` dimension, named "(m, n)", with ``receiver_particle``, ``receiver_m``, ``receiver_n`` and the
    histories ``receiver_displacement`` (and ``receiver_velocity``) on it. ``loads``
    (:class:`hexbem.loads.Load` objects, dimensionless) adds the ``load`` dimension with ``load_m``,
    ``load_n``, ``load_direction(load, component)`` and the force history ``load_force(time, load)``
    (``force_scale`` newtons per unit).
    """
    time = np.asarray(time, dtype=float)
    mn = np.asarray(mn)
    bonds = np.asarray(bonds)
    coords = {
        "time": ("time", time, {"units": "1", "long_name": "dimensionless time t ω0", "axis": "T",
                                "si_scale": float(time_scale), "si_units": "s"}),
        "time_s": ("time", time * time_scale, {"units": "s", "standard_name": "time", "long_name": "time"}),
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
    if receivers is not None:
        index = {(int(m), int(n)): i for i, (m, n) in enumerate(mn.tolist())}
        try:
            rec = np.array([index[(int(m), int(n))] for m, n in receivers], dtype=np.int32)
        except KeyError as exc:
            raise ValueError(f"receiver {exc.args[0]} is not a particle of the results") from None
        pairs = mn[rec].reshape(-1, 2)
        coords["receiver"] = ("receiver", np.array([f"({m}, {n})" for m, n in pairs.tolist()], dtype=object),
                              {"long_name": "receiver particle (m, n)"})
        coords["receiver_particle"] = ("receiver", rec, {"long_name": "particle index of the receiver"})
        coords["receiver_m"] = ("receiver", pairs[:, 0].astype(np.int32), {"long_name": "lattice index m"})
        coords["receiver_n"] = ("receiver", pairs[:, 1].astype(np.int32), {"long_name": "lattice index n"})
        data["receiver_displacement"] = _dimensionless(
            np.asarray(displacement)[:, rec], ("time", "receiver", "component"),
            "receiver displacement / l", length_scale, "m")
        if velocity is not None:
            data["receiver_velocity"] = _dimensionless(
                np.asarray(velocity)[:, rec], ("time", "receiver", "component"),
                "receiver velocity / (l omega0)", velocity_scale, "m s-1")
    if loads is not None:
        loads = list(loads)
        coords["load"] = ("load", np.arange(len(loads), dtype=np.int32), {"long_name": "load index"})
        coords["load_m"] = ("load", np.array([ld.particle[0] for ld in loads], np.int32),
                            {"long_name": "lattice index m of the loaded particle"})
        coords["load_n"] = ("load", np.array([ld.particle[1] for ld in loads], np.int32),
                            {"long_name": "lattice index n of the loaded particle"})
        data["load_direction"] = xr.Variable(("load", "component"),
                                             np.array([ld.direction for ld in loads], float).reshape(-1, 2),
                                             {"units": "1", "long_name": "unit direction (x, z) of the load"})
        data["load_force"] = _dimensionless(np.stack([ld.signal.value(time) for ld in loads], axis=1)
                                            if loads else np.zeros((len(time), 0)), ("time", "load"),
                                            "load force / (M omega0^2 l)", force_scale, "N")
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


def check_writable(path, what: str = "output", suffixes: tuple[str, ...] | None = None,
                   directory: bool = False) -> Path:
    """Check, before any work, that a file (or with ``directory``, files in a directory) can be written at
    ``path``; raise ``ValueError`` (one line naming ``what``, e.g. the option ``--out``) if a file is asked
    for and ``path`` is a directory, if its suffix is not in ``suffixes``, or if it lies in a place that
    cannot be created or written. Nothing is left behind.

    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> check_writable(d, "--out")   # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ValueError: --out ... is a directory; give a file name such as .../run.nc
    >>> check_writable(d, "--out", directory=True) == Path(d)
    True
    """
    path = Path(path)
    if not directory and path.is_dir():
        raise ValueError(f"{what} {path} is a directory; give a file name such as {path / 'run.nc'}")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ValueError(f"{what} {path}: the file name must end in {' or '.join(suffixes)}")
    parent = path if directory else path.parent
    while not parent.exists() and parent.parent != parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{what} {path}: {parent} is a file, so the directory cannot be created")
    try:   # os.access says yes to root everywhere, and nothing of special file systems: try it
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".hexbem-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"{what} {path}: cannot write in {parent} ({exc.strerror})") from None
    if not directory and path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{what} {path}: the existing file is not writable")
    return path


def write_dataset(ds: xr.Dataset, path) -> Path:
    """Write ``ds`` to netCDF at ``path`` atomically (temporary file in the same directory, then rename).

    Float variables get no ``_FillValue`` (nothing is missing) and attributes that netCDF cannot hold
    (booleans, None) are converted to int / string. The values are written as they are (dimensionless,
    with their ``si_scale`` attributes). Returns the path.

    >>> import tempfile, pathlib
    >>> ds = make_dataset(time=np.array([0.0, 1.0]), time_scale=1e-3, mn=np.array([[0, 0], [2, 0]]),
    ...                   bonds=np.array([[0, 1]]), displacement=np.zeros((2, 2, 2)))
    >>> write_dataset(ds, pathlib.Path(tempfile.mkdtemp()) / "runs" / "a.nc").name
    'a.nc'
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
    with atomic_path(path, ".nc.tmp") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    return path


def read_dataset(path) -> xr.Dataset:
    """Open a hexbem results or kernel file fully into memory (the file is closed on return)."""
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()


def open_results(path) -> xr.Dataset:
    """The results of a run (``hexbem run`` or :func:`hexbem.simulate` written with :func:`write_dataset`),
    read fully into memory: the schema of this module, dimensionless with ``si_scale`` attributes.

    Raises ``ValueError`` with one line when ``path`` is missing, is not netCDF, or is not hexbem results.

    >>> import hexbem, tempfile, pathlib
    >>> ds = make_dataset(time=np.array([0.0, 1.0]), time_scale=1e-3, mn=np.array([[0, 0], [2, 0]]),
    ...                   bonds=np.array([[0, 1]]), displacement=np.zeros((2, 2, 2)))
    >>> path = write_dataset(ds, pathlib.Path(tempfile.mkdtemp()) / "run.nc")
    >>> hexbem.open_results(path).displacement.shape
    (2, 2, 2)
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such results file")
    try:
        ds = read_dataset(path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable netCDF file ({exc})") from None
    if "displacement" not in ds and "receiver_displacement" not in ds or "hexbem_version" not in ds.attrs:
        raise ValueError(f"{path}: not a hexbem results file (no displacement or receiver_displacement, "
                         "or no hexbem_version attribute)")
    return ds


def to_si(ds: xr.Dataset) -> xr.Dataset:
    """A copy of a results Dataset in SI units: every variable with an ``si_scale`` attribute is multiplied by
    it and takes ``units = si_units``; the ``time`` coordinate becomes seconds (``standard_name = "time"``),
    with the dimensionless time kept as ``time_dimensionless``.

    The scales are those of the case's medium (:mod:`hexbem.units`): length ℓ, time 1/ω0, force
    M ω0² ℓ, energy M ω0² ℓ².

    >>> ds = make_dataset(time=np.array([0.0, 2.0]), time_scale=1e-3, mn=np.array([[0, 0], [2, 0]]),
    ...                   bonds=np.array([[0, 1]]), displacement=np.ones((2, 2, 2)), length_scale=0.2)
    >>> si = to_si(ds)
    >>> si.time.values.tolist(), si.time.attrs["units"], float(si.displacement.max()), si.displacement.units
    ([0.0, 0.002], 's', 0.2, 'm')
    """
    out = ds.copy()
    for name, var in ds.variables.items():
        if name == "time" or "si_scale" not in var.attrs:
            continue
        attrs = {k: v for k, v in var.attrs.items() if k not in ("si_scale", "si_units")}
        attrs["units"] = var.attrs.get("si_units", "1")
        # "particle displacement / l" names the dimensionless quantity; in SI it is the displacement itself.
        attrs["long_name"] = re.sub(r"\s+/\s+(\(.*\)|\S+)$", "", str(attrs.get("long_name", name)))
        out[name] = xr.Variable(var.dims, var.values * var.attrs["si_scale"], attrs)
    if "time_s" in ds.coords:
        dimless = ds["time"].variable.copy()
        out = out.drop_vars("time_s").assign_coords(
            time=xr.Variable("time", ds["time_s"].values, {"units": "s", "standard_name": "time", "axis": "T",
                                                           "long_name": "time"}),
            time_dimensionless=dimless)
    out.attrs["units_system"] = "SI"
    return out
