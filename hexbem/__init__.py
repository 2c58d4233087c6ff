"""hexbem: a boundary method for the dynamic response of discrete hexagonal lattices.

The near field is a nonlinear Bingham-Kelvin-Voigt (BKV) lattice; the far field
is a linear viscoelastic half-plane of particles that enters through its
Laplace-domain dynamic compliance beta(s) on the interface Gamma.

The Python API (each name is documented where it lives):

- :func:`load_case`, :class:`Case` (``Case.from_dict``, ``case.replace``), :class:`CaseError`;
- :func:`shipped_cases`, :func:`shipped_case_path`: the cases that come with hexbem;
- :func:`simulate`: a time-domain run in memory, returning an :class:`xarray.Dataset`;
- :func:`laplace_response`: the Laplace-domain solve of the linear lattice with its boundary;
- :func:`open_results`, :func:`write_results`, :func:`to_si`: results files and SI units.

Names are imported on first use, so ``import hexbem`` stays quick and loads no solver.

Reference: J.S. Hoving, K.N. van Dalen, A.V. Metrikine, "A boundary method for
the dynamic response of discrete lattices".
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("hexbem")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

#: Public name -> (module, attribute).
_API = {
    "Case": ("case", "Case"),
    "CaseError": ("case", "CaseError"),
    "load_case": ("case", "load_case"),
    "shipped_cases": ("shipped", "shipped_cases"),
    "shipped_case_path": ("shipped", "shipped_case_path"),
    "simulate": ("api", "simulate"),
    "laplace_response": ("api", "laplace_response"),
    "open_results": ("results", "open_results"),
    "write_results": ("results", "write_dataset"),
    "to_si": ("results", "to_si"),
}

__all__ = ["__version__", *_API]


def __getattr__(name):
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'hexbem' has no attribute {name!r}") from None
    value = getattr(import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
