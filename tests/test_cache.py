"""The far-field store (hexbem.cache): reuse across windows and case directories, locking between processes,
integrity, atomic writes and where the store is.

Every test takes its own empty store (the fixture ``private_store`` of conftest.py) and counts the fits or
kernel computations through a wrapper of :func:`hexbem.modal.modal_fit` / :func:`hexbem.kernel.compute_kernel`
where the stores call them (hexbem.modalstore, hexbem.kernelstore).
Far fields are N = 2 (or 1) with windows ≤ 20: a fit takes 0.1–0.2 s.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from hexbem import cache
from hexbem import kernel as K
from hexbem import kernelstore as KS
from hexbem import modalstore as hm
from hexbem.case import load_case

ZETA = 0.2
TOL = 1e-8


def make_case(directory: Path, N: int = 2, end: float = 10.0, kernel: str = "recursive") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "case.toml").write_text(
        f'[lattice]\nN = {N}\n[time]\nend = {end}\n[boundary]\nkind = "bem"\nkernel = "{kernel}"\n'
        f'kernel_dt = 0.1\n[output]\nreceivers = [[0, 0]]\n')
    return directory


@pytest.fixture
def fits(monkeypatch):
    """The windows of the modal fits computed during the test, in order."""
    calls = []
    real = hm.modal_fit

    def counted(N, zeta, t_window, *args, **kwargs):
        calls.append(t_window)
        return real(N, zeta, t_window, *args, **kwargs)

    monkeypatch.setattr(hm, "modal_fit", counted)
    return calls


def stored(store: Path, kind: str = "modal") -> list[str]:
    return sorted(p.name for p in (store / kind).iterdir()) if (store / kind).is_dir() else []


# --- the claim reuse rests on ------------------------------------------------------------------------------

def test_longer_fit_is_as_good_on_the_shorter_window():
    # A fit is accurate on its whole window, hence on any shorter one: the window-20 fit (19 blocks) and the
    # window-10 fit (15 blocks) agree on (0, 10] to rounding (measured 9e-16 of max|β̈|; before its chain's
    # reflection a quadrature is exact), and both agree with the direct de Hoog kernel there (measured 1.1e-11,
    # the direct kernel's own accuracy; its estimate says 9e-10).
    short, long = hm.modal_fit(2, ZETA, 10.0, TOL), hm.modal_fit(2, ZETA, 20.0, TOL)
    assert long.blocks > short.blocks
    direct = K.compute_kernel(2, ZETA, 10.0, 0.05, TOL)
    t = direct.t[1:]
    (b_short,), (b_long,) = short.kernels(t, (2,)), long.kernels(t, (2,))
    peak = np.abs(b_short).max()
    assert np.abs(b_long - b_short).max() / peak < 0.1 * TOL
    for b in (b_short, b_long):
        assert np.abs(b - direct.kernel.beta_ddot[1:]).max() / peak < 0.1 * TOL
    # the longer fit's own estimate, restricted to the short window, says so too
    assert long.serves(10.0) and long.error_t_within(10.0) <= long.error_t <= TOL
    assert not short.serves(20.0)


# --- reuse across windows and case directories ---------------------------------------------------------------

def test_longer_window_serves_shorter_without_refit(tmp_path, fits, private_store):
    case = load_case(make_case(tmp_path / "case", end=20.0))
    first = hm.modal_fit_for_case(case)
    assert first.info["origin"] == "computed" and fits == [20.0]
    for t_end in (10.0, 20.0, 0.5):
        again = hm.modal_fit_for_case(case, t_end=t_end)
        assert again.info["origin"] == "reused" and again.info["path"] == first.info["path"]
        assert again.t_window == 20.0 and again.info["t_requested"] == t_end
        assert again.info["error_t_requested"] <= TOL
        np.testing.assert_array_equal(again.vectors, first.vectors)
    assert fits == [20.0]
    assert stored(private_store) == [Path(first.info["path"]).name, f"modal-N2-{first.info['hash'][:16]}.lock"]


def test_longer_request_recomputes_and_replaces_the_shorter(tmp_path, fits, private_store):
    case = load_case(make_case(tmp_path / "case", end=10.0))
    short = hm.modal_fit_for_case(case)
    long = hm.modal_fit_for_case(case, t_end=20.0)
    assert (short.info["origin"], long.info["origin"]) == ("computed", "computed") and fits == [10.0, 20.0]
    assert not Path(short.info["path"]).exists() and Path(long.info["path"]).is_file()
    assert [p for p in stored(private_store) if p.endswith(".nc")] == [Path(long.info["path"]).name]
    assert hm.modal_fit_for_case(case).info["origin"] == "reused" and fits == [10.0, 20.0]


def test_two_case_directories_share_one_entry(tmp_path, fits, private_store):
    a = load_case(make_case(tmp_path / "a", end=10.0))
    b = load_case(make_case(tmp_path / "elsewhere" / "b", end=8.0))
    fa, fb = hm.modal_fit_for_case(a), hm.modal_fit_for_case(b)
    assert (fa.info["origin"], fb.info["origin"]) == ("computed", "reused") and fits == [10.0]
    assert fa.info["path"] == fb.info["path"] == str(hm.modal_store_path(b))
    assert not (tmp_path / "a" / "kernels").exists() and not (tmp_path / "elsewhere" / "b" / "kernels").exists()
    # another far field (other N) is another key, even in the same directory
    c = load_case(make_case(tmp_path / "c", N=1, end=10.0))
    assert hm.modal_fit_for_case(c).info["origin"] == "computed" and fits == [10.0, 10.0]


def test_direct_kernel_reuse_across_cases(tmp_path, monkeypatch, private_store):
    calls = []
    real = K.compute_kernel
    monkeypatch.setattr(KS, "compute_kernel", lambda *a, **k: calls.append(a[2]) or real(*a, **k))
    a = load_case(make_case(tmp_path / "a", N=1, end=2.0, kernel="direct"))
    b = load_case(make_case(tmp_path / "b", N=1, end=1.0, kernel="direct"))
    ka, kb = KS.kernel_for_case(a), KS.kernel_for_case(b)
    assert (ka.params["origin"], kb.params["origin"]) == ("computed", "reused") and calls == [2.0]
    assert ka.params["path"] == kb.params["path"] and len(kb.kernel.beta) == 11
    np.testing.assert_array_equal(kb.kernel.beta_ddot, ka.kernel.beta_ddot[:11])


# --- integrity --------------------------------------------------------------------------------------------

def _truncate(path: Path, values: np.ndarray):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip(path: Path, values: np.ndarray):
    # 64 bytes inside the stored array ``values`` (found by its bytes: netCDF-4 keeps it contiguous and
    # little-endian). Not "the middle of the file": that can be unused space, which damages nothing.
    data = bytearray(path.read_bytes())
    raw = np.ascontiguousarray(values, dtype="<f8").tobytes()
    start = data.find(raw[:64])
    assert start >= 0, "array not found in the file"
    at = start + len(raw) // 2
    data[at:at + 64] = bytes(b ^ 0xFF for b in data[at:at + 64])
    path.write_bytes(bytes(data))


def _retitle(path: Path, values: np.ndarray):
    # A changed attribute (here the recorded window) is caught too: the checksum covers the attributes.
    import netCDF4

    with netCDF4.Dataset(path, "a") as nc:
        nc.t_window = 1000.0


@pytest.mark.parametrize("damage", [_truncate, _flip, _retitle], ids=["truncated", "flipped", "attribute"])
def test_damaged_entry_is_removed_and_recomputed_with_a_warning(tmp_path, fits, private_store, damage):
    case = load_case(make_case(tmp_path / "case", end=10.0))
    good = hm.modal_fit_for_case(case)
    path = Path(good.info["path"])
    damage(path, good.vectors)
    with pytest.raises(cache.DamagedEntry):
        cache.read_checked(path)
    with pytest.warns(RuntimeWarning, match=f"{path.name} is damaged and was removed"):
        again = hm.modal_fit_for_case(case)
    assert again.info["origin"] == "computed" and fits == [10.0, 10.0] and again.info["path"] == str(path)
    np.testing.assert_array_equal(again.vectors, good.vectors)
    cache.read_checked(path)                          # the rewritten entry verifies
    assert hm.modal_fit_for_case(case).info["origin"] == "reused"


def test_damaged_kernel_is_recomputed(tmp_path, private_store):
    case = load_case(make_case(tmp_path / "case", N=1, end=1.0, kernel="direct"))
    good = KS.kernel_for_case(case)
    _flip(Path(good.params["path"]), good.kernel.beta_ddot)
    with pytest.warns(RuntimeWarning, match="is damaged"):
        again = KS.kernel_for_case(case)
    assert again.params["origin"] == "computed"
    np.testing.assert_array_equal(again.kernel.beta_ddot, good.kernel.beta_ddot)


def test_file_of_another_key_is_not_used(tmp_path, fits, private_store):
    # A file whose name claims a key its contents do not have (renamed, or a 64-bit prefix collision).
    case = load_case(make_case(tmp_path / "case", end=10.0))
    fit = hm.modal_fit(2, 0.25, 10.0, TOL)
    key = hm.modal_hash(2, ZETA, TOL)
    hm.save_modal_fit(fit, cache.entry_path("modal", 2, key, 10.0, private_store))
    with pytest.warns(RuntimeWarning, match="holds key"):
        got = hm.modal_fit_for_case(case)
    assert got.zeta == ZETA and got.info["origin"] == "computed"


# --- atomic writes and stale temporaries -------------------------------------------------------------------

def test_writes_leave_no_temporary_files(tmp_path, fits, private_store, monkeypatch):
    import xarray as xr

    case = load_case(make_case(tmp_path / "case", end=10.0))
    key = hm.modal_hash(2, ZETA, TOL)
    stem = cache.entry_stem("modal", 2, key)
    (private_store / "modal").mkdir(parents=True)
    stale = private_store / "modal" / f".{stem}-T10.0.abc123.nc.tmp"     # a writer killed mid-write
    stale.write_bytes(b"partial")
    real = xr.Dataset.to_netcdf

    def failing(self, path, *args, **kwargs):
        Path(path).write_bytes(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", failing)
    with pytest.raises(OSError, match="disk full"):
        hm.modal_fit_for_case(case)
    assert stored(private_store) == [f"{stem}.lock"]                    # no entry, no temporary (the stale one too)
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    fit = hm.modal_fit_for_case(case)
    assert fit.info["origin"] == "computed" and stored(private_store) == [f"{stem}-T10.0.nc", f"{stem}.lock"]


# --- where the store is -----------------------------------------------------------------------------------

def test_store_root_from_argument_environment_or_user_cache(tmp_path, monkeypatch, fits):
    import platformdirs

    monkeypatch.setenv(cache.ENV_VAR, str(tmp_path / "env"))
    assert cache.store_root() == tmp_path / "env"
    assert cache.store_root(tmp_path / "arg") == tmp_path / "arg"
    monkeypatch.delenv(cache.ENV_VAR)
    assert cache.store_root() == Path(platformdirs.user_cache_dir("hexbem")).absolute()
    monkeypatch.setenv(cache.ENV_VAR, "")                              # empty means unset
    assert cache.store_root() == Path(platformdirs.user_cache_dir("hexbem")).absolute()
    # the fit goes where the environment says, or where the argument says
    monkeypatch.setenv(cache.ENV_VAR, str(tmp_path / "env"))
    case = load_case(make_case(tmp_path / "case", end=10.0))
    a = hm.modal_fit_for_case(case)
    b = hm.modal_fit_for_case(case, store=tmp_path / "arg")
    assert Path(a.info["path"]).parent == tmp_path / "env" / "modal"
    assert Path(b.info["path"]).parent == tmp_path / "arg" / "modal"
    assert (a.info["origin"], b.info["origin"]) == ("computed", "computed") and fits == [10.0, 10.0]
    assert hm.modal_store_path(case, store=tmp_path / "arg") == Path(b.info["path"])


# --- two processes at once ---------------------------------------------------------------------------------

CHILD = textwrap.dedent("""
    import hashlib, json, sys, time
    from pathlib import Path
    import hexbem.modalstore as hm
    from hexbem.case import load_case

    case_dir, ready, go = map(Path, sys.argv[1:4])
    real = hm.modal_fit

    def slow(*args, **kwargs):
        # Widens the race: whoever computes holds the lock for over a second, so the other one's request is
        # certain to come while the entry is being computed.
        time.sleep(1.5)
        return real(*args, **kwargs)

    hm.modal_fit = slow
    case = load_case(case_dir)
    ready.touch()
    while not go.exists():
        time.sleep(0.01)
    start = time.perf_counter()
    fit = hm.modal_fit_for_case(case)
    print(json.dumps({"origin": fit.info["origin"], "path": fit.info["path"],
                      "wait": time.perf_counter() - start,
                      "poles": hashlib.sha256(fit.poles.tobytes()).hexdigest(),
                      "vectors": hashlib.sha256(fit.vectors.tobytes()).hexdigest()}))
""")


def test_two_processes_compute_one_entry(tmp_path, private_store):
    import json
    import os

    env = dict(os.environ, HEXBEM_CACHE_DIR=str(private_store))
    go = tmp_path / "go"
    procs, readies = [], []
    for i in range(2):
        d = make_case(tmp_path / f"case{i}", N=3, end=10.0)        # two case directories, one far field
        readies.append(tmp_path / f"ready{i}")
        procs.append(subprocess.Popen([sys.executable, "-c", CHILD, str(d), str(readies[-1]), str(go)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env))
    deadline = time.monotonic() + 120
    while not all(r.exists() for r in readies):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs), "children did not start"
        time.sleep(0.02)
    go.touch()
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=120)
        assert p.returncode == 0, stderr
        out.append(json.loads(stdout.strip().splitlines()[-1]))
    assert sorted(o["origin"] for o in out) == ["computed", "reused"]
    assert out[0]["path"] == out[1]["path"]
    assert out[0]["poles"] == out[1]["poles"] and out[0]["vectors"] == out[1]["vectors"]
    reused = next(o for o in out if o["origin"] == "reused")
    assert reused["wait"] > 1.0                                        # it waited for the computing one
    assert [p for p in stored(private_store) if p.endswith(".nc")] == [Path(out[0]["path"]).name]
    computed = hm.load_modal_fit(out[0]["path"])
    assert hashlib.sha256(computed.vectors.tobytes()).hexdigest() == out[0]["vectors"]
