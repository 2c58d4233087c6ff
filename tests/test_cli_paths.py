"""The paths users take through the CLI besides the happy one: a bad --out, a pipe that closes early,
Ctrl-C (once and twice), and a log file instead of a terminal."""

import os
import signal
import subprocess
import sys
import time

import pytest

import hexbem

LONG = ('[lattice]\nN = 5\n[boundary]\nkind = "fixed"\nfixed_N = 9\n[time]\nend = 5000.0\n'
        '[nonlinearity]\nenabled = true\n[load]\namplitude = 2.0e6\n')
SHORT = '[lattice]\nN = 3\n[boundary]\nkind = "fixed"\nfixed_N = 5\n[time]\nend = 40.0\n'


def _case(tmp_path, text, name="c"):
    d = tmp_path / name
    d.mkdir()
    (d / "case.toml").write_text(text)
    return d


def _hexbem(args, **kw):
    return subprocess.run([sys.executable, "-m", "hexbem.cli", *map(str, args)], capture_output=True, text=True,
                          **kw)


@pytest.mark.parametrize("out, message", [
    (".", "is a directory; give a file name such as"),
    ("run.txt", "the file name must end in .nc"),
    ("blocker/run.nc", "is a file, so the directory cannot be created"),
])
def test_a_bad_out_is_refused_before_the_run(tmp_path, out, message):
    d = _case(tmp_path, LONG)           # 5000 time units: the test would time out if the run started
    (tmp_path / "blocker").write_text("")
    start = time.monotonic()
    proc = _hexbem(["run", d, "--out", tmp_path / out], cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.startswith("hexbem: error: --out ") and message in proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and time.monotonic() - start < 30
    assert not (d / "results").exists()


def test_a_pipe_that_closes_early_is_not_an_error_trace(tmp_path):
    d = _case(tmp_path, SHORT)
    proc = subprocess.run(f"set -o pipefail; '{sys.executable}' -m hexbem.cli info '{d}' | head -1", shell=True,
                          executable="/bin/bash", capture_output=True, text=True)
    assert proc.stdout.startswith("case            c ")
    assert proc.stdout.count("\n") == 1 and proc.stderr == "", proc.stderr
    assert proc.returncode in (0, 141)   # 141 = 128 + SIGPIPE, as `yes | head -1` gives


def _start(tmp_path, args):
    log = open(tmp_path / "log.txt", "w")
    proc = subprocess.Popen([sys.executable, "-m", "hexbem.cli", *map(str, args)], stdout=log, stderr=log,
                            text=True)
    return proc, log


def _wait_for_progress(proc, path, timeout=120.0):
    # The run has started integrating once it has written a progress line to its log.
    start = time.monotonic()
    while time.monotonic() - start < timeout and proc.poll() is None:
        if " %)" in path.read_text():
            return
        time.sleep(0.2)
    raise AssertionError(f"no progress line in {timeout} s: {path.read_text()}")


@pytest.mark.slow
@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_keeps_what_was_computed(tmp_path, presses, monkeypatch):
    # One Ctrl-C stops the integration and writes the times computed so far, marked incomplete; a second quick
    # one, while that is being written, must not lose it. The message counts the times the file holds.
    d = _case(tmp_path, LONG)
    out = tmp_path / "run.nc"
    monkeypatch.setenv("HEXBEM_PROGRESS_EVERY", "1")
    proc, log = _start(tmp_path, ["run", d, "--out", out])
    _wait_for_progress(proc, tmp_path / "log.txt")
    for _ in range(presses):
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
    assert proc.wait(timeout=120) == 130
    log.close()
    text = (tmp_path / "log.txt").read_text()
    assert "Traceback" not in text, text
    ds = hexbem.open_results(out)
    assert ds.attrs["complete"] == 0 and "interrupted by the user" in ds.attrs["status"]
    assert f"wrote the {ds.sizes['time']} output times computed so far" in text
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_log_file_gets_plain_lines(tmp_path, monkeypatch):
    # No terminal (a log, a batch job): complete lines, no carriage returns or cursor escapes of a bar.
    d = _case(tmp_path, SHORT)
    monkeypatch.setenv("HEXBEM_PROGRESS_EVERY", "0")
    proc, log = _start(tmp_path, ["run", d])
    assert proc.wait(timeout=120) == 0
    log.close()
    text = (tmp_path / "log.txt").read_text()
    assert "\r" not in text and "\x1b" not in text, repr(text)
    lines = text.splitlines()
    assert lines[-2].startswith("c: t = 40/40 (100 %), 0 events,") and lines[-1].startswith("wrote ")
    assert len(lines) >= 5
    assert os.path.exists(d / "results" / "c.nc")


@pytest.mark.slow
@pytest.mark.parametrize("quiet", [True, False])
def test_every_command_on_a_fresh_copy_of_a_shipped_case(tmp_path, quiet):
    # The paths of a script or batch job (quiet) and of a person at a log (normal, no terminal): a fresh copy
    # of a shipped case, an empty far-field store, run from another working directory. Quiet success prints
    # nothing at all; normal mode says what it wrote, with its progress as plain lines on stderr.
    env = {**os.environ, "HEXBEM_CACHE_DIR": str(tmp_path / "store"), "HEXBEM_PROGRESS_EVERY": "0"}
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    q = ["--quiet"] if quiet else []
    mine = tmp_path / "mine"

    def hexbem_(*args):
        proc = _hexbem([*args, *q], cwd=elsewhere, env=env)
        assert proc.returncode == 0, (args, proc.stderr)
        assert "Traceback" not in proc.stderr and "\x1b" not in proc.stderr and "\r" not in proc.stderr
        if quiet:
            assert proc.stdout == "" and proc.stderr == "", (args, proc.stdout, proc.stderr)
        return proc

    assert "a copy of the shipped case linear-N8" in hexbem_("copy", "linear-N8", mine).stdout or quiet
    proc = _hexbem(["info", mine], cwd=elsewhere, env=env)            # info has no --quiet: it is its output
    assert proc.returncode == 0 and "near field      N = 8: 117 particles" in proc.stdout
    hexbem_("plot-lattice", mine)
    proc = hexbem_("kernel", mine)
    assert quiet or ("damped oscillators" in proc.stdout and "modal fit N = 8: eigen-solve = 4/4" in proc.stderr)
    proc = hexbem_("run", mine, "--t-end", "20")
    assert quiet or proc.stdout.startswith(f"wrote {mine / 'results' / 'mine.nc'}: t = 0..20")
    results = mine / "results" / "mine.nc"
    hexbem_("plot", results)
    hexbem_("animate", results, "--out", mine / "movie.gif", "--frames", "20")
    # A sweep of the copy (two amplitudes, short): its far field goes to the case's own store, mine/kernels.
    (mine / "sweep.toml").write_text('[sweep]\nname = "amp"\nt_end = 8.0\n[vary]\n"load.amplitude" = [1e6, 2e6]\n')
    proc = hexbem_("sweep", mine, "--workers", "1")
    assert quiet or "2 variants (2 ok, 0 failed, 0 reused from disk), far fields computed 1" in proc.stdout
    assert (mine / "sweeps" / "amp" / "summary.nc").exists()
    assert sorted(p.name for p in mine.iterdir()) == ["case.toml", "kernels", "lattice.png", "movie.gif", "results",
                                                      "sweep.toml", "sweeps"]
    assert len(list((mine / "results" / "mine-plots").glob("*.png"))) >= 4
    assert not list(elsewhere.iterdir())
    assert len(list((tmp_path / "store").rglob("*.nc"))) == 1        # one fit, shared by kernel and run
