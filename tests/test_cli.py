"""The CLI prints a correct summary and writes the lattice figure."""

import subprocess
import sys
from pathlib import Path

from hexbem.cli import main

CASES = Path(__file__).resolve().parents[1] / "cases"


def test_info_nonlinear_N12(capsys):
    assert main(["info", str(CASES / "nonlinear-N12-2MN")]) == 0
    out = capsys.readouterr().out
    # 247 particles for N = 12, 37 on Γ (CONVENTIONS §2); 2 MN = 0.1804 in units of 3 K_e ℓ.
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
    assert "Lanczos block" in proc.stderr and "4/4 [" in proc.stderr and "eigen-solve" in proc.stderr
    assert proc.stderr.index("Lanczos block") < proc.stderr.index("eigen-solve")
    assert "damped oscillators" in proc.stdout


def test_run_quiet_on_a_fresh_bem_case_prints_nothing(tmp_path):
    # The path scripts and batch jobs take: a bem case whose far field is not computed yet, --quiet, from
    # another working directory. The far field's progress bar is disabled there (it crashed once on the
    # attributes a disabled tqdm lacks); success prints nothing at all.
    d = tmp_path / "fresh"
    d.mkdir()
    (d / "case.toml").write_text("[lattice]\nN = 3\n[time]\nend = 3.0\n[output]\nreceivers = [[0, 0]]\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "run", str(d), "--quiet"], capture_output=True,
                          text=True, cwd=elsewhere)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""
    assert (d / "results" / "fresh.nc").exists() and any((d / "kernels").iterdir())
