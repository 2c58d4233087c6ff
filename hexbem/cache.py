r"""The far-field store: modal fits and sampled kernels, shared between cases and processes.

What it holds
-------------
The half-plane far field enters a ``bem`` run through a modal fit (:mod:`hexbem.modal`) or a sampled
kernel (:mod:`hexbem.kernel`). Both cost seconds to minutes and depend only on a few parameters, not on
the case directory, so they are kept in one store and reused by every case and process that asks for
the same far field.

Where
-----
The store root is, in this order: the ``store`` argument of every function here (and of
:func:`hexbem.modalstore.modal_fit_for_case` and :func:`hexbem.kernelstore.kernel_for_case`), the environment
variable :data:`ENV_VAR` (``HEXBEM_CACHE_DIR``), or the user cache directory
``platformdirs.user_cache_dir("hexbem")`` (``~/.cache/hexbem`` on Linux, honouring ``XDG_CACHE_HOME``).
Every function takes the root as an argument so that a sweep can keep its own store (e.g.
``CASE/kernels``) and hand it to its workers.

Layout and key::

    <root>/modal/modal-N8-<key16>-T50.0.nc       a fit for the window (0, 50]
    <root>/modal/modal-N8-<key16>.lock           the key's lock file (empty, kept)
    <root>/kernel/kernel-N12-<key16>-T200.0.nc   a sampled kernel on [0, 200]

``<key16>`` is the first 16 hex digits of the SHA-256 of everything that defines the far field
*except the window*: :func:`hexbem.modal.modal_hash` (N, ζ, tol, the check grid, the fit's code
version) and :func:`hexbem.kernel.kernel_hash` (N, ζ, dt, tol, inverse-Laplace method and options,
the kernel's code version). The full key is also an attribute of the file and is checked on load; the
window is both in the name (to choose without opening files) and in the file's attributes
(``t_window`` resp. ``t_end``).

Which entry serves a request
----------------------------
A request for the window T is served by an entry of the same key whose window is ≥ T, the shortest such
one first (the least to read), if ``accept`` says it meets the tolerance on (0, T]. For a modal fit
that is :meth:`hexbem.modal.ModalFit.serves`: the fit is a block Gauss quadrature whose chain reflection
comes after its window, so it is accurate on the whole window and on any shorter one. Measured
(tests/test_cache.py ``test_longer_fit_is_as_good_on_the_shorter_window``, ζ = 0.2, tol = 1e-8): N = 2, the
window-20 fit against the window-10 fit on (0, 10]: max |Δβ̈| / max|β̈| = 9e-16, both 1.1e-11 from the
direct kernel; N = 8, windows 100 and 50 on (0, 50]: 1.2e-15. For a sampled kernel it is slicing the
first ceil(T/dt) + 1 samples (their error estimates are kept per time and re-evaluated over the slice). A request longer than every entry computes a new
entry for exactly T.

Policy: once a longer entry has been written, the shorter entries of its key are deleted — they serve
nothing the longer one does not (a kernel to t = 200 for N = 12 is 526 MB), and keeping one entry per
key keeps reuse predictable. (Should a longer entry ever fail ``accept`` on a short window, a short
entry is computed for it and then kept beside the longer one: pruning only removes shorter ones.)
Consequence: the far field a run uses, and so its results, depend on the store's content to within
the tolerance (a longer fit has more poles), not bit for bit.

Concurrency (POSIX)
-------------------
Each key has a lock file ``<stem>.lock`` held with ``fcntl.flock``: readers take it shared, a process
that computes takes it exclusive, re-checks the store (another process may have just written the
entry), computes, writes and prunes, so two processes never compute or write the same entry at once;
the second one waits and then reuses the first one's entry. flock works on local file systems and on
NFSv4 via Linux's emulation; where ``fcntl`` does not exist (Windows) locking is skipped: the atomic
writes still keep every reader safe, but two processes may then compute the same entry twice. A
read-only store (no lock file can be created) is read without a lock. A waiting process waits for as
long as the computation takes (minutes for N = 24 to t = 200), silently.

Integrity
---------
Entries are written atomically (:func:`hexbem.results.write_dataset`: a temporary file beside the
target, then ``os.replace``) and carry :data:`CHECKSUM_ATTR`, the SHA-256 of their numeric arrays'
bytes and of their other global attributes (:func:`checksum`). On load the checksum is recomputed; a
file that cannot be read, lacks the checksum, does not match it or belongs to another key is
:class:`DamagedEntry`: it is removed, with a :class:`RuntimeWarning` naming it (``warnings.warn``), and
the entry is recomputed — never used. Temporary files left by a killed writer are removed the next
time the key is locked exclusively.

>>> import tempfile
>>> root = store_root(tempfile.mkdtemp())
>>> entry_path("modal", 8, "ab" * 32, 50, store=root).relative_to(root).as_posix()
'modal/modal-N8-abababababababab-T50.0.nc'
>>> entries("modal", 8, "ab" * 32, store=root)
[]
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Mapping

import numpy as np

__all__ = ["ENV_VAR", "KINDS", "CHECKSUM_ATTR", "DamagedEntry", "store_root", "kind_dir", "entry_stem",
           "entry_path", "entries", "serving_entry", "locked", "checksum", "write_checked", "read_checked",
           "check_key", "fetch"]

#: Environment variable that overrides the default store root.
ENV_VAR = "HEXBEM_CACHE_DIR"
#: The kinds of entries, one sub-directory each.
KINDS = ("modal", "kernel")
#: Global attribute holding an entry's SHA-256 (:func:`checksum`).
CHECKSUM_ATTR = "sha256"


class DamagedEntry(ValueError):
    """A stored file that must not be used: unreadable, truncated, without or against its checksum, or of
    another key than its name says."""


# ---------------------------------------------------------------------------------------------
# Where entries live
# ---------------------------------------------------------------------------------------------

def store_root(store=None) -> Path:
    """The store's root directory (absolute; not created): ``store``, else ``$HEXBEM_CACHE_DIR``, else
    ``platformdirs.user_cache_dir("hexbem")``."""
    if store is None:
        store = os.environ.get(ENV_VAR) or None
    if store is None:
        import platformdirs

        store = platformdirs.user_cache_dir("hexbem")
    return Path(store).expanduser().absolute()


def kind_dir(kind: str, store=None) -> Path:
    """``<root>/<kind>``, the directory of one kind of entry ("modal" or "kernel")."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return store_root(store) / kind


def entry_stem(kind: str, N: int, key: str) -> str:
    """``<kind>-N<N>-<first 16 hex digits of key>``: the name shared by a key's entries and its lock."""
    return f"{kind}-N{int(N)}-{str(key)[:16]}"


def _window_text(window: float) -> str:
    return repr(float(window))          # exact: float(repr(x)) == x


def entry_path(kind: str, N: int, key: str, window: float, store=None) -> Path:
    """The file of the entry of ``key`` for the window (0, ``window``] (dimensionless time)."""
    return kind_dir(kind, store) / f"{entry_stem(kind, N, key)}-T{_window_text(window)}.nc"


def entries(kind: str, N: int, key: str, store=None) -> list[tuple[float, Path]]:
    """The stored entries of ``key`` as (window, path), shortest window first (names only; not opened)."""
    directory = kind_dir(kind, store)
    stem = entry_stem(kind, N, key)
    pattern = re.compile(re.escape(stem) + r"-T(?P<window>[0-9.eE+-]+)\.nc")
    out = []
    if directory.is_dir():
        for path in directory.glob(f"{stem}-T*.nc"):
            m = pattern.fullmatch(path.name)
            if m:
                try:
                    out.append((float(m["window"]), path))
                except ValueError:
                    continue        # not a name this module writes
    return sorted(out)


def serving_entry(kind: str, N: int, key: str, window: float, store=None) -> Path | None:
    """The entry a request for ``window`` would try first (the shortest with a window ≥ ``window``), or None.

    By name only: :func:`fetch` still verifies it (and may fall back to a longer one or compute).
    """
    for w, path in entries(kind, N, key, store):
        if w >= float(window):
            return path
    return None


# ---------------------------------------------------------------------------------------------
# Locks
# ---------------------------------------------------------------------------------------------

@contextmanager
def locked(kind: str, N: int, key: str, store=None, *, shared: bool = False) -> Iterator[Path]:
    """Hold the key's lock file (``fcntl.flock``, shared or exclusive) for the ``with`` block; yields its path.

    Exclusive: creates the directory and the lock file if needed, and waits for every other holder.
    Shared: waits only for an exclusive holder; without a lock file that can be opened (read-only store,
    nothing stored yet) it does not lock — there is then nobody to wait for. Without ``fcntl`` (not POSIX)
    it never locks (module docstring).
    """
    path = kind_dir(kind, store) / f"{entry_stem(kind, N, key)}.lock"
    try:
        import fcntl
    except ImportError:        # not POSIX
        fcntl = None
    fd = None
    if fcntl is not None:
        if not shared:
            path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            if not shared:
                raise
    try:
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield path
    finally:
        if fd is not None:
            os.close(fd)         # releases the lock


# ---------------------------------------------------------------------------------------------
# Integrity: checksummed netCDF
# ---------------------------------------------------------------------------------------------

def gamma_dof_coords(N: int) -> dict:
    """The coordinates of a far-field entry's Γ dofs, as ``{name: (dims, values, attrs)}``: ``row`` (the dof,
    canonical Γ order with x, z interleaved; hexbem.conventions §2) and on it the dof's particle ``dof_m``,
    ``dof_n`` and its ``dof_component`` (0 = x, 1 = z), for the kernel and modal-fit files alike.

    >>> c = gamma_dof_coords(1)
    >>> c["dof_m"][1].tolist(), c["dof_component"][1].tolist()[:4]
    ([-2, -2, -1, -1, 1, 1, 2, 2], [0, 1, 0, 1])
    """
    from . import geometry as geo

    parts = np.asarray(geo.interface(N), dtype=np.int32)
    n = 2 * len(parts)
    return {
        "row": ("row", np.arange(n, dtype=np.int32), {"long_name": "interface dof (canonical Gamma order, x z interleaved)"}),
        "dof_m": ("row", np.repeat(parts[:, 0], 2), {"long_name": "lattice index m of the dof's particle"}),
        "dof_n": ("row", np.repeat(parts[:, 1], 2), {"long_name": "lattice index n of the dof's particle"}),
        "dof_component": ("row", np.tile(np.array([0, 1], dtype=np.int8), n // 2),
                          {"long_name": "displacement component of the dof", "flag_values": np.array([0, 1], dtype=np.int8),
                           "flag_meanings": "x z"}),
    }


def json_text(obj) -> str:
    """JSON text (keys sorted) of an entry's metadata for a netCDF attribute: numpy scalars and arrays as numbers
    and lists, mappings as objects, complex numbers as [re, im], anything else by its ``str``.

    >>> json_text({"b": np.float64(0.5), "a": np.arange(2), "s": 1 + 2j})
    '{"a": [0, 1], "b": 0.5, "s": [1.0, 2.0]}'
    """
    def default(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, complex):
            return [o.real, o.imag]
        if isinstance(o, Mapping):
            return dict(o)
        return str(o)

    return json.dumps(obj, default=default, sort_keys=True)


def _plain(value):
    """An attribute as netCDF gives it back (bool → int, None → "none", numpy → Python), for hashing."""
    if isinstance(value, bool):
        return int(value)
    if value is None:
        return "none"
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def checksum(ds) -> str:
    """SHA-256 (hex) of a Dataset's numeric variables (name, dtype, shape and bytes, in name order) and of its
    global attributes other than :data:`CHECKSUM_ATTR` (as JSON, in the form netCDF returns them).

    >>> import xarray as xr
    >>> a = xr.Dataset({"v": ("x", np.arange(3.0))}, attrs={"N": np.int32(2)})
    >>> b = a.copy(deep=True)
    >>> b["v"].values[1] = 1.5
    >>> checksum(a) == checksum(a.copy(deep=True)), checksum(a) == checksum(b)
    (True, False)
    """
    h = hashlib.sha256()
    for name in sorted(map(str, ds.variables)):
        values = np.asarray(ds[name].values)
        if values.dtype.kind not in "biuf":
            continue
        values = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("<"))
        h.update(f"{name}|{values.dtype.str}|{values.shape}|".encode())
        h.update(values.tobytes())
    attrs = {str(k): _plain(v) for k, v in ds.attrs.items() if k != CHECKSUM_ATTR}
    h.update(json.dumps(attrs, sort_keys=True, ensure_ascii=False).encode())
    return h.hexdigest()


def write_checked(ds, path) -> Path:
    """Write ``ds`` with its :func:`checksum` in the attribute :data:`CHECKSUM_ATTR`, atomically
    (:func:`hexbem.results.write_dataset`); returns the path."""
    from .results import write_dataset

    ds = ds.copy()
    ds.attrs.pop(CHECKSUM_ATTR, None)
    ds.attrs[CHECKSUM_ATTR] = checksum(ds)
    return write_dataset(ds, path)


def read_checked(path, require: bool = True):
    """Read a file written by :func:`write_checked` fully into memory and verify its checksum.

    Raises :class:`DamagedEntry` if it cannot be read, if its checksum does not match, or (``require``)
    if it has none; with ``require=False`` a file without a checksum (written before checksums) is
    returned unverified.
    """
    from .results import read_dataset

    try:
        ds = read_dataset(path)
    except (OSError, ValueError, RuntimeError, KeyError, IndexError) as exc:
        raise DamagedEntry(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
    stored = ds.attrs.get(CHECKSUM_ATTR)
    if stored is None:
        if require:
            raise DamagedEntry(f"{path}: no {CHECKSUM_ATTR} attribute")
        return ds
    if str(stored) != checksum(ds):
        raise DamagedEntry(f"{path}: {CHECKSUM_ATTR} does not match the contents")
    return ds


def check_key(path, found, wanted) -> None:
    """Raise :class:`DamagedEntry` if a file's recorded key ``found`` is not the key ``wanted`` its name claims."""
    if str(found) != str(wanted):
        raise DamagedEntry(f"{path}: holds key {str(found)[:16]}…, not {str(wanted)[:16]}…")


# ---------------------------------------------------------------------------------------------
# Get or compute
# ---------------------------------------------------------------------------------------------

def _find(candidates, window, load, accept):
    """(obj, path) of the first candidate with window ≥ ``window`` that loads and is accepted, or None; and the
    damaged candidates as (path, reason)."""
    damaged = []
    for w, path in candidates:
        if w < window:
            continue
        try:
            obj = load(path)
        except (DamagedEntry, OSError, ValueError, RuntimeError, KeyError) as exc:
            damaged.append((path, str(exc)))
            continue
        if accept is None or accept(obj):
            return (obj, path), damaged
    return None, damaged


def _remove_stale_temporaries(kind, N, key, store):
    """Temporary files of the key left by a killed writer (only called with the exclusive lock held, when
    nobody else can be writing them)."""
    for tmp in kind_dir(kind, store).glob(f".{entry_stem(kind, N, key)}-T*.nc.tmp"):
        try:
            tmp.unlink()
        except OSError:
            pass


def fetch(kind: str, N: int, key: str, window: float, *, load: Callable, compute: Callable, save: Callable,
          accept: Callable | None = None, store=None):
    """The entry of ``key`` serving the window (0, ``window``]: reused if stored, else computed and stored.

    Parameters
    ----------
    kind, N, key : which far field ("modal" or "kernel"; N for the file name; the window-free key).
    window : requested window end (dimensionless time).
    load : ``load(path) -> obj``; raises :class:`DamagedEntry` (or OSError/ValueError) for a bad file.
    compute : ``compute() -> obj`` for exactly ``window``; may raise (nothing is written then).
    save : ``save(obj, path)``, writing with :func:`write_checked`.
    accept : ``accept(obj) -> bool``, whether a stored (longer) entry meets the tolerance on the window;
        None accepts every entry with a long enough window.
    store : the store root (:func:`store_root`).

    Returns ``(obj, path, origin)`` with origin "reused" or "computed".

    Under the shared lock the shortest sufficient entry is looked up; if there is none, or a damaged file
    was met, the exclusive lock is taken, the store looked at again (damaged files are removed with a
    warning), and only then is ``compute`` called, the entry written and the shorter entries of the key
    deleted (module docstring).
    """
    window = float(window)
    with locked(kind, N, key, store, shared=True):
        hit, damaged = _find(entries(kind, N, key, store), window, load, accept)
    if hit is not None and not damaged:
        return (*hit, "reused")
    with locked(kind, N, key, store):
        _remove_stale_temporaries(kind, N, key, store)
        hit, damaged = _find(entries(kind, N, key, store), window, load, accept)
        for path, reason in damaged:
            warnings.warn(f"hexbem far-field store: {path} is damaged and was removed ({reason}); it is "
                          "recomputed when needed", RuntimeWarning, stacklevel=3)
            try:
                path.unlink()
            except FileNotFoundError:
                pass
        if hit is not None:
            return (*hit, "reused")
        obj = compute()
        path = entry_path(kind, N, key, window, store)
        save(obj, path)
        for w, other in entries(kind, N, key, store):
            if w < window:
                try:
                    other.unlink()
                except FileNotFoundError:
                    pass
    return obj, path, "computed"
