"""The cases shipped with hexbem (``cases/<name>/case.toml`` of the project), wherever hexbem is installed.

In the project the shipped cases are the top-level ``cases/`` directory. A wheel (``pip install .``)
installs them as package data, ``hexbem/cases/<name>/case.toml`` (pyproject.toml maps ``cases/`` to
``hexbem.cases``), found with :func:`importlib.resources.files`; an editable install, or hexbem imported
straight from a checkout, uses the checkout's ``cases/``. Only ``case.toml`` files are shipped: results
and figures a user writes into a shipped case directory belong to that directory, not to the package.

>>> "linear-N8" in shipped_cases()
True
>>> (shipped_case_path("linear-N8") / "case.toml").is_file()
True
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["shipped_cases", "shipped_case_path", "cases_root"]

CASE_FILE = "case.toml"


def cases_root() -> Path:
    """The directory holding the shipped cases, one sub-directory per case.

    The installed package data (``hexbem/cases``) if present, else the source tree's ``cases/`` beside the
    package (editable install or checkout). Raises ``FileNotFoundError`` if neither exists.
    """
    installed = resources.files("hexbem").joinpath("cases")
    if installed.is_dir():
        return Path(str(installed))        # a wheel is installed unzipped: a real directory
    source = Path(__file__).resolve().parent.parent / "cases"
    if source.is_dir():
        return source
    raise FileNotFoundError(f"no shipped cases: neither {installed} nor {source} exists (hexbem installed "
                            "without its package data?)")


def shipped_cases() -> list[str]:
    """Names of the shipped cases (the directories with a ``case.toml``), sorted.

    >>> shipped_cases()[:2]
    ['layer-N8-rigid-base', 'linear-N8']
    """
    root = cases_root()
    return sorted(p.name for p in root.iterdir() if (p / CASE_FILE).is_file())


def shipped_case_path(name: str) -> Path:
    """The directory of the shipped case ``name`` (holding ``case.toml``), for :func:`hexbem.case.load_case`.

    Raises ``KeyError`` naming the shipped cases if there is no such case.

    >>> shipped_case_path("nonlinear-N8-1MN").name
    'nonlinear-N8-1MN'
    """
    path = cases_root() / str(name)
    if not (path / CASE_FILE).is_file():
        raise KeyError(f"no shipped case {name!r}; shipped: {', '.join(shipped_cases())}")
    return path
