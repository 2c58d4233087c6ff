"""Sweeps: the sweep file, the engine on a local Dask cluster, resume, faults, the summary."""

import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
import types

import numpy as np
import pytest

import hexbem
from hexbem.case import CaseError
from hexbem.engine import Engine
from hexbem.results import read_dataset
from hexbem.sweep import load_sweep, parse_sweep, variants
from hexbem.sweepsummary import build_summary

pytest.importorskip("distributed")

CASE = """[lattice]
N = 3
perturbation = 0.1
[nonlinearity]
enabled = true
[load]
amplitude = 2.0e6
[time]
end = 6.0
[boundary]
kind = "fixed"
fixed_N = 5
[solver]
rtol = 1e-9
atol = 1e-13
"""
SWEEP = '[sweep]\nname = "small"\n[vary]\n"load.amplitude" = [1.0e6, 2.0e6]\n"lattice.seed" = {start = 0, stop = 3}\n'


def _case(tmp_path, sweep=SWEEP, case=CASE):
    d = tmp_path / "case"
    d.mkdir(exist_ok=True)
    (d / "case.toml").write_text(case)
    (d / "sweep.toml").write_text(sweep)
    return d


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The small sweep run once on a local cluster of two workers."""
    d = _case(tmp_path_factory.mktemp("sweep"))
    case, spec = load_sweep(d)
    todo = variants(case, spec)
    engine = Engine(d / "sweeps" / "small" / "runs", store=d / "kernels", workers=2)
    engine.prepare(todo)
    # Started beforehand (as validation/bench_sweep.py does, to time it): run then leaves it open.
    workers = len(engine.start()._client().scheduler_info()["workers"])
    records = engine.run(todo)
    left_open = engine._dask is not None
    engine.close()
    assert (workers, left_open, engine._dask) == (2, True, None)
    return d, spec, todo, engine, records


BAD = [
    ('[vary]\n"lattice.sed" = [1, 2]\n', r"\[vary\] 'lattice.sed': the case has no key 'sed' in \[lattice\]; did "
                                        r"you mean 'lattice.seed'\?"),
    ('[vary]\n"seed" = [1, 2]\n', r"'seed' is not a case key 'section.key'"),
    ('[vary]\n"lattice.seed" = []\n', r"'lattice.seed' is an empty list"),
    ('[vary]\n"lattice.seed" = {start = 4, stop = 4}\n', r"the range start = 4, stop = 4 is empty"),
    ('[vary]\n"lattice.seed" = {begin = 0, stop = 4}\n', r"unknown range key 'begin'"),
    ('[vary]\n"lattice.seed" = "all"\n', r"must be a list of values or a range"),
    ('[sweep]\ncombine = "cross"\n[vary]\n"lattice.seed" = [1]\n', r"combine = 'cross' is not allowed"),
    ('[sweep]\ncombin = "zip"\n[vary]\n"lattice.seed" = [1]\n', r"unknown key 'combin'; did you mean 'combine'\?"),
    ('[sweep]\ncombine = "zip"\n[vary]\n"lattice.seed" = [1, 2]\n"load.amplitude" = [1e6]\n', r"equal length"),
    ('[swep]\n', r"unknown section 'swep'; did you mean 'sweep'\?"),
    ('[sweep]\nname = "x"\n', r"\[vary\] is missing or empty"),
    ('[vary]\n"lattice.N" = [3, "four"]\n', r"the variant lattice.N = 'four' is not a valid case: .*N must be an integer"),
    ('[vary]\n"lattice.seed" = [1\n', r"not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_sweep_files_are_refused_in_one_line(tmp_path, text, message):
    d = _case(tmp_path, sweep=text)
    with pytest.raises(CaseError, match=message) as info:
        case, spec = load_sweep(d)
        variants(case, spec)
    assert "\n" not in str(info.value) and str(d / "sweep.toml") in str(info.value)


def test_a_bad_sweep_file_through_the_cli_runs_nothing(tmp_path):
    d = _case(tmp_path, sweep='[vary]\n"lattice.sed" = [1, 2]\n')
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "sweep", str(d), "--quiet"], capture_output=True,
                          text=True)
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "did you mean 'lattice.seed'?" in proc.stderr
    assert not (d / "sweeps").exists()


def test_the_engine_hashes_the_code_once(tmp_path, monkeypatch):
    # A variant's name holds the code version; hashing the sources takes 0.2 s, so the engine does it once
    # and not per variant (it had added 3 s before a 16-variant sweep started).
    from hexbem import codeversion

    calls = []
    real = codeversion.code_version
    monkeypatch.setattr(codeversion, "code_version", lambda *a: calls.append(a) or real(*a))
    d = _case(tmp_path)
    case, spec = load_sweep(d)
    todo = variants(case, spec)
    engine = Engine(d / "runs", executor="serial")
    names = [engine.name(v) for v in todo] + [engine.path(v).stem for v in todo]
    assert len(calls) == 1 and len(set(names)) == len(todo)
    assert names[0] == Engine(d / "runs", executor="serial", code=real()).name(todo[0])


def test_ranges_and_zip():
    spec = parse_sweep(tomllib.loads('[sweep]\ncombine = "zip"\n[vary]\n"load.amplitude" = {start = 1e6, stop = '
                                    '2.5e6, step = 5e5}\n"lattice.seed" = [4, 5, 6]\n'))
    assert spec.combinations() == [{"load.amplitude": 1e6, "lattice.seed": 4},
                                   {"load.amplitude": 1.5e6, "lattice.seed": 5},
                                   {"load.amplitude": 2e6, "lattice.seed": 6}]


def test_sweep_results_equal_separate_runs(swept, tmp_path):
    # Each variant is an ordinary case: written out as its own case.toml and run alone (hexbem.simulate), it
    # gives what the sweep's worker process wrote, bit for bit (same code, same inputs, one thread each).
    d, spec, todo, engine, records = swept
    assert [r.status for r in records] == ["ok"] * 6
    for v in (todo[0], todo[4]):
        alone = hexbem.simulate(hexbem.load_case(v.write(tmp_path / engine.name(v)).parent))
        swept_ds = hexbem.open_results(engine.path(v))
        np.testing.assert_array_equal(alone.displacement.values, swept_ds.displacement.values)
        assert alone.sizes["event"] == swept_ds.sizes["event"]


def test_resume_skips_finished_variants(swept):
    d, spec, todo, engine, records = swept
    (engine.path(todo[2])).unlink()                      # one result lost
    calls = []
    again = Engine(engine.runs_dir, store=d / "kernels", executor="serial",
                   progress=lambda done, total, note: calls.append(done))
    out = again.run(todo)
    assert [r.reused for r in out] == [True, True, False, True, True, True]
    assert all(r.status == "ok" for r in out) and engine.path(todo[2]).is_file()
    assert calls[0] == 5 and calls[-1] == 6


def test_summary_and_statistics(swept):
    d, spec, todo, engine, records = swept
    s = build_summary(spec, todo, engine.runs_dir, [engine.name(v) for v in todo])
    assert list(s["load.amplitude"].values) == [1e6, 1e6, 1e6, 2e6, 2e6, 2e6]
    assert list(s["lattice.seed"].values) == [0, 1, 2, 0, 1, 2]
    assert list(s["group:load.amplitude"].values) == [1e6, 2e6] and list(s.group_size.values) == [3, 3]
    u = s.final_displacement.sel(receiver="(0, 0)", component="z").values
    st = s.final_displacement_stats.sel(receiver="(0, 0)", component="z")
    np.testing.assert_allclose(st.sel(group=1, statistic="mean"), u[3:].mean(), rtol=1e-14)
    np.testing.assert_allclose(st.sel(group=0, statistic="q50"), np.median(u[:3]), rtol=1e-14)
    np.testing.assert_allclose(st.sel(group=0, statistic="std"), u[:3].std(), rtol=1e-12)
    # Event counts equal the runs' logs; lock probability is the share of seeds with a lock of that element.
    ds = hexbem.open_results(engine.path(todo[4]))
    assert int(s.event_count[4].sum()) == ds.sizes["event"]
    locked = [set(hexbem.open_results(engine.path(v)).event_element.values[
        hexbem.open_results(engine.path(v)).event_to.values == 2].tolist()) for v in todo[3:]]
    e = next(iter(locked[0] | locked[1] | locked[2]))
    assert float(s.lock_probability.sel(group=1, element=e)) == pytest.approx(sum(e in x for x in locked) / 3)
    assert list(s.inverted_triangles.values) == [hexbem.open_results(engine.path(v)).attrs["inverted_triangles"]
                                                 for v in todo]


def test_realisations_name_the_interpenetrated_seeds():
    import xarray as xr

    from hexbem.realisations import _interpenetrated

    s = xr.Dataset({"status": ("variant", np.array(["ok", "ok", "failed", "ok"], dtype=object)),
                    "inverted_triangles": ("variant", [0, 3, 2, 1]),
                    "first_inversion_time": ("variant", [np.nan, 9.71, 4.0, np.nan])},
                   coords={"lattice.seed": ("variant", [4, 18, 7, 9]),
                           "load.amplitude": ("variant", [2e6, 2e6, 2e6, 1e6]),
                           "variant_name": ("variant", np.array(list("abcd"), dtype=object))})
    spec = types.SimpleNamespace(statistics_over="lattice.seed")
    # The failed variant is reported among the failures, not here; an old file without the time has none.
    assert _interpenetrated(s, spec) == ["seed 18 at 2 MN (from t = 9.71)", "seed 9 at 1 MN"]


def test_a_failing_variant_is_recorded_and_the_rest_complete(tmp_path):
    # A seed whose perturbation is refused, and one whose run hits the event limit: both recorded with their
    # reason; the others finish.
    # (seed 4 at σ = 0.3 ℓ: a bond of 0.008 ℓ, refused by the lattice builder.)
    text = CASE.replace("perturbation = 0.1", "perturbation = 0.1\nseed = 4").replace("[solver]",
                                                                                     "[solver]\nmax_events = 10")
    d = _case(tmp_path, case=text, sweep='[vary]\n"lattice.perturbation" = [0.05, 0.3]\n"load.amplitude" = [1e5, 5e5]\n')
    case, spec = load_sweep(d)
    todo = variants(case, spec)
    records = Engine(d / "runs", workers=2).run(todo)
    by = {tuple(r.values.values()): r for r in records}
    assert by[(0.05, 1e5)].status == "ok"
    assert by[(0.3, 1e5)].status == "failed" and "inverts a triangle" in by[(0.3, 1e5)].reason
    assert by[(0.3, 1e5)].wall == 0.0                        # refused before it was submitted
    assert by[(0.05, 5e5)].status == "failed" and "events" in by[(0.05, 5e5)].reason
    s = build_summary(spec, todo, d / "runs", [Engine(d / "runs").name(v) for v in todo])
    assert list(s.status.values).count("ok") == 1 and "inverts a triangle" in str(s.reason.values[2])


@pytest.mark.slow
def test_a_killed_worker_has_its_variant_retried(tmp_path):
    # Kill one worker process while it runs a variant: Dask reschedules it, and every variant completes.
    from distributed import Client, LocalCluster

    d = _case(tmp_path, case=CASE.replace("end = 6.0", "end = 30.0"),
              sweep='[vary]\n"lattice.seed" = [0, 1, 2, 3]\n')
    case, spec = load_sweep(d)
    todo = variants(case, spec)
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=40)
    address = cluster.scheduler_address
    killed = []

    def kill_one():
        client = Client(address, set_as_default=False)
        for _ in range(200):
            busy = [w for w, info in client.scheduler_info()["workers"].items()
                    if info.get("metrics", {}).get("task_counts", {}).get("executing", 0)]
            if busy:
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                break
            time.sleep(0.1)
        client.close()

    thread = threading.Thread(target=kill_one)
    thread.start()
    try:
        records = Engine(d / "runs", scheduler=address).run(todo)
    finally:
        thread.join()
        cluster.close()
    assert killed, "no worker was seen running a variant"
    assert [r.status for r in records] == ["ok"] * 4


BEM_CASE = CASE.replace('kind = "fixed"\nfixed_N = 5', 'kind = "bem"')


def _hexbem(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hexbem.cli", *args], capture_output=True, text=True, **kw)


@pytest.mark.slow
def test_the_sweep_command_on_a_fresh_case_quiet_then_resumed(tmp_path):
    # A bem case with an empty far-field store: `hexbem sweep --quiet` prints nothing, computes the far
    # field once (in CASE/kernels) for its 4 variants, and writes the runs, summary and figures; run again,
    # it reuses every variant.
    d = _case(tmp_path, case=BEM_CASE, sweep='[sweep]\nname = "q"\n[vary]\n"lattice.seed" = [0, 1, 2, 3]\n')
    env = {**os.environ, "HEXBEM_CACHE_DIR": str(tmp_path / "user-store")}
    proc = _hexbem("sweep", str(d), "--workers", "2", "--quiet", env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    out = d / "sweeps" / "q"
    s = read_dataset(out / "summary.nc")
    assert list(s.status.values) == ["ok"] * 4
    assert int(s.attrs["far_fields_computed"]) == 1
    assert len(list((d / "kernels").rglob("*.nc"))) == 1 and not (tmp_path / "user-store").exists()
    assert {p.name for p in (out / "figures").glob("*.png")} >= {"events.png", "final-displacement.png",
                                                                 "element-frequency.png"}
    again = _hexbem("sweep", str(d), "--workers", "2", env=env, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "4 reused from disk" in again.stdout and "far fields computed 0" in again.stdout


@pytest.mark.slow
def test_ctrl_c_stops_the_sweep_and_the_same_command_goes_on(tmp_path):
    d = _case(tmp_path, case=CASE.replace("end = 6.0", "end = 30.0"),
              sweep='[sweep]\nname = "c"\n[vary]\n"lattice.seed" = {start = 0, stop = 4}\n')
    runs = d / "sweeps" / "c" / "runs"
    # A command in a terminal's foreground has SIGINT at its default. The tests may not: started from a
    # non-interactive shell's background job (`cmd &`), every process below ignores SIGINT, the sweep then
    # never sees the Ctrl-C and completes (measured: two CI runs started so failed here, passing otherwise).
    proc = subprocess.Popen([sys.executable, "-m", "hexbem.cli", "sweep", str(d), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(runs.glob("*.json")):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)          # as a terminal's Ctrl-C: the whole process group
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "sweep interrupted:" in err and "run the same command again" in err
    assert "Traceback" not in err
    kept = {p.stem for p in runs.glob("*.nc")}
    assert kept, "the finished variants are kept"
    again = _hexbem("sweep", str(d), "--workers", "2")
    assert again.returncode == 0, again.stderr
    reused = int(again.stdout.split(" reused from disk")[0].rsplit("failed, ", 1)[1])
    assert reused >= 1
    s = read_dataset(d / "sweeps" / "c" / "summary.nc")
    assert list(s.status.values) == ["ok"] * 4


@pytest.mark.slow
def test_the_sweep_command_on_a_separately_started_scheduler(tmp_path):
    # The cluster path: a `dask scheduler` and a `dask worker` started as their own processes, as on an
    # HPC cluster, and `hexbem sweep --scheduler ADDRESS`.
    d = _case(tmp_path, sweep='[sweep]\nname = "s"\n[vary]\n"lattice.seed" = [0, 1]\n')
    port = 20000 + os.getpid() % 20000
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen(dask + ["--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                       "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        proc = _hexbem("sweep", str(d), "--scheduler", address, "--quiet", timeout=300)
        assert proc.returncode == 0, proc.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=30)
    remote = read_dataset(d / "sweeps" / "s" / "summary.nc")
    assert list(remote.status.values) == ["ok", "ok"]
    for name in remote.variant_name.values:
        ds = hexbem.open_results(d / "sweeps" / "s" / "runs" / f"{name}.nc")
        assert ds.attrs["complete"] == 1


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    d = _case(tmp_path, sweep='[vary]\n"lattice.seed" = [0]\n')
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}   # Dask's own setting
    proc = _hexbem("sweep", str(d), "--scheduler", "tcp://127.0.0.1:9", "--quiet", timeout=120, env=env)
    assert proc.returncode == 2
    assert proc.stderr.startswith("hexbem: error: cannot reach the Dask scheduler tcp://127.0.0.1:9")
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_the_engine_leaves_the_dask_configuration_alone(swept):
    # The engine's client is not made the process's default: a user's own dask.compute() after a sweep runs
    # as before (here: on no distributed scheduler at all).
    import dask

    assert dask.config.get("scheduler", None) is None


def test_inverted_realisations_are_left_out_of_statistics_and_figures(tmp_path):
    """A complete variant that inverted a triangle is outside the model's validity: the statistics, group sizes,
    histograms and envelopes leave it out (and say so), like the report's table."""
    import types

    import xarray as xr

    from hexbem import sweepfigures
    from hexbem.sweepsummary import _with_statistics, in_statistics

    n = 4
    u = np.array([1.0, 2.0, 100.0, 3.0])                  # variant 2 (inverted) would dominate the mean
    s = xr.Dataset({
        "status": ("variant", np.array(["ok", "ok", "ok", "failed"], dtype=object)),
        "inverted_triangles": ("variant", [0, 0, 2, 0]),
        "receiver_displacement": (("variant", "time", "receiver", "component"),
                                  np.broadcast_to(u[:, None, None, None], (n, 3, 1, 2)).copy()),
        "final_displacement": (("variant", "receiver", "component"), np.broadcast_to(u[:, None, None], (n, 1, 2)).copy()),
        "event_count": (("variant", "transition"), np.array([[1, 0], [2, 0], [50, 1], [0, 0]])),
        "element_locks": (("variant", "element"), np.array([[0, 1], [0, 1], [1, 1], [0, 0]])),
        "element_slips": (("variant", "element"), np.zeros((n, 2), int)),
    }, coords={"lattice.seed": ("variant", np.arange(n)), "time": [0.0, 1.0, 2.0], "receiver": ["(0, 0)"],
               "component": ["x", "z"], "transition": ["stick→slip", "slip→lock"],
               "variant_name": ("variant", [f"v{i}" for i in range(n)])})
    out = _with_statistics(s, types.SimpleNamespace(keys=("lattice.seed",), statistics_over="lattice.seed"))
    assert list(in_statistics(out)) == [True, True, False, False] and int(out.group_size[0]) == 2
    st = out.final_displacement_stats.sel(receiver="(0, 0)", component="z", group=0)
    assert float(st.sel(statistic="mean")) == pytest.approx(1.5)
    assert float(out.lock_probability.sel(group=0, element=0)) == 0.0          # only the inverted one locked it
    assert "1 complete variant with an inverted triangle left out" in sweepfigures._left_out(out)
    fig = sweepfigures.final_displacement_figure(out)
    counts = sum(p.get_height() for p in fig.axes[0].patches)
    assert counts == 2
