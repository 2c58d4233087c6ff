"""The README's examples work as written: the Python API section, and the "Your own case" walkthrough."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def _section(title: str) -> str:
    return README.split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


def _blocks(text: str, lang: str) -> list[str]:
    return [re.sub(r"^   ", "", b, flags=re.M) for b in re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)]


def _hexbem(args, cwd):
    return subprocess.run([sys.executable, "-m", "hexbem.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


def test_python_api_example_runs(tmp_path, monkeypatch, capsys):
    (code,) = _blocks(_section("Python API"), "python")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README Python API", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert re.fullmatch(r"u_z\(0, 0\) at t = 20: -?\d\.\d{4} ℓ, \d+ state events", out[0]), out
    assert out[-1] == "(1, 2, 2)"
    assert not list(tmp_path.iterdir())          # in memory: nothing written


def test_your_own_case_walkthrough(tmp_path):
    # The walkthrough's steps on a shortened run (t = 10 instead of 100, the rest as written).
    text = _section("Your own case")
    bash = _blocks(text, "bash")
    python = _blocks(text, "python")
    (toml,) = _blocks(text, "toml")
    assert bash[0].strip() == "hexbem copy nonlinear-N8-2MN mysite"
    proc = _hexbem(bash[0].split()[1:], tmp_path)
    assert proc.returncode == 0 and proc.stdout.startswith("wrote mysite/case.toml"), proc.stderr
    exec(compile(python[0].replace('"mysite/', f'"{tmp_path}/mysite/'), "README step 2", "exec"), {})
    case = tmp_path / "mysite" / "case.toml"
    data = tomllib.loads(case.read_text())
    data.update(tomllib.loads(toml))                        # step 3: the new [load] and [output]
    data["output"] = {**tomllib.loads(case.read_text())["output"], **tomllib.loads(toml)["output"]}
    from hexbem.tomltext import dump_toml

    case.write_text(dump_toml(data))
    proc = _hexbem(["info", "mysite"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "load            table at (0, 0), direction (0, 1), 'load.csv', linear, 301 samples, F̂ = max|F| = " \
        "1.606e+06 N" in proc.stdout
    assert "output          receivers (0, 0), (4, 2), (8, 4), (-8, 4);" in proc.stdout
    proc = _hexbem(["run", "mysite", "--t-end", "10", "--quiet"], tmp_path)
    assert proc.returncode == 0 and proc.stdout == "", proc.stderr
    results = tmp_path / "mysite" / "results" / "mysite.nc"
    proc = _hexbem(["plot", results, "--quiet"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "mysite" / "results" / "mysite-plots").glob("*.png"))) >= 4
    namespace = {}
    code = python[1].replace('"mysite/', f'"{tmp_path}/mysite/').replace("print(", "peaks = (")
    exec(compile(code, "README step 6", "exec"), namespace)
    assert list(namespace["peaks"].index) == ["(0, 0)", "(4, 2)", "(8, 4)", "(-8, 4)"]
    assert namespace["peaks"]["(0, 0)"] > namespace["peaks"]["(8, 4)"] > 0
