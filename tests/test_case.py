"""Case files: the shipped cases load, and every error path gives a one-line message naming the key."""

import subprocess
import sys
from pathlib import Path

import pytest

from hexbem.case import CaseError, load_case, reference

CASES = Path(__file__).resolve().parents[1] / "cases"
SHIPPED = ["linear-N8", "nonlinear-N8-1MN", "nonlinear-N8-2MN", "nonlinear-N12-1MN", "nonlinear-N12-2MN",
           "layer-N8-rigid-base", "two-layers-N8"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_cases_load(name):
    case = load_case(CASES / name)
    assert case.name == name
    text = (CASES / name / "case.toml").read_text()
    head = text.split("[medium]")[0]                     # each carries its comment block on the paper
    assert "Section 4." in head or "Section 5" in head


def test_shipped_values():
    lin = load_case(CASES / "linear-N8")
    assert lin.lattice.N == 8 and lin.lattice.perturbation == 0 and not lin.nonlinearity.enabled
    assert lin.load.amplitude == 0.1e6
    for N in (8, 12):
        for amp in (1, 2):
            c = load_case(CASES / f"nonlinear-N{N}-{amp}MN")
            assert c.lattice.N == N and c.lattice.match_N == 8
            assert c.lattice.perturbation == pytest.approx(1 / 6)
            assert c.nonlinearity.friction_ratio == 0.4 and c.nonlinearity.lock_distance == 0.9
            assert c.nonlinearity.weak_clusters[0].factor == 0.2
            assert c.load.amplitude == amp * 1e6 and c.load.frequency == 0.5


def write(tmp_path, text):
    d = tmp_path / "case"
    d.mkdir(exist_ok=True)
    (d / "case.toml").write_text(text)
    return d


BAD = [
    ("[lattice]\nNN = 8\n", r"\[lattice\]: unknown key 'NN'; did you mean 'N'\?"),
    ("[medium]\ndensty = 1.0\n", r"unknown key 'densty'; did you mean 'density'\?"),
    ("[mediun]\ndensity = 1.0\n", r"unknown section 'mediun'; did you mean 'medium'\?"),
    ("[lattice]\nN = \"eight\"\n", r"\[lattice\] N must be an integer, got 'eight'"),
    ("[lattice]\nN = 8.0\n", r"\[lattice\] N must be an integer"),
    ("[lattice]\nN = 0\n", r"\[lattice\] N = 0 is out of range; it must be >= 1"),
    ("[lattice]\nN = -4\n", r"\[lattice\] N = -4 is out of range"),
    ("[medium]\nspacing = 0.0\n", r"\[medium\] spacing = 0.0 is out of range; it must be > 0"),
    ("[medium]\nyoungs_modulus = -2e7\n", r"\[medium\] youngs_modulus = -20000000.0 is out of range"),
    ("[medium]\ndamping_ratio = true\n", r"damping_ratio must be a number, got True"),
    ("[nonlinearity]\nenabled = 1\n", r"enabled must be true or false"),
    ("[nonlinearity]\nlock_distance = 1.5\n", r"lock_distance = 1.5 is out of range; it must be > 0 and <= 1"),
    ("[boundary]\nkind = \"absorbing\"\n", r"kind = 'absorbing' is not allowed; choose one of 'bem', 'fixed'"),
    ("[load]\nparticle = [0, 1]\n", r"\[load\] particle \(0, 1\): m \+ n must be even"),
    ("[load]\nparticle = [40, 0]\n", r"\[load\] particle = \[40, 0\] is not a free particle"),
    ("[load]\nparticle = [-16, 0]\n", r"\[load\] particle = \[-16, 0\] is not a free particle"),
    ("[load]\nparticle = [0]\n", r"\[load\] particle must be an array of 2 integers"),
    ("[load]\ndirection = [0.0, 0.0]\n", r"direction = \[0, 0\] has no direction"),
    ("[output]\nreceivers = [[0, 0], [30, 2]]\n", r"\[output\] receivers\[1\] = \[30, 2\] is outside"),
    ("[output]\nreceivers = [[1, 2]]\n", r"receivers\[0\]: receiver \(1, 2\): m \+ n must be even"),
    ("[output]\nvariables = [\"pressure\"]\n", r"variables\[0\] = 'pressure' is not allowed"),
    ("[time]\nend = 1.0\noutput_interval = 2.0\n", r"output_interval = 2 must not exceed end = 1"),
    ("[lattice]\nN = 4\nmatch_N = 6\n", r"match_N = 6 must be <= N = 4"),
    ("[lattice]\nN = 4\n[nonlinearity]\nradius = 6\n", r"\[nonlinearity\] radius = 6 must be <= N = 4"),
    ("[nonlinearity]\nradius = -1\n", r"\[nonlinearity\] radius = -1 is out of range; it must be >= 0"),
    ("[boundary]\nkind = \"fixed\"\nfixed_N = 4\n", r"fixed_N = 4 must be >= the near field's N = 8"),
    ("[lattice]\nperturbation = 0.3\nseed = 0\n", r"inverts a triangle"),
    ("[nonlinearity]\nenabled = true\n[[nonlinearity.weak_clusters]]\ncenter = [0.0, 6.9]\nradius = 1.0\n",
     r"weak cluster touches the interface"),
    ("[nonlinearity]\nenabled = true\n[[nonlinearity.weak_clusters]]\nradius = 1.0\n",
     r"weak_clusters\[0\]\] .*center = \[x, z\] and radius"),
    ("[nonlinearity]\n[[nonlinearity.weak_clusters]]\nfactr = 0.1\n", r"unknown key 'factr'; did you mean 'factor'"),
    ("[lattice\nN = 8\n", r"not valid TOML"),
    # A layered medium ([[medium.layers]]).
    ("[medium]\nbase = \"rigid\"\n", r"base = 'rigid' needs \[\[medium.layers\]\] above it"),
    ("[medium]\nbase = \"bedrock\"\n", r"base = 'bedrock' is not allowed; choose one of 'none', 'rigid'"),
    ("[solver]\nlinear_solver = \"lu\"\n",
     r"\[solver\] linear_solver = 'lu' is not allowed; choose one of 'auto', 'reduced', 'superlu'"),
    ("[[medium.layers]]\nrows = 0\n", r"\[medium.layers\[0\]\] rows = 0 is out of range; it must be >= 1"),
    ("[[medium.layers]]\nrows = 2.5\n", r"\[medium.layers\[0\]\] rows must be an integer"),
    ("[[medium.layers]]\nrows = 9\nyoungs_modulus = 0.0\n[[medium.layers]]\n",
     r"\[medium.layers\[0\]\] youngs_modulus = 0.0 is out of range; it must be > 0"),
    ("[[medium.layers]]\nrows = 9\n[[medium.layers]]\ndensity = -1.0\n", r"\[medium.layers\[1\]\] density = -1.0"),
    ("[[medium.layers]]\nthickness = 3\n", r"\[medium.layers\[0\]\]: unknown key 'thickness'"),
    ("[[medium.layers]]\n[[medium.layers]]\nrows = 4\n", r"layers\[0\]\] needs rows: only the last layer may omit"),
    ("[medium]\nbase = \"rigid\"\n[[medium.layers]]\n", r"layers\[0\]\] needs rows: base = 'rigid' lies under"),
    ("[[medium.layers]]\nrows = 20\n", r"rows = 20: with base = 'none' the last layer extends without end"),
    ("[medium]\nbase = \"rigid\"\n[[medium.layers]]\nrows = 8\n",
     r"\[lattice\] N = 8 reaches the rigid base \(row 8.*N <= 7"),
    ("[medium]\nlayers = 3\n", r"\[medium\] layers must be an array of tables"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_errors_name_file_and_key(tmp_path, text, message):
    d = write(tmp_path, text)
    with pytest.raises(CaseError, match=message) as info:
        load_case(d)
    msg = str(info.value)
    assert str(d / "case.toml") in msg and "\n" not in msg


def test_layers_take_the_medium_defaults_and_the_top_layer_sets_the_units(tmp_path):
    d = write(tmp_path, "[medium]\ndensity = 1800.0\nbase = \"rigid\"\n[[medium.layers]]\nrows = 10\n"
                        "youngs_modulus = 10e6\n[[medium.layers]]\nrows = 6\ndensity = 2700.0\n")
    case = load_case(d)
    lay = case.layering
    assert lay.depth == 16 and lay.rigid and len(lay.layers) == 2
    # The top layer (ρ from [medium], its own E) defines the units; the second has [medium]'s E = 20 MPa.
    assert case.medium.density == 1800.0 and case.medium.youngs_modulus == 10e6
    assert lay.layers[1].density == pytest.approx(2700 / 1800) and lay.layers[1].stiffness == pytest.approx(2.0)
    assert case.layers_si[1] == {"rows": 6, "density": 2700.0, "youngs_modulus": 20e6, "damping_ratio": 0.2}
    # No layers: the half-plane, exactly as before.
    assert load_case(write(tmp_path, "")).layering is None


def test_info_prints_the_layers(tmp_path):
    d = write(tmp_path, "[medium]\nbase = \"rigid\"\n[[medium.layers]]\nrows = 8\n[[medium.layers]]\nrows = 8\n"
                        "youngs_modulus = 80e6\n")
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "info", str(d)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "2 layers (8, 8 rows) on a rigid base" in out
    # Layer 2 at 4E: c_S doubles to 126.5 m/s (2·√(μ/ρ), μ = E/2.5), 0.7071 in the top layer's ℓω0.
    assert "E = 8e+07 Pa (4)" in out and "c_S = 126.5 m/s (0.7071)" in out
    assert "rigid base      row 16 (2.771 m) fixed; first cut-offs" in out
    assert "not proportional" in out


def test_run_refuses_what_a_layered_medium_cannot_run_yet(tmp_path):
    # one damping ratio in layers of different stiffness: C_e/K_e differs, no modal fit (the default kernel)
    d = write(tmp_path, "[medium]\nbase = \"rigid\"\n[[medium.layers]]\nrows = 6\n[[medium.layers]]\nrows = 6\n"
                        "youngs_modulus = 80e6\n[lattice]\nN = 4\n")
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "run", str(d), "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "kernel = 'recursive'" in proc.stderr and 'kernel = "direct"' in proc.stderr
    assert "not proportionally damped" in proc.stderr and "(here 0.2, 0.1)" in proc.stderr
    assert not (d / "results").exists()


def test_missing_case(tmp_path):
    with pytest.raises(CaseError, match="no case.toml in directory"):
        load_case(tmp_path)
    with pytest.raises(CaseError, match="no such case file or directory"):
        load_case(tmp_path / "nope")


def test_defaults_fill_an_empty_case(tmp_path):
    case = load_case(write(tmp_path, ""))
    assert case.lattice.N == 8 and case.boundary.kind == "bem" and case.output.receivers == ((0, 0), (8, 4))


def test_reference_lists_every_key():
    table = reference()
    for key in ("medium.density", "lattice.match_N", "nonlinearity.lock_stiffness_ratio",
                "nonlinearity.weak_clusters.radius", "boundary.ilt", "output.receivers"):
        assert f"`{key}`" in table


def test_cli_error_is_one_line_without_traceback(tmp_path):
    d = write(tmp_path, "[lattice]\nN = \"x\"\n")
    proc = subprocess.run([sys.executable, "-m", "hexbem.cli", "info", str(d)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("hexbem: error: ") and "[lattice] N must be an integer" in proc.stderr


def test_readme_case_reference_is_current():
    # The README's case-file table is generated from the schema; this keeps the two from drifting apart.
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert reference() in readme
