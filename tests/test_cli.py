"""The CLI prints a correct summary and writes the lattice figure."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hexbem.cli import main

CASES = Path(__file__).resolve().parents[1] / "cases"


def test_info_nonlinear_N12(capsys):
    assert main(["info", str(CASES / "nonlinear-N12-2MN")]) == 0
    out = capsys.readouterr().out
    # 247 particles for N = 12, 37 on Γ (hexbem.conventions §2); 2 MN = 0.1804 in units of 3 K_e ℓ.
    assert "N = 12: 247 particles (210 free, 37 on Γ)" in out
    assert "1 left surface: 1, 2 left slope: 11, 3 left corner: 1, 4 bottom: 11" in out
    assert "F̂ = 2e+06 N = 0.1804" in out
    assert "ω0 = 894.4 rad/s" in out
    assert "t_end = 100 = 111.8 ms" in out


def test_info_shows_a_confined_nonlinearity(tmp_path, capsys):
    d = tmp_path / "confined"
    d.mkdir()
    text = (CASES / "nonlinear-N12-2MN" / "case.toml").read_text()
    (d / "case.toml").write_text(text.replace("enabled = true", "enabled = true\nradius = 8", 1))
    assert main(["info", str(d)]) == 0
    assert "BKV elements and nonlinear geometry only inside N = 8 (linear beyond)" in capsys.readouterr().out


def test_info_linear_N8(capsys):
    assert main(["info", str(CASES / "linear-N8")]) == 0
    out = capsys.readouterr().out
    assert "N = 8: 117 particles (92 free, 25 on Γ)" in out
    assert "perturbation    none" in out


def test_plot_lattice(tmp_path):
    out = tmp_path / "lat.png"
    assert main(["plot-lattice", str(CASES / "nonlinear-N8-1MN"), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert not list(tmp_path.glob(".lat*"))   # no temporary file left behind


def test_version_and_help():
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.startswith("hexbem ")
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli"], capture_output=True, text=True)
    assert proc.returncode == 2 and "info" in proc.stdout and "plot-lattice" in proc.stdout


def test_bad_cli_argument():
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "info", "/nonexistent/case"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.strip().endswith("no such case file or directory")
    assert "Traceback" not in proc.stderr


def test_modal_fit_shows_each_phase(tmp_path):
    # The fit's progress names its phases: the Lanczos blocks, then the eigen-solves (two parities at k and
    # k − Δ blocks: 4 solves), which take most of its time for large N and long windows.
    d = tmp_path / "case"
    d.mkdir()
    (d / "case.toml").write_text('[lattice]\nN = 1\n[time]\nend = 8.0\n[boundary]\nkernel = "recursive"\n'
                                 '[output]\nreceivers = [[0, 0]]\n')
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "kernel", str(d)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "Lanczos block" in proc.stderr and "eigen-solve = 4/4 (100 %)" in proc.stderr and "eigen-solve" in proc.stderr
    assert proc.stderr.index("Lanczos block") < proc.stderr.index("eigen-solve")
    assert "damped oscillators" in proc.stdout


# --- every command on a fresh case (nothing cached), from another working directory -------------------

TINY = "[lattice]\nN = 3\n[time]\nend = 3.0\n[output]\nreceivers = [[0, 0]]\n"
TINY_CASES = {"bem": TINY, "fixed": TINY + '[boundary]\nkind = "fixed"\nfixed_N = 5\n'}


def _fresh(tmp_path, kind):
    """A tiny case directory holding only case.toml, and an empty directory elsewhere to run from."""
    d = tmp_path / f"fresh-{kind}"
    d.mkdir()
    (d / "case.toml").write_text(TINY_CASES[kind])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    return d, elsewhere


def _hexbem(args, cwd):
    return subprocess.run([sys.executable, "-m", "hexbem.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


@pytest.mark.parametrize("kind, command", [
    ("bem", "run"),
    ("fixed", "run"),
    ("bem", "kernel"),
    ("bem", "plot-lattice"),
    ("fixed", "plot-lattice"),
])
def test_quiet_on_a_fresh_case_prints_nothing(tmp_path, kind, command):
    # The path scripts and batch jobs take: a case with nothing computed yet, --quiet, from another working
    # directory. Success prints nothing at all (the far field's progress bar is disabled there: it crashed
    # once on the attributes a disabled tqdm lacks) and writes nothing in the working directory.
    d, elsewhere = _fresh(tmp_path, kind)
    proc = _hexbem([command, d, "--quiet"], elsewhere)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    assert not list(elsewhere.iterdir())
    # The far field goes to the far-field store shared by all cases (hexbem.cache; the session's temporary
    # one, tests/conftest.py), not into the case directory.
    fits = list((Path(os.environ["HEXBEM_CACHE_DIR"]) / "modal").glob("modal-N3-*-T*.nc"))
    assert not (d / "kernels").exists()
    if command == "run":
        assert (d / "results" / f"fresh-{kind}.nc").exists()
        assert fits or kind == "fixed"
    elif command == "kernel":
        assert fits and sorted(p.name for p in d.iterdir()) == ["case.toml"]
    else:
        assert (d / "lattice.png").exists()


@pytest.mark.parametrize("kind", ["bem", "fixed"])
def test_info_and_plot_lattice_on_a_fresh_case(tmp_path, kind):
    # Neither takes --quiet: each prints its one result on stdout and nothing on stderr, computes no far
    # field, and writes nothing but the figure (into the case directory, not the working directory).
    d, elsewhere = _fresh(tmp_path, kind)
    proc = _hexbem(["info", d], elsewhere)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert "near field      N = 3: 22 particles (12 free, 10 on Γ), 48 elements" in proc.stdout
    expect = ("boundary        bem (inverse Laplace: dehoog, kernel recursive" if kind == "bem" else
              "boundary        fixed (Γ of an N = 5 lattice held fixed)")
    assert expect in proc.stdout
    assert sorted(p.name for p in d.iterdir()) == ["case.toml"]
    proc = _hexbem(["plot-lattice", d], elsewhere)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout == f"wrote {d / 'lattice.png'}\n"
    assert (d / "lattice.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in d.iterdir()) == ["case.toml", "lattice.png"]
    assert not list(elsewhere.iterdir())


def test_kernel_refuses_a_fixed_case(tmp_path):
    d, elsewhere = _fresh(tmp_path, "fixed")
    proc = _hexbem(["kernel", d, "--quiet"], elsewhere)
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("hexbem: error: ") and "the case has no half-plane far field (kind = 'fixed'" \
        in proc.stderr
    assert sorted(p.name for p in d.iterdir()) == ["case.toml"]

# `hexbem validate --quick --out DIR` is left out: README measures it at about 4 minutes on this machine
# unloaded (its runs: N = 4 and 6 to t = 30, a fixed lattice N = 16), beyond a test's budget here; the report
# itself is tested end to end on a tiny plan in tests/test_report.py. (Its --quiet turns the progress bars
# off; it still prints the report's path and headline numbers.)


def test_info_names_the_lock_rule(tmp_path, capsys):
    assert main(["info", str(CASES / "nonlinear-N8-2MN")]) == 0
    assert "lock            rigid at d_min = 0.9 d0, inelastic impact (projection)" in capsys.readouterr().out
    d = tmp_path / "spring"
    d.mkdir()
    text = (CASES / "nonlinear-N8-2MN" / "case.toml").read_text()
    assert 'lock = "rigid"' in text
    (d / "case.toml").write_text(text.replace('lock = "rigid"', 'lock = "spring"', 1))
    assert main(["info", str(d)]) == 0
    assert "lock            spring K_l = 5 K_e" in capsys.readouterr().out
