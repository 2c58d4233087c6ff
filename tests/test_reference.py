"""hexbem's nonlinear time-domain lattice against an independent explicit reference (issue 17, part 2).

The reference (:mod:`reference_lattice`) is RK4 at a fixed step with every transition located by bisection,
written from the module docstrings alone and sharing no code with hexbem.model, rheology or solver. Both
integrate the same small lattice: the N = 3 near field (σ = 0.15, seed 1, a weak cluster beside the load)
inside a fixed N = 5 lattice, 2 MN vertical at (0, 0), to t = 14, past the pulse's end at 4π (a restart
of hexbem's solver). On it hexbem and the reference log the same 33 events: 12 stick → lock (two
elements lock a second time, and five locks are released at the instant they begin because the
impact leaves them in tension), 11 lock → stick, 6 stick → slip and 4 slip → stick.

Measured convergence (this machine, reference = RK4 at dt = 0.0025, end 10, and dt = 0.005, end 14):

=====================  ==============  ======================
method                 max |Δu|/max|u|  max |Δt_event|
=====================  ==============  ======================
RK4 dt = 0.04          6.3e-9           3.0e-7
RK4 dt = 0.02          4.2e-10          1.8e-8
RK4 dt = 0.01          2.8e-11          1.1e-9
RK4 dt = 0.005         1.8e-12          6.3e-11
IDA rtol 1e-8          1.1e-8           1.3e-7
IDA rtol 1e-10         2.3e-10          1.3e-9
=====================  ==============  ======================

RK4's errors fall by 15–17 per halving of dt (fourth order, events included); IDA's by ~50 in u and ~100
in event times per factor 100 in rtol. The comparison is RK4 at dt = 0.01 against IDA at rtol = 1e-10,
whose expected difference is the sum of the two errors, 2.6e-10 in u and 2.4e-9 in event times; the
tolerances are ten times that: :data:`U_TOL` = 3e-9 and :data:`EVENT_TOL` = 2.5e-8. A modelling
difference between the two codes would show as a difference that does not fall with rtol, which the last
test checks (IDA at 1e-8 must be ≥ 10 times further from the reference than IDA at 1e-10).
"""

import collections

import numpy as np
import pytest

import reference_lattice as rl
from hexbem.case import load_case
from hexbem.simulation import build_dae
from hexbem.solver import integrate

CASE = """
[lattice]
N = 3
perturbation = 0.15
seed = 1
[nonlinearity]
enabled = true
geometry = "nonlinear"
lock = "rigid"
hysteresis = 1e-6
[[nonlinearity.weak_clusters]]
center = [-1.0, 0.9]
radius = 0.8
factor = 0.2
[load]
particle = [0, 0]
amplitude = 2.0e6
direction = [0.0, 1.0]
[time]
end = 14.0
output_interval = 0.25
[boundary]
kind = "fixed"
fixed_N = 5
[output]
receivers = [[0, 0], [-2, 2]]
"""

END = 14.0
OUTPUT_INTERVAL = 0.25
DTS = (0.04, 0.02, 0.01)          # the reference's steps; the comparison uses the last
RTOLS = (1e-8, 1e-10)             # hexbem's; the comparison uses the last
U_TOL = 3e-9                      # relative, 10 × (2.8e-11 RK4 + 2.3e-10 IDA), see the module docstring
EVENT_TOL = 2.5e-8                # absolute time, 10 × (1.1e-9 RK4 + 1.3e-9 IDA)
SECOND_PARTICLE = (-2, 2)         # beside the weak cluster

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("reference") / "case"
    d.mkdir()
    (d / "case.toml").write_text(CASE)
    case = load_case(d)
    dae, lat, _, _ = build_dae(case)
    t_out = np.arange(1, int(round(END / OUTPUT_INTERVAL)) + 1) * OUTPUT_INTERVAL
    stops = (case.pulse().duration,)
    ref = rl.from_dae(dae)
    reference = {dt: ref.integrate(t_out, dt, stops=stops) for dt in DTS}
    hexbem = {}
    for rtol in RTOLS:
        h = integrate(dae, t_out, rtol=rtol, atol=1e-4 * rtol, stops=stops)
        assert h.complete, h.message
        assert np.allclose(h.time, t_out, rtol=0, atol=1e-12)
        u = np.zeros((len(t_out), dae.n_particles, 2))
        F = len(dae.free)
        u[:, dae.free] = np.asarray(h.y)[:, :2 * F].reshape(len(t_out), F, 2)
        events = [rl.Event(t, e, f, to) for t, e, f, to in
                  zip(h.event_time, h.event_element, h.event_from, h.event_to)]
        hexbem[rtol] = (u, events)
    particles = (dae.load_particle, lat.index(*SECOND_PARTICLE))
    return dict(reference=reference, hexbem=hexbem, particles=particles, t_out=t_out)


def match_events(a, b):
    """Pair the events of two logs one by one: each event of ``a`` with the unpaired event of ``b`` of the
    same element and transition nearest in time. Returns the time differences (a − b) in the order of
    ``a``; fails if the logs do not pair up completely."""
    assert len(a) == len(b), f"{len(a)} events against {len(b)}"
    used = set()
    dt = []
    for ev in a:
        candidates = [(abs(ev.time - o.time), k) for k, o in enumerate(b)
                      if k not in used and (o.element, o.old, o.new) == (ev.element, ev.old, ev.new)]
        assert candidates, f"no partner for {ev}"
        _, k = min(candidates)
        used.add(k)
        dt.append(ev.time - b[k].time)
    return np.array(dt)


def relative_error(u, u_ref, p):
    return float(np.abs(u[:, p] - u_ref[:, p]).max() / np.abs(u_ref[:, p]).max())


def test_scenario_has_lock_slip_and_relock(runs):
    events = runs["reference"][DTS[-1]].events
    kinds = collections.Counter((e.old, e.new) for e in events)
    S, P, L = rl.STICK, rl.SLIP, rl.LOCK
    assert kinds[(S, L)] >= 10 and kinds[(L, S)] >= 10
    assert kinds[(S, P)] >= 3 and kinds[(P, S)] >= 3
    locks = collections.Counter(e.element for e in events if e.new == L)
    assert sum(c >= 2 for c in locks.values()) >= 2, "no element locks a second time"
    # The window passes the pulse's end, where hexbem's solver restarts.
    assert runs["t_out"][-1] > 4 * np.pi


def test_reference_converges_at_fourth_order(runs):
    r = runs["reference"]
    coarse, mid, fine = (r[dt] for dt in DTS)
    dt_cm = match_events(coarse.events, mid.events)
    dt_mf = match_events(mid.events, fine.events)
    ratio_events = np.abs(dt_cm).max() / np.abs(dt_mf).max()
    ratio_u = np.abs(coarse.u - mid.u).max() / np.abs(mid.u - fine.u).max()
    assert 10 < ratio_u < 25, ratio_u              # 16 for fourth order
    assert 10 < ratio_events < 25, ratio_events
    # Richardson: the error of the finest run is |mid − fine| / 15; it must be well inside the tolerances.
    scale = np.abs(fine.u).max()
    assert np.abs(mid.u - fine.u).max() / 15 / scale < U_TOL / 10
    assert np.abs(dt_mf).max() / 15 < EVENT_TOL / 10
    # The rigid locks hold their length (the drift feedback keeps the constraint).
    assert fine.max_lock_drift < 1e-10


def test_hexbem_matches_reference(runs):
    ref = runs["reference"][DTS[-1]]
    u, events = runs["hexbem"][RTOLS[-1]]
    dt = match_events(ref.events, events)
    assert np.abs(dt).max() < EVENT_TOL, np.abs(dt).max()
    for p in runs["particles"]:
        assert relative_error(u, ref.u, p) < U_TOL, (p, relative_error(u, ref.u, p))
    assert np.abs(u - ref.u).max() / np.abs(ref.u).max() < U_TOL


def test_hexbem_converges_to_reference(runs):
    """The difference is integration error: it falls with hexbem's rtol instead of levelling off."""
    ref = runs["reference"][DTS[-1]]
    (u_lo, ev_lo), (u_hi, ev_hi) = (runs["hexbem"][rtol] for rtol in RTOLS)
    p = runs["particles"][0]
    assert relative_error(u_lo, ref.u, p) > 10 * relative_error(u_hi, ref.u, p)
    assert np.abs(match_events(ref.events, ev_lo)).max() > 10 * np.abs(match_events(ref.events, ev_hi)).max()
