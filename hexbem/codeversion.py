"""Which code a result was computed with: a hash of the package sources that determine it, and run hashes.

:func:`code_version` hashes the modules a kind of result depends on (:data:`RUN_CODE` for time-domain
runs, :data:`LAPLACE_CODE` and :data:`ILT_CODE` for the references) with everything they import from
hexbem, transitively; :func:`run_hash` keys one time-domain run by its case text, end time, hexbem
version and code version; :func:`git_commit` names the checkout. The validation report
(:mod:`hexbem.runner`) reuses a cached result only when these match. This module reads source files and
asks git; it does not run or store anything.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

from . import __version__

PACKAGE = Path(__file__).resolve().parent
ROOT = PACKAGE.parent

#: Package files that never change results (excluded from :func:`code_version`): the validation report's own
#: modules, its figures and the command line.
NOT_RESULT_CODE = frozenset({"report.py", "validate.py", "plan.py", "runner.py", "references.py", "metrics.py",
                             "codeversion.py", "figures.py", "plots.py", "cli.py", "__main__.py"})


def _imports(module: str) -> set[str]:
    """Names of the hexbem modules that ``hexbem/<module>.py`` imports (anywhere in the file)."""
    import ast

    path = PACKAGE / f"{module}.py"
    if not path.exists():
        return set()
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level == 1 or base == "hexbem" or base.startswith("hexbem."):
                base = base.removeprefix("hexbem").lstrip(".") if node.level == 0 else base
                if base:
                    out.add(base.split(".")[0])
                else:
                    out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("hexbem."))
    return {m for m in out if (PACKAGE / f"{m}.py").exists()}


#: The modules whose sources (with their hexbem imports) determine each kind of result.
RUN_CODE = ("simulation", "case")
LAPLACE_CODE = ("laplace", "case", "loads")
ILT_CODE = ("halfplane", "case", "loads")


def code_version(roots=RUN_CODE) -> str:
    """A hash of the package sources that determine a result: the modules ``roots`` and everything they
    import from hexbem, transitively (plus ``__init__``), except the report, figure and CLI modules; e.g.
    ``src-0123456789abcdef``. Time-domain runs use :data:`RUN_CODE` (the simulation and the case
    loader), so an edit to, say, the inverse-Laplace half-plane reference does not invalidate them.

    >>> "greens" in _closure(("laplace",)) and "solver" not in _closure(("laplace",))
    True
    """
    h = hashlib.sha256()
    for name in sorted(_closure(roots) | {"__init__"}):
        path = PACKAGE / f"{name}.py"
        if path.name in NOT_RESULT_CODE or not path.exists():
            continue
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return f"src-{h.hexdigest()[:16]}"


def _closure(roots) -> set[str]:
    seen, todo = set(), list(roots)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_imports(m) - seen)
    return seen


def run_hash(case_text: str, t_end: float, code: str | None = None) -> str:
    """SHA-256 of a run: the case file text, the end time, the hexbem version and the code version."""
    payload = json.dumps({"case": case_text, "t_end": float(t_end), "hexbem": __version__,
                          "code": code or code_version()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def git_commit() -> str:
    """``git describe`` of the checkout hexbem runs from (with ``-dirty``), or "unknown"."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"

