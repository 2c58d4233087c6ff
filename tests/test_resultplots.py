"""The standard figures of a results file (hexbem.resultplots) on a real, tiny nonlinear run.

The run (N = 4 inside a Γ-fixed N = 5 lattice, perturbed, 2 MN, to t = 6) is made once per session by
:func:`tiny_run`, which tests/test_animation.py shares.
"""

import argparse
import atexit
import functools
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.colors import to_rgba
from PIL import Image

from hexbem import resultplots as rp
from hexbem.case import CaseError, load_case
from hexbem.results import write_dataset
from hexbem.simulation import simulate

CASE = """
[lattice]
N = 4
perturbation = 0.1
seed = 3

[nonlinearity]
enabled = true

[load]
amplitude = 2.0e6

[time]
end = 6

[boundary]
kind = "fixed"
fixed_N = 5

[output]
receivers = [[0, 0], [2, 2]]
"""


@functools.lru_cache(maxsize=1)
def tiny_run():
    """``(dataset, results_path, case)`` of the tiny run, simulated once and written to a temporary directory."""
    root = Path(tempfile.mkdtemp(prefix="hexbem-resultplots-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    (root / "tiny").mkdir()
    (root / "tiny" / "case.toml").write_text(CASE)
    case = load_case(root / "tiny")
    ds, _ = simulate(case)
    return ds, write_dataset(ds, root / "tiny.nc"), case


@pytest.fixture(scope="module")
def run():
    return tiny_run()


@pytest.fixture(scope="module")
def ds(run):
    return run[0]


@pytest.fixture
def fast_save(monkeypatch):
    """``hexbem.plots.save_figure`` replaced by a stub that writes an empty file: rendering a PNG takes about a
    second, and only test_plot_results_writes_valid_pngs needs real ones. Returns the figures "saved"."""
    from hexbem import plots

    saved = {}

    def save(fig, path):
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
        saved[path.name] = fig
        return path

    monkeypatch.setattr(plots, "save_figure", save)
    return saved


def _parser():
    parser = argparse.ArgumentParser(prog="hexbem")
    rp.add_plot_parser(parser.add_subparsers())
    return parser


def _events_of_kind(ds, kind):
    sel = rp.transition_kind(ds.event_from.values, ds.event_to.values) == kind
    return np.stack([ds.event_time.values[sel], ds.event_element.values[sel]], axis=1)


def test_the_run_exercises_every_drawing(ds):
    # The checks below mean something only if the run slips, locks and releases.
    kinds = set(rp.transition_kind(ds.event_from.values, ds.event_to.values).tolist())
    assert {0, 2, 3} <= kinds
    assert (ds.state.values == 2).any() and (ds.state.values == 1).any()


def test_plot_results_writes_valid_pngs(ds, tmp_path):
    files = rp.plot_results(ds, tmp_path / "out", times=[4.96], stem="tiny")
    names = [p.name for p in files]
    assert names == ["tiny-receivers.png", "tiny-energy.png", "tiny-events.png", "tiny-lattice-t5.00.png"]
    for path in files:
        assert path.stat().st_size > 0
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200
            im.verify()
    assert files.notes == []
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(names)   # no temporary files left


def test_default_times_are_in_the_run_and_distinct(ds, run, tmp_path, fast_save):
    times = rp.default_times(ds)
    files = rp.plot_results(ds, tmp_path, stem="tiny")
    assert [p.name for p in files][3:] == [f"tiny-lattice-t{t:.2f}.png" for t in times]
    assert times == sorted(set(times)) and times[-1] == pytest.approx(6.0)
    assert all(0.0 <= t <= 6.0 for t in times)
    # The end of the single-sine pulse (2π/Ω_F = 4π > 6) lies outside this run, so it is not among them.
    assert rp.load_end(run[2]) == pytest.approx(4 * math.pi)


def test_event_raster_has_one_marker_per_event_coloured_by_transition(ds):
    fig = rp.event_figure(ds)
    ax = fig.axes[0]
    scatters = [c for c in ax.collections if isinstance(c, PathCollection)]
    drawn = 0
    for k, (colour, _, label) in enumerate(rp.TRANSITION_STYLES):
        expected = _events_of_kind(ds, k)
        hits = [c for c in scatters if c.get_label().startswith(label + " (")]
        if not len(expected):
            assert not hits
            continue
        (sc,) = hits
        assert sc.get_label() == f"{label} ({len(expected)})"
        np.testing.assert_allclose(sc.get_offsets(), expected)
        drawn_colours = np.vstack([sc.get_facecolors(), sc.get_edgecolors()])
        assert np.isclose(drawn_colours, to_rgba(colour)).all(axis=1).any()
        drawn += len(expected)
    assert drawn == ds.sizes["event"]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [c.get_label() for c in scatters]


def test_event_raster_without_events_says_so(ds, tmp_path, fast_save):
    quiet = ds.isel(event=slice(0, 0))
    fig = rp.event_figure(quiet)
    assert "no state events" in [t.get_text() for t in fig.axes[0].texts]
    files = rp.plot_results(quiet, tmp_path, times=[1.0], stem="q")
    assert (tmp_path / "q-events.png") in files
    assert "no state events" in [t.get_text() for t in fast_save["q-events.png"].axes[0].texts]


def _state_lines(fig):
    (lines,) = [c for c in fig.axes[0].collections
                if isinstance(c, LineCollection) and len(c.get_colors()) > 1]
    return lines


def test_deformed_lattice_colours_elements_by_their_state_then(ds, run):
    state = ds.state.values
    k_lock, e = map(int, np.argwhere(state == 2)[0])
    k_stick = int(np.flatnonzero(state[:, e] == 0)[-1])
    t = ds.time.values
    for k, colour in ((k_lock, "tab:red"), (k_stick, rp.STATE_STYLES[0][0])):
        fig = rp.lattice_figure(ds, float(t[k]), magnification=3.0)
        lines = _state_lines(fig)
        colours = lines.get_colors()
        assert np.allclose(colours[e], to_rgba(colour))
        expected = np.array([to_rgba(rp.STATE_STYLES[int(s)][0]) for s in state[k]])
        np.testing.assert_allclose(colours, expected)
        # Segments at rest position + 3 u, rest positions the case's perturbed lattice.
        rest, exact = rp.reference_positions(ds)
        assert exact
        X = rest + 3.0 * ds.displacement.values[k]
        bonds = np.stack([ds.element_i.values, ds.element_j.values], axis=1)
        np.testing.assert_allclose(np.asarray(lines.get_segments()), X[bonds])
        title = fig.axes[0].get_title()
        assert f"t = {t[k]:.2f}" in title and "× 3" in title and " ms)" in title


def test_rest_positions_are_the_perturbed_lattice_or_flagged_regular(ds, run):
    lat = run[2].build_lattice()
    rest, exact = rp.reference_positions(ds)
    assert exact
    for k in range(ds.sizes["particle"]):
        i = lat.index(int(ds.m.values[k]), int(ds.n.values[k]))
        np.testing.assert_allclose(rest[k], lat.position[i])
    assert not np.allclose(rest[:, 1], ds.n.values * math.sqrt(3) / 2)   # perturbed, not regular
    bare = ds.assign_attrs(case_toml="")
    rest, exact = rp.reference_positions(bare)
    assert not exact
    np.testing.assert_allclose(rest, np.stack([ds.m.values / 2, ds.n.values * math.sqrt(3) / 2], axis=1))
    assert "regular rest positions" in rp.LatticeView(rp._new(1)[1][0], bare, 1.0).title(0)


def test_time_outside_the_run_is_refused_before_anything_is_written(ds, tmp_path):
    with pytest.raises(ValueError, match=r"^time 12\.5 is outside the run: output times are 0 to 6 "):
        rp.lattice_figure(ds, 12.5)
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="outside the run"):
            rp.plot_results(ds, tmp_path / "never", times=[1.0, bad])
    assert not (tmp_path / "never").exists()
    assert rp.time_index(ds, 3.04) == 30   # inside: the nearest output time


def test_missing_energies_skip_the_energy_figure_with_a_note(ds, tmp_path, fast_save):
    lean = ds.drop_vars([v for v in ds.data_vars if v.startswith("energy_")])
    assert rp.missing_energies(lean) == ["energy_kinetic", "energy_stored", "energy_radiated", "energy_dissipated"]
    files = rp.plot_results(lean, tmp_path, times=[5.0], stem="lean")
    assert not (tmp_path / "lean-energy.png").exists()
    assert (tmp_path / "lean-events.png") in files
    assert files.notes == ["skipped the energy figure: the file has no energy_kinetic, energy_stored, "
                           "energy_radiated, energy_dissipated"]


def test_energy_stack_adds_up_to_the_partition(ds):
    terms = rp._energy_terms(ds)
    labels = [label for label, _, _ in terms]
    total = sum(v for _, v, _ in terms)
    parts = sum(ds[n].values for n in ("energy_kinetic", "energy_stored", "energy_dissipated", "energy_radiated"))
    np.testing.assert_allclose(total, parts, atol=1e-12)
    if "energy_dissipated_viscous" in ds:   # by kind, without the total counted twice
        assert "dissipated" not in labels and "dissipated: viscous (C_e)" in labels
    # The total alone when the file has no parts.
    total_only = ds.drop_vars([n for n, _, _ in rp.DISSIPATION_KINDS if n in ds])
    assert [label for label, _, _ in rp._energy_terms(total_only)][0] == "dissipated"
    fig = rp.energy_figure(total_only)
    assert "balance residual" in fig.axes[1].get_title()


def test_receivers_from_the_receiver_dimension_or_the_particles(ds):
    u = ds.displacement.values
    k = rp.particle_index(ds, 2, 2)
    with_dim = ds.drop_vars([v for v in ("receiver_displacement", "receiver_velocity", "receiver_particle",
                                         "receiver_m", "receiver_n", "receiver") if v in ds.variables])
    with_dim = with_dim.assign_coords(receiver=("receiver", ["(2, 2)"]), receiver_particle=("receiver", [k]))
    with_dim["receiver_displacement"] = (("time", "receiver", "component"), 2.0 * u[:, [k]])
    ((label, values),) = rp.receiver_histories(with_dim)
    assert label == "(2, 2)"
    np.testing.assert_allclose(values, 2.0 * u[:, k])   # the receiver variable, not the displacement field
    # Without a receiver dimension: the case's receivers, then (0, 0) and (8, 4), then the loaded particle.
    plain = with_dim.drop_vars(["receiver_displacement", "receiver_particle", "receiver"])
    assert [label for label, _ in rp.receiver_histories(plain)] == ["(0, 0)", "(2, 2)"]
    assert [label for label, _ in rp.receiver_histories(plain.assign_attrs(case_toml=""))] == ["(0, 0)"]
    fig = rp.receiver_figure(plain)
    # The load on top (the file records it), then the displacements with the receivers' legend.
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        "load acting", "load at (0, 0), direction (0, 1)"]
    assert [t.get_text() for t in fig.axes[1].get_legend().get_texts()] == [
        "load acting", "particle (0, 0)", "particle (2, 2)"]
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_ydata(), ds.load_force.values[:, 0])


def test_secondary_axes_are_in_milliseconds_and_millimetres(ds):
    fig = rp.receiver_figure(ds)
    axes = fig.axes + [child for ax in fig.axes for child in ax.child_axes]   # secondary axes are children
    labels = {ax.get_xlabel() for ax in axes} | {ax.get_ylabel() for ax in axes}
    assert {"t (ms)", "u_x (mm)", "u_z (mm)", "u_x / ℓ", "t (units of 1/ω0)"} <= labels
    scale = rp.time_scale(ds)
    assert scale == pytest.approx(float(ds.time_s.values[-1] / ds.time.values[-1]))


def test_cli_plot_writes_beside_the_results_and_quiet_prints_nothing(run, capsys, fast_save):
    _, path, _ = run
    args = _parser().parse_args(["plot", str(path), "--times", "2", "5", "--magnification", "4", "--quiet"])
    assert args.func(args) == 0
    assert capsys.readouterr() == ("", "")
    out = path.parent / f"{path.stem}-plots"
    assert sorted(p.name for p in out.iterdir()) == [
        "tiny-energy.png", "tiny-events.png", "tiny-lattice-t2.00.png", "tiny-lattice-t5.00.png",
        "tiny-receivers.png"]
    args = _parser().parse_args(["plot", str(path), "--out", str(out / "again"), "--times", "6"])
    assert args.func(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"wrote {out / 'again' / name}" for name in
                     ("tiny-receivers.png", "tiny-energy.png", "tiny-events.png", "tiny-lattice-t6.00.png")]


@pytest.mark.parametrize("argv, message", [
    (["plot", "{missing}"], "no such results file"),
    (["plot", "{other}"], "not a hexbem results file"),
    (["plot", "{text}"], "netCDF"),
    (["plot", "{results}", "--times", "3", "11"], "--times: time 11 is outside the run: output times are 0 to 6"),
    (["plot", "{results}", "--out", "{text}"], "is a file, so the directory cannot be created"),
    (["plot", "{results}", "--magnification", "0"], "--magnification must be > 0"),
])
def test_cli_plot_errors_are_one_line_case_errors(run, tmp_path, argv, message):
    other = tmp_path / "other.nc"
    xr.Dataset({"x": ("t", [1.0])}).to_netcdf(other)
    text = tmp_path / "notes.txt"
    text.write_text("not netCDF")
    names = {"missing": tmp_path / "missing.nc", "other": other, "text": text, "results": run[1]}
    args = _parser().parse_args([a.format(**names) for a in argv])
    with pytest.raises(CaseError, match=message) as info:
        args.func(args)
    assert "\n" not in str(info.value)
    assert not (run[1].parent / "notes-plots").exists()


def test_files_without_the_fields_still_get_the_figures_they_can(ds, tmp_path, fast_save):
    # [output] variables = ["energy"]: no displacement, velocity or state; receivers and events remain.
    lean = ds.drop_vars(["displacement", "velocity", "state"])
    files = rp.plot_results(lean, tmp_path, stem="lean")
    assert [p.name for p in files] == ["lean-receivers.png", "lean-energy.png", "lean-events.png"]
    assert files.notes == ["skipped the deformed-lattice figures: the file has no displacement of every particle "
                           "([output] variables left it out)"]
    legend = fast_save["lean-receivers.png"].axes[1].get_legend()   # axes[0]: the load
    assert [t.get_text() for t in legend.get_texts()][1:] == ["particle (0, 0)", "particle (2, 2)"]
    # Without the states the lattice is drawn all in the stick colour and the title says why.
    stateless = ds.drop_vars("state")
    fig = rp.lattice_figure(stateless, 5.0)
    assert np.allclose(_state_lines(fig).get_colors(), to_rgba(rp.STATE_STYLES[0][0]))
    assert "states not recorded in the file" in fig.axes[0].get_title()
