"""The validation report: table builders on constructed inputs, figure functions, and the report end to end.

The end-to-end test runs a tiny plan (near fields N = 2 and 3, a fixed lattice N = 6, t = 2, three
frequencies) in a temporary directory and counts the calls to :func:`hexbem.simulation.simulate` to
check that up-to-date results are reused and stale ones recomputed.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import hexbem.runner
from hexbem import figures as F
from hexbem import simulation as sim
from hexbem import validate as V
from hexbem.codeversion import RUN_CODE, _closure, code_version, run_hash
from hexbem.lattice import build_lattice
from hexbem.metrics import (REFLECTION_SPEED, compare_runs, event_counts, event_kinds, max_relative_difference,
                            receiver_series, reflection_time, relative_l2)
from hexbem.plan import Plan, RunSpec, boundary_overrides, combine, drop_unchanged, full_plan, size_overrides
from hexbem.plots import save_figure
from hexbem.report import PAPER_EVENTS, _recommend, permanent_displacement_table, validity_table
from hexbem.results import make_dataset, read_dataset, write_dataset
from hexbem.runner import Runner
from hexbem.shipped import cases_root, shipped_case_path, shipped_cases
from hexbem.tomltext import dump_toml
from hexbem.units import WAVE_SPEED_P, Medium

CASES = Path(__file__).resolve().parents[1] / "cases"
SOIL = Medium(density=2000.0, youngs_modulus=20e6, spacing=0.2, thickness=1.0, damping_ratio=0.2)


# --- table builders ------------------------------------------------------------------------------

def test_event_counts_by_transition():
    # One event of each kind, by hand: 0 stick, 1 slip, 2 lock.
    frm = [0, 1, 0, 2, 1, 2, 0]
    to = [1, 0, 2, 0, 2, 1, 2]
    el = [4, 4, 7, 7, 9, 9, 7]
    c = event_counts(frm, to, el)
    assert c == {"elements": 3, "events": 7, "stick_slip": 1, "slip_stick": 1, "into_lock": 3, "lock_stick": 1,
                 "other": 1}


def test_event_counts_paper_shape():
    # A log built to the paper's counts (18 elements, 50 events) must give them back.
    frm = [0] * 19 + [2] * 19 + [0] * 6 + [1] * 6
    to = [2] * 19 + [0] * 19 + [1] * 6 + [0] * 6
    el = list(range(18)) + [0] + list(range(18)) + [0] + [1, 2, 3, 4, 5, 6] * 2
    c = event_counts(frm, to, el)
    assert {k: c[k] for k in PAPER_EVENTS} == PAPER_EVENTS
    assert c["other"] == 0


def test_event_kinds():
    kinds = event_kinds(5, [0, 1, 1, 3, 3], [1, 2, 0, 1, 2])
    assert kinds.tolist() == [1, 2, 0, 3, 0]


def test_validity_table_one_row_per_run():
    # Three fake runs: within tolerance, with both warnings, and a file from before the diagnostics existed.
    mn = np.array([[0, 0], [2, 0], [1, 1]])
    base = dict(time=np.array([0.0, 1.0]), time_scale=1e-3, mn=mn, bonds=np.array([[0, 1], [1, 2], [0, 2]]),
                displacement=np.zeros((2, 3, 2)))

    def run(**attrs):
        return make_dataset(**base, triangles=np.array([[0, 1, 2]]), attrs=attrs)

    geometry = dict(energy_tolerance=1e-4, min_area_ratio=0.95, min_area_triangle=0, min_area_time=1.0,
                    min_length_ratio=0.97, min_length_element=2, min_length_time=0.5, inverted_triangles=0)
    good = run(energy_balance_residual=2e-9, **geometry)
    bad = run(energy_balance_residual=3e-3, **{**geometry, "min_area_ratio": -0.4, "inverted_triangles": 1},
              energy_warning="energy-balance residual 3.00e-03 ...", interpenetration_warning="1 triangle inverted ...")
    old = make_dataset(**base, attrs={"energy_balance_residual": 1e-7})
    lines = validity_table([("good", good), ("bad", bad), ("old", old)])
    assert lines[0].startswith("| run | energy-balance residual | tolerance | min area ratio")
    assert len(lines) == 2 + 3 and all(line.count("|") == 8 for line in lines)
    assert lines[2] == ("| good | 2.00e-09 | 0.0001 | 0.95 ((0,0), (2,0), (1,1); t = 1) | 0.97 ((0,0)-(1,1); t = 0.5) | "
                        "0 | none |")
    assert lines[3].startswith("| bad | 3.00e-03 | 0.0001 | -0.4 (") and lines[3].endswith(
        "| 1 | energy balance, **interpenetration** |")
    assert lines[4] == "| old | 1.00e-07 | — | — | — | — | — |"


def _loaded_run(final_uz, t=np.linspace(0.0, 20.0, 201), ux=0.01, oscillation=0.0):
    """A fake run of three particles whose loaded particle (0, 0) settles at (ux, final_uz) after t = 5
    (plus an optional oscillation about it); the others stay at rest."""
    mn = np.array([[-2, 0], [0, 0], [2, 0]])
    settle = np.clip(t / 5.0, 0.0, 1.0)
    disp = np.zeros((len(t), 3, 2))
    disp[:, 1, 0] = ux * settle
    disp[:, 1, 1] = final_uz * settle + oscillation * np.sin(2 * np.pi * t / 4.0)
    return make_dataset(time=t, time_scale=1e-3, mn=mn, bonds=np.array([[0, 1], [1, 2]]), displacement=disp)


def test_permanent_displacement_table_follows_the_sign():
    # One run ending upwards (u_z < 0: z points into the medium), one downwards, one oscillating about zero
    # whose last sample happens to be negative; a spacing of 0.25 m makes 1 ℓ = 250 mm.
    up, down = _loaded_run(-0.12), _loaded_run(+0.14, ux=-0.02)
    wobbly = _loaded_run(0.0, oscillation=0.05, t=np.linspace(0.0, 22.2, 223))  # ends at 0.05 sin(2π·5.55) < 0
    lines = permanent_displacement_table([("up", 8, 1.0, up, (0, 0)), ("down", 12, 2.0, down, (0, 0)),
                                          ("wobbly", 8, 1.0, wobbly, (0, 0))], 0.25)
    assert lines[0].startswith("| run | N | F̂ (MN) | final u_x (ℓ) | final u_x (mm) | final u_z (ℓ)")
    assert len(lines) == 2 + 3 and all(line.count("|") == 13 for line in lines)
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in lines[2:]]
    head = [c.strip() for c in lines[0].split("|")[1:-1]]
    col = {name: head.index(name) for name in head}
    up_row, down_row, wobbly_row = rows
    assert up_row[:3] == ["up", "8", "1"] and down_row[:3] == ["down", "12", "2"]
    # Final values, in ℓ and in mm through the spacing.
    assert float(up_row[col["final u_z (ℓ)"]]) == pytest.approx(-0.12)
    assert float(up_row[col["final u_z (mm)"]]) == pytest.approx(-0.12 * 250.0)
    assert float(up_row[col["final u_x (mm)"]]) == pytest.approx(0.01 * 250.0)
    assert float(down_row[col["final u_z (mm)"]]) == pytest.approx(0.14 * 250.0)
    assert float(down_row[col["final u_x (ℓ)"]]) == pytest.approx(-0.02)
    # The loaded particle has settled: the last-10 % mean equals the final value.
    assert float(up_row[col["mean u_z, last 10 % (ℓ)"]]) == pytest.approx(-0.12)
    assert float(down_row[col["mean u_z, last 10 % (mm)"]]) == pytest.approx(35.0)
    # Direction and agreement follow the sign; the paper's statement is quoted in every row.
    assert (up_row[col["direction"]], up_row[col["agrees"]]) == ("up", "yes")
    assert (down_row[col["direction"]], down_row[col["agrees"]]) == ("down", "no")
    assert all(r[col["the paper"]] == "upwards, negative u_z in Fig. 11b" for r in rows)
    # An oscillation about zero is not a permanent upward displacement, whatever its last sample.
    assert float(wobbly_row[col["final u_z (ℓ)"]]) == pytest.approx(0.05 * np.sin(2 * np.pi * 5.55), abs=5e-4)
    assert float(wobbly_row[col["mean u_z, last 10 % (ℓ)"]]) > 0
    assert wobbly_row[col["direction"]] == "up" and wobbly_row[col["agrees"]].startswith("unclear")
    # A spacing of 0.2 m gives 200 mm per ℓ.
    row = permanent_displacement_table([("up", 8, 1.0, up, (0, 0))], 0.2)[-1]
    assert "| -0.12 | -24 |" in row
    with pytest.raises(KeyError):
        permanent_displacement_table([("up", 8, 1.0, up, (8, 4))], 0.2)


def test_relative_l2_and_max_difference():
    rng = np.random.default_rng(1)
    b = rng.normal(size=(50, 2))
    assert relative_l2(b * (1 + 1e-6), b) == pytest.approx(1e-6, rel=1e-6)
    a = b.copy()
    a[3, 0] = np.nan                       # NaN rows are left out, not propagated
    assert relative_l2(a, b) == pytest.approx(0.0, abs=1e-15)
    z = np.exp(1j * np.linspace(0, 3, 20))
    assert max_relative_difference(z + 1e-12, z) == pytest.approx(1e-12, rel=1e-6)


def test_reflection_time_bottom_edge():
    # Source = receiver = origin: the bottom edge at depth N√3/2 is nearest (the slopes are N√3 away).
    for N in (6, 16, 45):
        assert reflection_time((0, 0), (0, 0), N) == pytest.approx(N * math.sqrt(3) / (WAVE_SPEED_P * 1.05))
    # The report's conservative windows: the same path at REFLECTION_SPEED, no margin.
    assert reflection_time((0, 0), (0, 0), 16, 0.0, REFLECTION_SPEED) == pytest.approx(16 * math.sqrt(3) / 1.2)
    # Off-axis receivers hear the reflection earlier.
    assert reflection_time((0, 0), (8, 4), 40) < reflection_time((0, 0), (0, 0), 40)


def _ds(t, u_fn, mn=((0, 0), (2, 0), (1, 1)), energies=True):
    t = np.asarray(t, float)
    mn = np.asarray(mn)
    disp = np.stack([u_fn(t, k) for k in range(len(mn))], axis=1)
    en = None
    if energies:
        w = 1 - np.exp(-t)
        en = {"energy_kinetic": 0.3 * w * np.exp(-t), "energy_stored": 0.7 * w * np.exp(-t),
              "energy_dissipated": w * (1 - np.exp(-t)) * 0.5, "energy_radiated": w * (1 - np.exp(-t)) * 0.5,
              "work_input": w}
    return make_dataset(time=t, time_scale=1e-3, mn=mn, bonds=np.array([[0, 1], [1, 2], [0, 2]]),
                        displacement=disp, energies=en,
                        events={"time": [0.5, 0.7], "element": [1, 1], "from": [0, 1], "to": [1, 0]})


def test_compare_runs_on_common_window():
    t = np.round(np.arange(0, 201) * 0.1, 10)
    ref = _ds(t, lambda t, k: np.stack([np.sin(t + k), np.cos(t)], axis=1))
    # Equal up to t = 10, then different: the windowed comparison sees no difference.
    other = _ds(t, lambda t, k: np.stack([np.sin(t + k) + (t > 10) * 0.1, np.cos(t)], axis=1))
    full = compare_runs(other, ref, [(0, 0), (1, 1)])
    win = compare_runs(other, ref, [(0, 0), (1, 1)], t_max=10.0)
    assert full[(0, 0)][0] > 1e-2
    assert win[(0, 0)][0] == 0.0 and win[(0, 0)][1] == pytest.approx(9.9)
    # Grids that only partly overlap compare on the common times.
    short = _ds(t[:51], lambda t, k: np.stack([np.sin(t + k), np.cos(t)], axis=1))
    c = compare_runs(short, ref, [(2, 0)])
    assert c[(2, 0)] == (0.0, pytest.approx(5.0))
    with pytest.raises(KeyError):
        receiver_series(ref, (8, 4))


def test_toml_roundtrip_of_shipped_cases():
    for path in sorted(CASES.glob("*/case.toml")):
        data = tomllib.loads(path.read_text())
        assert tomllib.loads(dump_toml(data, "header\nline")) == data, path


def test_full_plan_uses_shipped_cases_unchanged():
    # With the half-plane far field and t = 100 the full plan's overrides all equal the shipped values but
    # one: the report pins kernel = "direct" (its convergence study sweeps the sampled kernel), while the
    # shipped cases use the recursive default. Nothing else of a shipped case is changed.
    plan = full_plan()
    for (size, _), source in plan.nonlinear_cases.items():
        data = tomllib.loads((CASES / source / "case.toml").read_text())
        N = plan.N_small if size == "small" else plan.N_large
        o = combine(size_overrides(plan, data, N, plan.t_end), plan.nonlinear_overrides,
                    boundary_overrides("half-plane", plan.fixed_N_nonlinear))
        assert drop_unchanged(o, data) == {"boundary": {"kernel": "direct"}}, source


def test_run_hash_depends_on_text_time_and_code():
    h = run_hash("a = 1\n", 10.0, "src-x")
    assert h == run_hash("a = 1\n", 10.0, "src-x")
    assert h != run_hash("a = 2\n", 10.0, "src-x")
    assert h != run_hash("a = 1\n", 11.0, "src-x")
    assert h != run_hash("a = 1\n", 10.0, "src-y")
    assert code_version().startswith("src-")
    # Runs depend on the solver and the model, not on the report's own modules.
    closure = _closure(RUN_CODE)
    assert {"solver", "model", "rheology", "convolution", "lattice", "loads", "units"} <= closure
    assert not {"report", "validate", "plan", "runner", "references", "metrics", "codeversion", "figures"} & closure


def test_recommendation_takes_loosest_monotone_value():
    assert _recommend([1e-5, 1e-6, 1e-7], [3e-4, 2e-6, 1e-7], 1e-5) == 1e-6
    assert _recommend([0.2, 0.1, 0.05], [1e-5, 2e-4, 1e-6], 1e-4) == 0.05   # 0.2 is past a failing 0.1
    assert _recommend([1e-5], [1.0], 1e-5) is None


# --- figures --------------------------------------------------------------------------------------

def _png(plot, tmp_path, name, dpi=40):
    """Write a figure as PNG: through the package's atomic writer at its 150 dpi, or (cheaper) at ``dpi``."""
    assert plot.caption and "Look for" in plot.caption
    if dpi is None:
        path = save_figure(plot.figure, tmp_path / name)
    else:
        path = tmp_path / name
        plot.figure.savefig(path, dpi=dpi)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return path


def test_laplace_figures(tmp_path):
    omega = np.linspace(0.02, 2.0, 30)
    pulse = np.exp(-1j * omega) / (1 + omega**2)
    u = np.stack([0.1 * pulse, pulse], axis=1)
    _png(F.fig7_laplace(omega, pulse, u[:, 1], u[:, 1] * (1 + 1e-13), medium=SOIL, N=8), tmp_path, "f7.png",
         dpi=None)
    _png(F.fig8_laplace(omega, u, u + 1e-15, receiver=(8, 4), medium=SOIL), tmp_path, "f8.png")


def _lines(ax):
    """An axes' labelled lines: label → (x, y)."""
    return {line.get_label(): (np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
            for line in ax.lines if not line.get_label().startswith("_")}


def _rel(a, b):
    """|a − b| / max|b| per component, by hand (floored like the figures' log panels)."""
    return np.maximum(np.abs(a - b) / np.abs(b).max(axis=0), F.FLOOR)


def test_time_figures(tmp_path):
    t = np.linspace(0, 30, 301)
    u = np.stack([np.sin(t) * np.exp(-t / 10), np.cos(t) * np.exp(-t / 10)], axis=1)
    rng = np.random.default_rng(9)
    bem = u + 1e-8 * rng.normal(size=u.shape)
    fixed = u[:200] + 1e-6 * rng.normal(size=(200, 2))
    curves = {"half-plane": (t, u), "bem": (t, bem), "fixed": (t[:200], fixed)}
    plot = F.fig9_time(t, curves, "half-plane", medium=SOIL, t_reflect=20.0, windows={"fixed": 20.0})
    _png(plot, tmp_path, "f9.png")
    # The plotted data: (a) u_x and (b) u_z of every curve, on its own times; (c) each non-reference curve's
    # |u − u_ref| / max|u_ref| per component, the fixed lattice only up to its window t ≤ 20 (and only
    # where it has data: t ≤ 19.9).
    for k in (0, 1):
        lines = _lines(plot.figure.axes[k])
        for label, (ti, ui) in curves.items():
            np.testing.assert_array_equal(lines[label][0], ti)
            np.testing.assert_array_equal(lines[label][1], ui[:, k])
    diff = _lines(plot.figure.axes[2])
    for k, comp in enumerate("xz"):
        x, y = diff[f"{comp}: |bem − half-plane| / max|half-plane|"]
        np.testing.assert_array_equal(x, t)
        np.testing.assert_allclose(y, _rel(bem, u)[:, k], rtol=1e-12)
        x, y = diff[f"{comp}: |fixed − half-plane| / max|half-plane|"]
        np.testing.assert_array_equal(x, t[t <= 20.0])
        np.testing.assert_allclose(y[:200], _rel(fixed, u[:200])[:, k], rtol=1e-12)
        assert np.isnan(y[200:]).all()
    # The caption's numbers are these data's relative L2 differences, by hand.
    l2_bem = np.linalg.norm(bem - u) / np.linalg.norm(u)
    l2_fixed = np.linalg.norm(fixed - u[:200]) / np.linalg.norm(u[:200])
    assert f"*bem* against *half-plane*: relative L2 {l2_bem:.1e} over t ≤ 30.0 (met)" in plot.caption
    assert f"*fixed* against *half-plane*: relative L2 {l2_fixed:.1e} over t ≤ 19.9 (met)" in plot.caption
    small = {"1 MN": (t, u), "2 MN": (t, 2 * u)}
    large = {"1 MN": (t[:250], u[:250] * (1 + 1e-5)), "2 MN": (t, 2 * u + 1e-7)}
    plot = F.fig_nonlinear_receiver(small, large, (0, 0), 8, 12, medium=SOIL, number=11)
    _png(plot, tmp_path, "f11.png")
    # (a) u_x of all four curves (the caption test checks (b)); (c) the difference on the common times.
    ux = _lines(plot.figure.axes[0])
    for data, N in ((small, 8), (large, 12)):
        for amp, (ti, ui) in data.items():
            np.testing.assert_array_equal(ux[f"N = {N}, {amp}"][0], ti)
            np.testing.assert_array_equal(ux[f"N = {N}, {amp}"][1], ui[:, 0])
    diff = _lines(plot.figure.axes[2])
    for k, comp in enumerate("xz"):
        x, y = diff[f"1 MN, {comp}"]
        np.testing.assert_allclose(x, t[:250], rtol=0, atol=1e-9)
        np.testing.assert_allclose(y, _rel(u[:250], u[:250] * (1 + 1e-5))[:, k], rtol=1e-9)
        x, y = diff[f"2 MN, {comp}"]
        np.testing.assert_allclose(y, _rel(2 * u, 2 * u + 1e-7)[:, k], rtol=1e-6)


def test_deformed_and_energy_figures(tmp_path):
    lat = build_lattice(2)
    rng = np.random.default_rng(3)
    kinds = np.zeros(lat.n_bonds, int)
    kinds[:3] = [1, 2, 3]
    panel = {"label": "N = 2", "position": lat.position, "displacement": 0.01 * rng.normal(size=(lat.n_particles, 2)),
             "bonds": lat.bonds, "event_kind": kinds}
    p = F.fig13_deformed([panel, panel], spacing=0.2)
    assert "deformation magnified" in p.caption
    _png(p, tmp_path, "f13.png")
    t = np.linspace(0, 10, 101)
    ds = _ds(t, lambda t, k: np.stack([0 * t, 0 * t], axis=1))
    other = ds.copy(deep=True)                    # a second run, different in every energy
    for name, f in (("energy_kinetic", 1.3), ("energy_stored", 0.6), ("energy_dissipated", 1.1),
                    ("energy_radiated", 0.8), ("work_input", 1.05)):
        other[name] = other[name] * f
    groups = {"1 MN": [("N = 8", ds), ("N = 12", other)], "2 MN": [("N = 8", other)]}
    plot = F.fig14_energy(groups, medium=SOIL)
    _png(plot, tmp_path, "f14.png")
    # The plotted data, per amplitude column: top, each run's E_kin + E_stored; bottom, each run's W, and the
    # first run's E_kin + E_stored, dissipated and radiated (the later runs' dashed lines are unlabelled).
    assert_plotted_energies(plot.figure, groups)
    _png(F.fig_convergence([{"name": "rtol", "values": [1e-5, 1e-7], "errors": [1e-4, 1e-7], "default": 1e-7,
                             "wall": [1.0, 2.0]}, {"name": "kernel_dt", "values": [0.1, 0.05], "errors": [0, 1e-8]}]),
         tmp_path, "fconv.png")


def assert_plotted_energies(fig, groups):
    """Fig. 14's lines are the runs' energies: top row E_kin + E_stored per run, bottom row the balance terms."""
    axes = np.asarray(fig.axes[:2 * len(groups)]).reshape(-1)
    # Figure.subplots(2, cols) puts the axes row by row: the top row first, then the bottom row.
    top_row, bottom_row = axes[:len(groups)], axes[len(groups):]
    for top, bottom, (amp, runs) in zip(top_row, bottom_row, groups.items()):
        assert amp in top.get_title() and amp in bottom.get_title()
        tl, bl = top.get_lines(), bottom.get_lines()
        assert [line.get_label() for line in tl] == [label for label, _ in runs]
        for line, (label, ds) in zip(tl, runs):
            np.testing.assert_array_equal(line.get_xdata(), ds.time.values)
            np.testing.assert_array_equal(line.get_ydata(), ds.energy_kinetic.values + ds.energy_stored.values)
        labelled = _lines(bottom)
        first_label, first = runs[0]
        expect = {f"work input W, {first_label}": first.work_input.values,
                  f"kinetic + stored, {first_label}": first.energy_kinetic.values + first.energy_stored.values,
                  f"dissipated, {first_label}": first.energy_dissipated.values,
                  f"radiated through Γ, {first_label}": first.energy_radiated.values}
        expect.update({f"work input W, {label}": ds.work_input.values for label, ds in runs[1:]})
        for label, values in expect.items():
            np.testing.assert_array_equal(labelled[label][1], values)
        # Per run four curves, in the order W, total, dissipated, radiated (plus one empty legend entry).
        drawn = [line for line in bl if len(line.get_xdata())]
        assert len(drawn) == 4 * len(runs)
        for j, (label, ds) in enumerate(runs):
            for line, values in zip(drawn[4 * j:4 * j + 4],
                                    (ds.work_input.values, ds.energy_kinetic.values + ds.energy_stored.values,
                                     ds.energy_dissipated.values, ds.energy_radiated.values)):
                np.testing.assert_array_equal(line.get_xdata(), ds.time.values)
                np.testing.assert_array_equal(line.get_ydata(), values)


def _fig13_panel(lat, final_uz, label):
    disp = np.zeros((lat.n_particles, 2))
    k = lat.index(0, 0)
    disp[k] = [0.03, final_uz]
    kinds = np.zeros(lat.n_bonds, int)
    kinds[[0, 2, 5]] = [2, 1, 3]
    return {"label": label, "position": lat.position, "displacement": disp, "bonds": lat.bonds,
            "event_kind": kinds, "mn": lat.mn, "load": (0, 0), "N": lat.N}


def test_fig13_caption_follows_the_data():
    lat = build_lattice(2)
    down, up = _fig13_panel(lat, +0.14, "ends down"), _fig13_panel(lat, -0.1, "ends up")
    k = lat.index(0, 0)
    # Downwards (u_z > 0, z into the medium): the caption says so and does not claim the paper's agreement.
    cap = F.fig13_deformed([down], spacing=0.2).caption
    assert "u_z = +0.14 ℓ (+28 mm), downwards" in cap and "u_x = +0.03 ℓ (+6 mm)" in cap
    assert "does **not** agree with the paper (upwards)" in cap and "no panel agrees" in cap
    assert "upwards (towards the surface), as in the paper" not in cap
    assert "3 elements with events (1 slip only, 1 lock only, 1 both)" in cap
    # Upwards: agreement.
    cap = F.fig13_deformed([up], spacing=0.2).caption
    assert "u_z = -0.1 ℓ (-20 mm), upwards — agrees with the paper" in cap and "every panel agrees" in cap
    assert "downwards" not in cap
    # Mixed panels: per panel, and the count.
    plot = F.fig13_deformed([down, up], magnification=2.0, spacing=0.2)
    assert "*ends down*" in plot.caption and "*ends up*" in plot.caption and "1 of 2 panels agree" in plot.caption
    assert "The same 3 elements" in plot.caption
    # The plotted data are the input: rest and deformed bonds, coloured event elements, particles and the star.
    for ax, p in zip(plot.figure.axes, (down, up)):
        X = np.asarray(p["position"])
        Y = X + 2.0 * p["displacement"]
        segs = {c.get_label(): np.asarray(c.get_segments()) for c in ax.collections}
        assert np.allclose(segs["at rest"], X[lat.bonds])
        none = p["event_kind"] == 0
        assert np.allclose(segs["final, deformation × 2"], Y[lat.bonds][none])
        assert np.allclose(segs["lock events (1 elements)"], Y[lat.bonds][[0]])
        assert np.allclose(segs["slip events (1 elements)"], Y[lat.bonds][[2]])
        assert np.allclose(segs["slip and lock events (1 elements)"], Y[lat.bonds][[5]])
        dots, star = ax.lines[0], ax.lines[1]
        assert np.allclose(np.column_stack(dots.get_data()), Y)
        assert np.allclose(np.column_stack(star.get_data()), Y[[k]])
        assert star.get_label().startswith("loaded particle (0, 0)")
        assert ax.yaxis_inverted()                      # z into the medium: down on the page
    # Without the optional keys the caption makes no claim about the loaded particle or the paper.
    bare = {key: down[key] for key in ("label", "position", "displacement", "bonds", "event_kind")}
    cap = F.fig13_deformed([bare]).caption
    assert "paper" not in cap and "wards" not in cap


def test_nonlinear_receiver_caption_states_final_uz():
    t = np.linspace(0.0, 50.0, 501)
    settle = np.clip(t / 10.0, 0.0, 1.0)

    def u(final):
        return np.stack([0.0 * t, final * settle], axis=1)

    small, large = {"1 MN": (t, u(-0.05)), "2 MN": (t, u(0.2))}, {"1 MN": (t, u(-0.05)), "2 MN": (t, u(0.21))}
    plot = F.fig_nonlinear_receiver(small, large, (0, 0), 8, 12, medium=SOIL, number=11, paper_sign=-1)
    cap = plot.caption
    assert "1 MN, N = 8: final u_z = -0.05 ℓ (-10 mm), upwards" in cap
    assert "2 MN, N = 12: final u_z = +0.21 ℓ (+42 mm), downwards" in cap
    assert "1 MN: 0.0e+00" in cap and "2 MN: 4.8e-02" in cap and "**not met**" in cap
    assert "2 of 4 curves agree with the paper" in cap
    # The plotted u_z curves are the input.
    bz = plot.figure.axes[1]
    lines = {line.get_label(): line for line in bz.lines}
    assert np.allclose(lines["N = 12, 2 MN"].get_ydata(), u(0.21)[:, 1])
    assert np.allclose(lines["N = 8, 1 MN"].get_xdata(), t)
    # Without the paper's sign (another receiver) no agreement is claimed.
    assert "paper" not in F.fig_nonlinear_receiver(small, large, (8, 4), 8, 12).caption


def test_magnification_is_one_two_five():
    assert F.nice_magnification(0.0123) == 20.0
    assert F.nice_magnification(0.05) == 5.0
    assert F.nice_magnification(0.0) == 1.0


# --- the report end to end -------------------------------------------------------------------------

def _tiny_plan() -> Plan:
    return Plan(mode="test", t_end=2.0, N_small=2, N_large=3, fixed_N=6, fixed_N_nonlinear=6,
                receivers=((0, 0), (1, 1)), n_omega=3, omega=(0.3, 2.0), far_field="finite",
                nonlinear_overrides={"lattice": {"match_N": 2}, "nonlinearity": {"weak_clusters": []}},
                tolerances=((1e-8, 1e-12),), kernel_dts=(0.05,), stabilizations=(0.0, 1.0), ilt_tolerances=(),
                confined=("1 MN",), realisations=2, fixed_N_layered=6)


def _stub_figures(monkeypatch, dpi=None, record=None):
    """Replace PNG rendering at 150 dpi (seconds per figure on a loaded 2-core machine) by a low-resolution
    PNG (``dpi``) or, without ``dpi``, a stub file; ``record`` (a dict) collects the figures by file name."""
    import hexbem.plots

    def save(fig, path):
        path = Path(path)
        if record is not None:
            record[path.name] = fig
        path.parent.mkdir(parents=True, exist_ok=True)
        if dpi:
            fig.savefig(path, dpi=dpi)
        else:
            path.write_bytes(b"\x89PNG stub")
        return path

    monkeypatch.setattr(hexbem.plots, "save_figure", save)


def _check_realisations(text, out):
    """The section's table against the summary (which counts events by its own path, per transition)."""
    section = text.split("## Realisations", 1)[1].split("\n## ", 1)[0]
    summary = read_dataset(out / "realisations" / "summary.nc")
    assert summary.sizes["variant"] == 4
    ok = (summary.status.values == "ok") & (summary.inverted_triangles.values == 0)
    for amp in (1, 2):
        member = ok & (summary["load.amplitude"].values == amp * 1e6)
        events = summary.event_count.values[member].sum(axis=1)
        row = next(line for line in section.splitlines() if line.startswith(f"| {amp} | events |"))
        cells = [c.strip() for c in row.split("|")]
        assert cells[3] == "50"                               # the paper's count beside it
        assert cells[5].startswith(f"{np.median(events):.3g} ["), (row, events)
        assert cells[7] == str(int(member.sum()))
        assert f"| {amp} | final u_z(0, 0) / ℓ (+: into the medium) |" in section
    assert (out / "realisations" / "events.png").read_bytes()[:4] == b"\x89PNG"
    assert "](realisations/events.png)" in section


def _check_layered(text, out):
    """The section "Layered far field": its bem-vs-fixed rows recomputed from the two results files with numpy
    over the window each row states, the Laplace rows at the 1e-10 target, the nonlinear pair's rows."""
    section = text.split("## Layered far field", 1)[1].split("\n## ", 1)[0]
    a, b = (read_dataset(out / "runs" / f"{n}.nc") for n in ("layered-linear-bem", "layered-linear-fixed6"))
    rows = [line for line in section.splitlines() if line.startswith("| linear: bem vs fixed N = 6")]
    assert len(rows) == 2
    for row in rows:
        cells = [c.strip() for c in row.split("|")]
        m, n = (int(v) for v in cells[3].strip("()").split(","))
        t_last = float(cells[6].split("]")[0].split(",")[1])
        ua, ub = (ds.displacement.values[:, int(np.flatnonzero((ds.m.values == m) & (ds.n.values == n))[0])]
                  [ds.time.values <= t_last + 1e-9] for ds in (a, b))
        assert float(cells[4]) == pytest.approx(np.linalg.norm(ua - ub) / np.linalg.norm(ub), rel=0.01), row
        assert float(cells[4]) <= 1e-5
    laplace = [line for line in section.splitlines() if line.startswith("| Laplace domain")]
    assert len(laplace) == 2 and all(float(line.split("|")[4]) <= 1e-10 for line in laplace)
    assert sum(line.startswith("| nonlinear 2 MN: N = 2 vs N = 3") for line in section.splitlines()) == 2
    assert "](layered-receivers.png)" in section and (out / "layered-receivers.png").read_bytes()[:4] == b"\x89PNG"


@pytest.fixture
def counted(monkeypatch):
    calls = []
    real = sim.simulate

    def simulate(case, *args, **kwargs):
        calls.append(case.directory.name)
        return real(case, *args, **kwargs)

    monkeypatch.setattr(sim, "simulate", simulate)
    return calls


def test_quick_report_end_to_end_and_reuse(tmp_path, counted, capsys, monkeypatch):
    out = tmp_path / "report"
    figures = {}
    _stub_figures(monkeypatch, dpi=30, record=figures)
    readme = V.validate(out=out, plan=_tiny_plan(), progress=False)
    text = readme.read_text()
    first = len(counted)
    _check_figures_plot_the_runs(figures, out / "runs")
    # linear bem + fixed, the linear bem run with the recursive far field, 4 nonlinear bem, 2 nonlinear
    # fixed, the convergence reference (a tight fixed lattice: with the finite far field it is the same
    # system) and the run without drift feedback (stabilization 0); the convergence points at the default
    # settings are the linear bem run itself and are not run again. The confined pair at 1 MN adds N = 3 confined
    # (direct), and N = 2 and N = 3 confined (recursive); its N = 2 direct run is the nonlinear bem run, reused.
    # The realisations: the shipped sweep's first 2 seeds at 1 and 2 MN (4 runs of the sweep's case). The
    # layered far field: bem and fixed on two layers, the linear 16-row layer, the 2 MN pair N = 2 and N = 3.
    assert first == 14 + 4 + 5, counted
    assert counted.count("nonlinear-N8-2MN") == 4
    _check_realisations(text, out)
    _check_layered(text, out)
    assert "nonlinear-N3-1MN-confined-bem" in counted and "nonlinear-N2-1MN-bem" in counted
    # Confined to N = 2, the N = 3 model is the N = 2 model's system (same finite far field): they agree to
    # the solver's tolerance (rtol 1e-8 on a 2-time-unit run), far inside the 1e-3 target.
    row = next(line for line in text.splitlines() if line.startswith("| Nonlinear, same system"))
    assert float(row.split("|")[2]) <= 1e-4, row
    assert "stabilization α" in text
    assert "BKV recursive (modal far field) vs BKV direct" in text
    assert "Recursive vs direct far field" in text
    for name in ("fig07-laplace-origin.png", "fig08-laplace-receiver.png", "fig09-time-linear.png",
                 "fig11-nonlinear-0-0.png", "fig12-nonlinear-1-1.png", "fig13-deformed-1MN.png",
                 "fig13-deformed-2MN.png", "fig14-energy.png", "fig-convergence.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name
        assert f"]({name})" in text
    for heading in ("## Headline numbers", "## Laplace domain", "## Linear time domain", "### Events",
                    "## Energy balance and kernels", "## Convergence study", "## What this report could not"):
        assert heading in text
    assert "| the paper (its own lattice) | 8 / 12 | 1 or 2 | 18 | 50 | 6 | 6 | 19 | 19 | 0 | — |" in text
    assert "comparable in kind" in text
    # The headline Laplace agreement of the tiny lattice meets the target.
    row = next(line for line in text.splitlines() if line.startswith("| Laplace domain: max"))
    assert float(row.split("|")[2]) <= 1e-10
    # Every variant is a case directory that hexbem run accepts, with its results beside it.
    assert (out / "runs" / "linear-bem" / "case.toml").exists() and (out / "runs" / "linear-bem.nc").exists()

    # Second call: everything up to date, nothing simulated (figures are still drawn; stub the PNG writing).
    _stub_figures(monkeypatch)
    V.validate(out=out, plan=_tiny_plan(), progress=False)
    assert len(counted) == first

    # A stale hash in one results file triggers exactly that run again.
    path = out / "runs" / "nonlinear-N3-2MN-bem.nc"
    ds = read_dataset(path)
    ds.attrs["variant"] = "stale"
    write_dataset(ds, path)
    V.validate(out=out, plan=_tiny_plan(), progress=False)
    assert counted[first:] == ["nonlinear-N3-2MN-bem"]
    assert read_dataset(path).attrs["variant"] != "stale"

    # The reproduce commands work on the cached results.
    a, b = out / "runs" / "nonlinear-N2-1MN-bem.nc", out / "runs" / "nonlinear-N3-1MN-bem.nc"
    assert V.main(["compare", str(a), str(b), "--receivers", "0,0", "1,1"]) == 0
    assert V.main(["summary", str(a)]) == 0
    printed = capsys.readouterr().out
    assert "(0,0): rel. L2 =" in printed and "energy-balance residual" in printed

    # The same report on a local Dask cluster of two workers (hexbem validate --workers 2): every run is
    # simulated again, in the workers, and gives the serial run's results bit for bit (the same code on the
    # same input; only where it runs differs).
    par = tmp_path / "parallel"
    V.validate(out=par, plan=_tiny_plan(), progress=False, workers=2)
    serial_runs = sorted(p.name for p in (out / "runs").glob("*.nc"))
    assert sorted(p.name for p in (par / "runs").glob("*.nc")) == serial_runs
    for name in serial_runs:
        a, b = read_dataset(out / "runs" / name), read_dataset(par / "runs" / name)
        assert a.attrs["variant"] == b.attrs["variant"], name
        np.testing.assert_array_equal(a.receiver_displacement.values, b.receiver_displacement.values, err_msg=name)
        np.testing.assert_array_equal(a.event_time.values, b.event_time.values, err_msg=name)
    assert "## Realisations" in (par / "README.md").read_text()


def _at(ds, particle):
    """Displacement history (time, 2) of particle (m, n) of a results file, by hand."""
    k = int(np.flatnonzero((ds.m.values == particle[0]) & (ds.n.values == particle[1]))[0])
    return ds.displacement.values[:, k, :]


def _check_figures_plot_the_runs(figures, runs):
    """The report's Figs. 9, 11, 12 and 14 draw the data of the runs' results files (the tiny plan: N = 2 and
    3, receivers (0, 0) and (1, 1), fixed lattice N = 6, 1 and 2 MN)."""
    # Fig. 9: the bem and fixed-lattice curves are those runs' u_x, u_z at the second receiver, (1, 1).
    lin = {"BKV lattice on IDA (bem, N = 2)": read_dataset(runs / "linear-bem.nc"),
           "fixed lattice N = 6": read_dataset(runs / "linear-fixed6.nc")}
    for k in (0, 1):
        lines = _lines(figures["fig09-time-linear.png"].axes[k])
        for label, ds in lin.items():
            np.testing.assert_array_equal(lines[label][0], ds.time.values)
            np.testing.assert_array_equal(lines[label][1], _at(ds, (1, 1))[:, k])
    # Figs. 11 and 12: each N and amplitude is the nonlinear bem run's displacement at (0, 0) resp. (1, 1).
    amps = ("1 MN", "2 MN")
    nl = {(N, amp): read_dataset(runs / f"nonlinear-N{N}-{amp.replace(' ', '')}-bem.nc") for N in (2, 3)
          for amp in amps}
    for name, receiver in (("fig11-nonlinear-0-0.png", (0, 0)), ("fig12-nonlinear-1-1.png", (1, 1))):
        fig = figures[name]
        for k in (0, 1):
            lines = _lines(fig.axes[k])
            assert len(lines) == 4
            for (N, amp), ds in nl.items():
                np.testing.assert_array_equal(lines[f"N = {N}, {amp}"][0], ds.time.values)
                np.testing.assert_array_equal(lines[f"N = {N}, {amp}"][1], _at(ds, receiver)[:, k])
        diff = _lines(fig.axes[2])
        for amp in amps:
            a, b = _at(nl[(2, amp)], receiver), _at(nl[(3, amp)], receiver)
            for k, comp in enumerate("xz"):
                np.testing.assert_allclose(diff[f"{amp}, {comp}"][1], _rel(a, b)[:, k], rtol=1e-12)
    # Fig. 14: the energies of the nonlinear bem runs, N = 2 solid and N = 3 dashed, per amplitude.
    assert_plotted_energies(figures["fig14-energy.png"],
                            {amp: [(f"N = {N}", nl[(N, amp)]) for N in (2, 3)] for amp in amps})


def test_code_change_invalidates(tmp_path, counted, monkeypatch):
    _stub_figures(monkeypatch)
    plan = _tiny_plan()
    plan.convergence = False
    plan.realisations = 0
    plan.layered = False
    plan.n_omega = 2
    plan.nonlinear_cases = {k: v for k, v in plan.nonlinear_cases.items() if k[1] == "1 MN"}
    V.validate(out=tmp_path, plan=plan, progress=False)
    n = len(counted)
    # linear bem (direct and recursive) and fixed, nonlinear N = 2 and 3, nonlinear fixed, and the confined
    # pair's N = 3 (direct) and N = 2, N = 3 (recursive)
    assert n == 9
    V.validate(out=tmp_path, plan=plan, progress=False)
    assert len(counted) == n
    monkeypatch.setattr(hexbem.runner, "code_version", lambda *roots: "src-changed")
    V.validate(out=tmp_path, plan=plan, progress=False)
    assert len(counted) == 2 * n


def test_validate_parser():
    parser = argparse.ArgumentParser(prog="hexbem")
    sub = parser.add_subparsers(dest="command")
    V.add_validate_parser(sub)
    args = parser.parse_args(["validate", "--quick"])
    assert args.quick and args.out == "validation/report" and args.func is V.run_validate
    assert not parser.parse_args(["validate"]).quick


def test_variants_share_the_far_field_store(tmp_path, monkeypatch, private_store):
    # Two variants of a shipped case that differ in solver settings but not in their far field: the second run
    # reuses the first one's modal fit from the far-field store; nothing is linked or written beside the runs.
    import hexbem.modalstore as hm

    calls = []
    real = hm.modal_fit
    monkeypatch.setattr(hm, "modal_fit", lambda *a, **k: calls.append(a) or real(*a, **k))
    tiny = {"lattice": {"N": 1}, "time": {"end": 1.0, "output_interval": 0.5}, "output": {"receivers": [[0, 0]]},
            "boundary": {"kind": "bem", "far_field": "half-plane", "kernel": "recursive"}}
    runner = Runner(tmp_path / "runs", CASES, progress=False)
    a = runner.run(RunSpec("a", "linear-N8", tiny))
    b = runner.run(RunSpec("b", "linear-N8", {**tiny, "solver": {"rtol": 1e-7}}))
    assert a.complete and b.complete and not b.reused and len(calls) == 1
    assert [p.parent.name for p in private_store.glob("*/*.nc")] == ["modal"]
    assert not (tmp_path / "runs" / "kernels").exists()
    assert sorted(p.name for p in (tmp_path / "runs" / "a").iterdir()) == ["case.toml"]


def test_shipped_cases_are_found_from_any_directory(tmp_path, monkeypatch):
    # hexbem validate's default cases directory does not depend on the working directory (and, installed
    # non-editable, is the package data; CI checks that install).
    monkeypatch.chdir(tmp_path)
    names = shipped_cases()
    assert {"linear-N8", "nonlinear-N8-1MN", "nonlinear-N12-2MN"} <= set(names)
    assert cases_root().is_absolute()
    assert (shipped_case_path("linear-N8") / "case.toml").read_text() == (CASES / "linear-N8" / "case.toml").read_text()
    with pytest.raises(KeyError, match="no shipped case 'nope'"):
        shipped_case_path("nope")
    runner = Runner(tmp_path / "runs", cases_root(), progress=False)
    assert runner.source_data("linear-N8")[2] == shipped_case_path("linear-N8")


def test_validate_cli_quiet_prints_nothing(tmp_path, capsys, monkeypatch):
    # `hexbem validate --quick --quiet` from another working directory, nothing cached: the report is
    # written and nothing is printed; the exit status says whether a headline target was missed.
    _stub_figures(monkeypatch)
    monkeypatch.setattr(V, "quick_plan", _tiny_plan)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    from hexbem.cli import main

    rc = main(["validate", "--quick", "--quiet", "--out", str(tmp_path / "report")])
    out, err = capsys.readouterr()
    assert out == "" and err == ""
    head = (tmp_path / "report" / "README.md").read_text().split("## Headline numbers", 1)[1].split("\n## ", 1)[0]
    assert rc == (1 if any("**no**" in line and "(quick mode)" not in line for line in head.splitlines()) else 0)
