"""A sweep's summary: one Dataset over its variants, rebuilt from the per-variant files, with statistics.

:func:`build_summary` reads ``runs/<name>.nc`` and ``runs/<name>.json`` of every variant (the summary is
never the only copy of a result) into an :class:`xarray.Dataset` with a ``variant`` dimension whose
coordinates are the varied keys (named as in the sweep file, e.g. ``"lattice.seed"``) and holds

- ``status`` ("ok" / "failed"), ``reason`` (one line), ``wall_time`` (s), ``variant_name``;
- ``receiver_displacement(variant, time, receiver, component)`` (NaN where a variant has no value);
- ``final_displacement(variant, receiver, component)``, the displacement at the last common time;
- ``event_count(variant, transition)``: events by kind ("stick→slip", …);
- ``element_slips``, ``element_locks`` ``(variant, element)``: how often each element went into slip, lock;
- ``final_energy(variant, energy)``: the energies at the end;
- ``inverted_triangles(variant)`` and ``first_inversion_time(variant)`` (NaN if none): runs in which particles
  passed through each other, so that from then on the model is outside its validity (:mod:`hexbem.diagnostics`);

and the statistics over ``statistics_over`` (default ``lattice.seed``) for every combination of the
other varied keys (the ``group`` dimension, with those keys as coordinates ``group:<key>``): the mean,
standard deviation and 5 %, 50 %, 95 % quantiles (``statistic`` dimension) of the receiver histories and
the final values (``*_stats``), and ``lock_probability``, ``slip_probability`` ``(group, element)``: the
share of the group's variants in which each element locked / slipped at least once. The statistics are over
the variants of ``in_statistics(variant)`` (:func:`in_statistics`): complete and without an inverted triangle
(``group_size`` counts them).
Quantities are dimensionless like the runs' (``si_scale`` attributes kept).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

__all__ = ["build_summary", "in_statistics", "inverted_left_out", "TRANSITIONS", "STATISTICS"]

STATE_NAMES = ("stick", "slip", "lock")
TRANSITIONS = tuple((a, b) for a in range(3) for b in range(3) if a != b)
STATISTICS = ("mean", "std", "q05", "q50", "q95")
ENERGIES = ("energy_kinetic", "energy_stored", "energy_dissipated", "energy_radiated", "work_input")


def _transition_names():
    return [f"{STATE_NAMES[a]}→{STATE_NAMES[b]}" for a, b in TRANSITIONS]


def _read(path: Path):
    from .results import read_dataset

    try:
        return read_dataset(path)
    except (OSError, ValueError):
        return None


def _variant_arrays(ds, n_elements):
    """Event counts by transition and per-element slips and locks of one run."""
    counts = np.zeros(len(TRANSITIONS), int)
    slips, locks = np.zeros(n_elements, int), np.zeros(n_elements, int)
    if ds is None or "event_from" not in ds:
        return counts, slips, locks
    a, b = np.asarray(ds.event_from.values, int), np.asarray(ds.event_to.values, int)
    e = np.asarray(ds.event_element.values, int)
    for k, (x, y) in enumerate(TRANSITIONS):
        counts[k] = int(((a == x) & (b == y)).sum())
    np.add.at(slips, e[b == 1], 1)
    np.add.at(locks, e[b == 2], 1)
    return counts, slips, locks


def _stats(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """mean, std, q05, q50, q95 along ``axis`` (NaN-aware), stacked on a new first axis."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN slices: a group with no complete variant
        return np.stack([np.nanmean(values, axis), np.nanstd(values, axis),
                         *np.nanquantile(values, [0.05, 0.5, 0.95], axis=axis)])


def build_summary(spec, variants, runs_dir, names, attrs=None) -> xr.Dataset:
    """The summary Dataset of a sweep (see the module docstring) from the files in ``runs_dir``; ``names``
    are the variants' file names (:meth:`hexbem.engine.Engine.name`)."""
    runs_dir = Path(runs_dir)
    records, datasets = [], []
    for v, n in zip(variants, names):
        try:
            rec = json.loads((runs_dir / f"{n}.json").read_text())
        except (OSError, ValueError):
            rec = {"status": "failed", "reason": "no record on disk (not run yet, or interrupted)", "wall": 0.0}
        ds = _read(runs_dir / f"{n}.nc") if (runs_dir / f"{n}.nc").is_file() else None
        records.append(rec)
        datasets.append(ds)
    ok = [ds for ds, r in zip(datasets, records) if ds is not None and r.get("status") == "ok"]
    first = next((ds for ds in datasets if ds is not None), None)
    n_var = len(variants)
    coords = {"variant": ("variant", np.arange(n_var)),
              "variant_name": ("variant", np.array(names, dtype=object))}
    for key in spec.keys:
        coords[key] = ("variant", np.array([v.values[key] for v in variants]), {"long_name": f"case key {key}"})
    data = {
        "status": ("variant", np.array([r.get("status", "failed") for r in records], dtype=object)),
        "reason": ("variant", np.array([r.get("reason", "") for r in records], dtype=object)),
        "wall_time": ("variant", np.array([float(r.get("wall", 0.0)) for r in records]),
                      {"units": "s", "long_name": "wall time of the variant's run"}),
    }
    if first is not None:
        # The output times of the shortest complete run are common to all (same interval, maybe other ends).
        t = np.asarray((min(ok, key=lambda d: d.sizes["time"]) if ok else first).time.values)
        rec_names = list(first.receiver.values) if "receiver" in first.coords else []
        n_el = first.sizes.get("element", 0)
        U = np.full((n_var, len(t), len(rec_names), 2), np.nan)
        counts = np.zeros((n_var, len(TRANSITIONS)), int)
        slips, locks = np.zeros((n_var, n_el), int), np.zeros((n_var, n_el), int)
        energy = np.full((n_var, len(ENERGIES)), np.nan)
        inverted, t_inv = np.zeros(n_var, int), np.full(n_var, np.nan)
        for i, ds in enumerate(datasets):
            if ds is None:
                continue
            inverted[i] = int(ds.attrs.get("inverted_triangles", 0))
            t_inv[i] = float(ds.attrs.get("first_inversion_time", np.nan))
            if rec_names and "receiver_displacement" in ds:
                u = ds.receiver_displacement.values
                m = min(len(t), u.shape[0])
                U[i, :m] = u[:m]
            counts[i], slips[i], locks[i] = _variant_arrays(ds, n_el)
            energy[i] = [float(ds[e].values[min(len(t), ds.sizes["time"]) - 1]) if e in ds else np.nan
                         for e in ENERGIES]
        si = first.receiver_displacement.attrs if "receiver_displacement" in first else {}
        scale = {k: si[k] for k in ("si_scale", "si_units") if k in si}
        coords.update(time=("time", t, dict(first.time.attrs)), receiver=("receiver", np.array(rec_names, dtype=object)),
                      component=("component", np.array(["x", "z"])),
                      transition=("transition", np.array(_transition_names(), dtype=object)),
                      element=("element", np.arange(n_el)), energy=("energy", np.array(ENERGIES, dtype=object)))
        for name in ("element_i", "element_j"):
            if name in first.coords:
                coords[name] = ("element", first[name].values)
        data.update(
            receiver_displacement=(("variant", "time", "receiver", "component"), U,
                                   {"units": "1", "long_name": "receiver displacement / l", **scale}),
            final_displacement=(("variant", "receiver", "component"), U[:, -1],
                                {"units": "1", "long_name": "receiver displacement / l at the last common time",
                                 **scale}),
            event_count=(("variant", "transition"), counts, {"long_name": "number of state events by kind"}),
            element_slips=(("variant", "element"), slips, {"long_name": "events into slip of each element"}),
            element_locks=(("variant", "element"), locks, {"long_name": "events into lock of each element"}),
            final_energy=(("variant", "energy"), energy, {"units": "1", "long_name": "energies at the end"}),
            inverted_triangles=("variant", inverted, {"long_name": "near-field triangles that were inverted"}),
            first_inversion_time=("variant", t_inv, {"units": "1", "long_name": "time of the first inverted "
                                                     "triangle (dimensionless; NaN: none)"}),
        )
    out = xr.Dataset({k: xr.Variable(*v) for k, v in data.items()},
                     coords={k: xr.Variable(*v) for k, v in coords.items()})
    out.attrs.update(attrs or {})
    out.attrs.update(sweep=spec.name, statistics_over=spec.statistics_over, combine=spec.combine,
                     variants=n_var, variants_ok=int((out.status == "ok").sum()),
                     variants_failed=int((out.status != "ok").sum()))
    return _with_statistics(out, spec)


def in_statistics(summary: xr.Dataset) -> np.ndarray:
    """(variant,) bool: the variants that enter the statistics and the sweep's figures — complete (status "ok")
    and without an inverted near-field triangle (after an inversion particles have passed through each
    other and the run is outside the model's validity, :mod:`hexbem.diagnostics`)."""
    if "in_statistics" in summary:
        return summary.in_statistics.values.astype(bool)
    ok = summary.status.values == "ok"
    if "inverted_triangles" in summary:
        ok &= summary.inverted_triangles.values == 0
    return ok


def inverted_left_out(summary: xr.Dataset) -> np.ndarray:
    """(variant,) bool: the complete variants that :func:`in_statistics` leaves out (they inverted a triangle)."""
    return (summary.status.values == "ok") & ~in_statistics(summary)


def _with_statistics(out: xr.Dataset, spec) -> xr.Dataset:
    """Add the statistics over ``spec.statistics_over`` for every combination of the other varied keys."""
    if "receiver_displacement" not in out:
        return out
    others = [k for k in spec.keys if k != spec.statistics_over]
    ok = in_statistics(out)
    out["in_statistics"] = ("variant", ok.astype(np.int8),
                            {"long_name": "the variant enters the statistics: complete, and no triangle inverted",
                             "flag_values": np.array([0, 1], dtype=np.int8), "flag_meanings": "left_out included"})
    keys = [tuple(out[k].values[i].item() for k in others) for i in range(out.sizes["variant"])]
    groups = list(dict.fromkeys(keys))
    stat = {name: [] for name in ("receiver_displacement", "final_displacement", "event_count")}
    lock_p, slip_p, n_ok = [], [], []
    for g in groups:
        members = np.array([k == g for k in keys]) & ok
        n_ok.append(int(members.sum()))
        for name in stat:
            values = out[name].values[members].astype(float)
            stat[name].append(_stats(values) if len(values) else
                              np.full((len(STATISTICS),) + out[name].shape[1:], np.nan))
        lock_p.append((out.element_locks.values[members] > 0).mean(axis=0) if members.any()
                      else np.full(out.sizes["element"], np.nan))
        slip_p.append((out.element_slips.values[members] > 0).mean(axis=0) if members.any()
                      else np.full(out.sizes["element"], np.nan))
    coords = {"group": np.arange(len(groups)), "statistic": np.array(STATISTICS, dtype=object)}
    for j, k in enumerate(others):
        coords[f"group:{k}"] = ("group", np.array([g[j] for g in groups]))
    out = out.assign_coords(coords)
    for name, values in stat.items():
        dims = ("group", "statistic") + out[name].dims[1:]
        out[f"{name}_stats"] = (dims, np.asarray(values), {**out[name].attrs,
                                                           "long_name": f"{out[name].attrs.get('long_name', name)}: "
                                                                        f"statistics over {spec.statistics_over}"})
    out["lock_probability"] = (("group", "element"), np.asarray(lock_p),
                               {"units": "1", "long_name": "share of the group's variants in the statistics in "
                                                           "which the element locked at least once"})
    out["slip_probability"] = (("group", "element"), np.asarray(slip_p),
                               {"units": "1", "long_name": "share of the group's variants in the statistics in "
                                                           "which the element slipped at least once"})
    out["group_size"] = ("group", np.array(n_ok), {"long_name": "variants of the group in the statistics (complete, no inverted triangle)"})
    return out
