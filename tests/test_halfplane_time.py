"""The linear N = 8 lattice with the half-plane boundary in time, against two independent references.

A CI-sized version of ``validation/linear_halfplane.py`` and ``validation/nonreflection.py``
(the paper's Fig. 9 check, Section 4.3): ``cases/linear-N8`` to t = 24 with each far-field
representation (the sampled kernel with the history convolution, and the modal fit), against

- the half-plane response by inverse Laplace (:func:`hexbem.halfplane.time_response`), which shares
  nothing with the time-domain machinery but the lattice definition, at (0, 0) and (8, 4);
- a plain fixed-edge lattice of dimension 20 before its edge's first reflection reaches the receiver.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

from hexbem.case import load_case
from hexbem.halfplane import time_response
from hexbem.metrics import REFLECTION_SPEED, reflection_time
from hexbem.simulation import simulate

CASE = Path(__file__).resolve().parents[1] / "cases" / "linear-N8"
T_END = 24.0
RECEIVERS = [(0, 0), (8, 4)]


def _variant(tmp_path, name, boundary):
    d = tmp_path / name
    shutil.copytree(CASE, d, ignore=shutil.ignore_patterns("results", "kernels"))
    text = (d / "case.toml").read_text().replace('kind = "bem"', boundary)
    (d / "case.toml").write_text(text.replace("end = 100.0", f"end = {T_END}"))
    ds, hist = simulate(load_case(d))
    assert hist.complete, hist.message
    return ds


def _at(ds, r):
    return ds.displacement.sel(particle=ds.particle[(ds.m == r[0]) & (ds.n == r[1])]).values[1:, 0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("linear-N8")
    out = {k: _variant(tmp, k, f'kind = "bem"\nkernel = "{k}"') for k in ("direct", "recursive")}
    out["fixed"] = _variant(tmp, "fixed", 'kind = "fixed"\nfixed_N = 20')
    case = load_case(CASE)
    t = out["direct"].time.values[1:]
    out["ilt"] = time_response(case.load.particle, case.load.direction, case.pulse(), RECEIVERS, t,
                               zeta=case.medium.damping_ratio).values
    return out


@pytest.mark.parametrize("kernel", ["direct", "recursive"])
def test_linear_bem_against_half_plane_by_inverse_laplace(runs, kernel):
    # Measured (rtol 1e-7): direct 5.0e-7 (0,0) / 1.7e-6 (8,4), recursive 4.6e-7 / 1.6e-6; the
    # reference's own estimate is ~1e-11, so this is the time integration and the boundary. The issue's
    # target is 1e-4 to t = 100 (validation/linear_halfplane.py); 2e-5 keeps a 10× margin here.
    for k, r in enumerate(RECEIVERS):
        u, ref = _at(runs[kernel], r), runs["ilt"][:, k]
        assert np.linalg.norm(u - ref) / np.linalg.norm(ref) < 2e-5, r


def test_recursive_equals_direct(runs):
    # Two representations of the same far field (modal fit β̈ error ~1e-11 in its window); the runs differ
    # by IDA's own tolerance-level differences: measured 1.6e-7 (0,0), 3.7e-7 (8,4).
    for r in RECEIVERS:
        a, b = _at(runs["recursive"], r), _at(runs["direct"], r)
        assert np.linalg.norm(a - b) / np.linalg.norm(b) < 1e-5, r


def test_bem_against_fixed_lattice_before_its_reflection(runs):
    # The fixed-edge lattice is the half-plane until the first reflection from its edge arrives
    # (mirror-image path at 1.2 ℓω0, see hexbem.metrics.REFLECTION_SPEED; for N = 20 after t = 24 at both
    # receivers, so the whole run is compared). Measured 4.9e-7 (0,0), 1.4e-6 (8,4).
    t = runs["direct"].time.values[1:]
    for r in RECEIVERS:
        keep = t < reflection_time((0, 0), r, 20, 0.0, REFLECTION_SPEED)
        assert keep.sum() > 100
        a, b = _at(runs["direct"], r)[keep], _at(runs["fixed"], r)[keep]
        assert np.linalg.norm(a - b) / np.linalg.norm(b) < 2e-5, r
