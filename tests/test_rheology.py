"""Tests of hexbem.rheology: one BKV element driven through every transition.

The IDA tests integrate a one-element problem (spring lock) with scikit-sundae,
switching states at each root and then applying the due cascade (event_values →
due_rootinfo → apply_roots until nothing is due; also at the start and at each
kink of the input), re-initialising with ``init_step``, and compare with
closed-form (piecewise-analytic) responses. Tolerances are tied to the IDA
tolerances RTOL/ATOL used here, and each states why it is what it is.
"""

import os
from typing import NamedTuple

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest
from scipy.optimize import brentq
from sksundae.ida import IDA

from hexbem import rheology as rh
from hexbem.rheology import LOCK, SLIP, STICK, ElementParams

RTOL = 1e-10
ATOL = 1e-13
H = rh.DEFAULT_HYSTERESIS


# ----------------------------------------------------------------------------- driver


class Switch(NamedTuple):
    """One logged transition of the harness."""

    t: float
    slot: int
    old: int
    new: int
    dissipated: float
    y: np.ndarray
    kind: str          # "root": reported by IDA; "due": found by the due cascade (start, kink, after a root)
    d_lock: float      # the element's d_lock after the switch


class OneElement:
    """A single BKV element with the spring lock (Eq. 41), integrated with IDA.

    mode "elong": the elongation e(t) is prescribed, piecewise linear through
    ``knots`` = [(t0, e0), (t1, e1), ...]; y = [ε_B, W, D_v, D_b, D_f].

    mode "mass": a particle of mass ``mass`` at x = e, tied to a wall by the
    element (d = d0 + x), loaded by ``force`` = [(t_start, f(t)), ...];
    y = [x, v, ε_B, W, D_v, D_b, D_f].

    W is the input work (∫F ė dt resp. ∫f v dt), D_v, D_b, D_f the viscous,
    Bingham-viscous and friction dissipation, integrated as IDA quadratures.

    Only the spring lock can be driven here: the rigid lock's contact force λ is an
    algebraic variable of the lattice DAE (a length constraint), which neither a
    prescribed elongation nor this one-dof particle without a λ row can carry.
    """

    def __init__(self, params, d0, mode, *, knots=None, mass=1.0, force=None, x0=0.0, v0=0.0,
                 hysteresis=H, rtol=RTOL, atol=ATOL):
        if params.lock != "spring":
            raise ValueError("OneElement drives the spring lock only (the rigid lock needs the lattice DAE)")
        self.p, self.d0, self.mode, self.m, self.h = params, float(d0), mode, float(mass), hysteresis
        modes = rh.Modes.initial(params)
        self.state, self.sigma, self.d_lock = modes.state, modes.sigma, modes.d_lock
        if mode == "elong":
            kt = np.array(knots, float)
            self.breaks = list(kt[1:-1, 0])
            self.segs = [(kt[k, 0], kt[k, 1], (kt[k + 1, 1] - kt[k, 1]) / (kt[k + 1, 0] - kt[k, 0]))
                         for k in range(len(kt) - 1)]
            self.t0, self.t_end = kt[0, 0], kt[-1, 0]
            self.nk = 1  # number of kinematic variables before the quadratures (here ε_B only)
            self.y0 = np.zeros(5)
        else:
            self.force = force
            self.breaks = [tb for tb, _ in force[1:]]
            self.t0 = force[0][0]
            self.nk = 3
            self.y0 = np.zeros(7)
            self.y0[0], self.y0[1] = x0, v0
        self.piece = 0
        self.iB = self.nk - 1  # index of ε_B
        self.log = []          # Switch records, in order
        self.lock_diss = 0.0
        self.rtol, self.atol = rtol, atol

    # kinematics from (t, y) -- used by the residual, the Jacobian and the events alike
    def kin(self, t, y):
        if self.mode == "elong":
            ts, es, b = self.segs[self.piece]
            e = es + b * (t - ts)
            return e, b, y[0]
        return y[0], y[1], y[2]

    def f_ext(self, t):
        return self.force[self.piece][1](t)

    def res(self, t, y, yp, r):
        p, st, sg = self.p, self.state, self.sigma
        e, ed, eB = self.kin(t, y)
        eBd = yp[self.iB]
        d = self.d0 + e
        F = rh.element_force(st, sg, e, ed, eB, eBd, d, p, d_lock=self.d_lock)[0]
        rB = rh.epsB_residual(st, sg, e, ed, eB, eBd, p)[0]
        dp = rh.dissipation_power(st, ed, eBd, p)
        q = self.nk
        if self.mode == "elong":
            r[0] = rB
            r[q] = yp[q] - F * ed
        else:
            r[0] = yp[0] - y[1]
            r[1] = self.m * yp[1] + F - self.f_ext(t)
            r[2] = rB
            r[q] = yp[q] - self.f_ext(t) * y[1]
        r[q + 1] = yp[q + 1] - dp.viscous[0]
        r[q + 2] = yp[q + 2] - dp.bingham[0]
        # F_cr σ ε̇_B equals F_cr |ε̇_B| in slip and is smooth (friction dissipation)
        r[q + 3] = yp[q + 3] - (p.F_cr[0] * sg[0] * eBd if st[0] == SLIP else 0.0)

    def jac(self, t, y, yp, r, cj, J):
        """Analytic Jacobian J = ∂r/∂y + cj ∂r/∂yp from the module's partials."""
        p, st, sg = self.p, self.state, self.sigma
        fp = rh.force_partials(st, p)
        rp = rh.residual_partials(st, p)
        e, ed, eB = self.kin(t, y)
        eBd = yp[self.iB]
        slip = st[0] == SLIP
        J[:, :] = 0.0
        q = self.nk
        if self.mode == "elong":
            J[0, 0] = rp.dr_depsB[0] + cj * rp.dr_depsBdot[0]
            J[q, 0] = -ed * (fp.dF_depsB[0] + cj * fp.dF_depsBdot[0])
            J[q + 1, 0] = cj * 2 * p.C_e[0] * (ed - eBd)
            iB = 0
        else:
            J[0, 0], J[0, 1] = cj, -1.0
            J[1, 0] = fp.dF_de[0] + fp.dF_dd[0]  # d = d0 + x
            J[1, 1] = self.m * cj + fp.dF_dedot[0]
            J[1, 2] = fp.dF_depsB[0] + cj * fp.dF_depsBdot[0]
            J[2, 0] = rp.dr_de[0]
            J[2, 1] = rp.dr_dedot[0]
            J[2, 2] = rp.dr_depsB[0] + cj * rp.dr_depsBdot[0]
            J[q, 1] = -self.f_ext(t)
            J[q + 1, 1] = -2 * p.C_e[0] * (ed - eBd)
            J[q + 1, 2] = cj * 2 * p.C_e[0] * (ed - eBd)
            iB = 2
        if slip:
            J[q + 2, iB] = -cj * 2 * p.C_f[0] * eBd
            J[q + 3, iB] = -cj * p.F_cr[0] * sg[0]
        for k in range(4):
            J[q + k, q + k] = cj

    def event_values(self, t, y):
        e, ed, eB = self.kin(t, y)
        return rh.event_values(self.state, self.sigma, e, ed, eB, self.d0 + e, self.p, self.h,
                               d_lock=self.d_lock)

    def events(self, t, y, yp, g):
        g[:] = self.event_values(t, y).ravel()

    # -- helpers
    def energies(self, t, y):
        """(input work, kinetic, stored, viscous, bingham, friction, lock) at (t, y)."""
        e, ed, eB = self.kin(t, y)
        q = self.nk
        kin = 0.5 * self.m * y[1] ** 2 if self.mode == "mass" else 0.0
        stored = rh.stored_energy(self.state, e, eB, self.d0 + e, self.p, d_lock=self.d_lock)[0]
        return y[q], kin, stored, y[q + 1], y[q + 2], y[q + 3], self.lock_diss

    def _apply(self, t, y, rootinfo, kind):
        """Switch the slots of ``rootinfo`` (IDA's layout) with apply_roots, and log every switch."""
        e, ed, eB = self.kin(t, y)
        sw = rh.apply_roots(self.state, self.sigma, rootinfo, e, ed, eB, self.d0 + e, self.p, self.h,
                            d_lock=self.d_lock)
        for k in range(sw.index.size):
            self.log.append(Switch(float(t), int(sw.slot[k]), int(sw.old_state[k]), int(sw.new_state[k]),
                                   float(sw.dissipated[k]), np.array(y), kind, float(sw.d_lock[sw.index[k]])))
        self.lock_diss += float(sw.dissipated.sum())
        self.state, self.sigma, self.d_lock = sw.state, sw.sigma, sw.d_lock

    def _cascade(self, t, y, max_rounds=10):
        """The due cascade (what replaced rh.settle): evaluate the events, apply the due slots, repeat
        until nothing is due. Used at the start, at each kink of the input and after each IDA root."""
        for _ in range(max_rounds):
            due = rh.due_rootinfo(self.event_values(t, y))
            if not due.any():
                return
            self._apply(t, y, due, "due")
        raise RuntimeError(f"transitions at t = {t} did not settle in {max_rounds} rounds")

    def _loop(self, t_end, t_out):
        t = self.t0
        y = self.y0.copy()
        self._cascade(t, y)
        out = self.solver.init_step(t, y, np.zeros_like(y))
        assert out.success, out.message
        n_seen = 0
        stops = sorted(set([float(s) for s in t_out if self.t0 < s <= t_end] +
                           [b for b in self.breaks if self.t0 < b < t_end] + [t_end]))
        rec_t, rec_y, rec_s = [], [], []
        for ts in stops:
            tb = next((b for b in self.breaks[self.piece:] if b > t), t_end)
            tb = min(tb, t_end)
            while t < ts:
                out = self.solver.step(ts, tstop=tb)
                if out.status == 2:
                    # the root info of this return is the newest row of the cumulative log
                    rows = out.i_events
                    assert rows.shape[0] == n_seen + 1
                    n_seen += 1
                    t = out.t
                    self._apply(t, out.y, rows[-1], "root")
                    self._cascade(t, out.y)
                    out = self.solver.init_step(t, out.y, out.yp)
                    assert out.success, out.message
                elif out.status in (0, 1):
                    t = out.t
                else:
                    raise RuntimeError(f"IDA failed at t={out.t}: {out.message}")
            if self.piece < len(self.breaks) and abs(t - self.breaks[self.piece]) <= 1e-14 * max(1, t):
                # kink of the input: switch segment, apply the transitions now due, re-initialise
                self.piece += 1
                self._cascade(t, out.y)
                out = self.solver.init_step(t, out.y, out.yp)
                assert out.success, out.message
            rec_t.append(t)
            rec_y.append(out.y.copy())
            rec_s.append(int(self.state[0]))
        self.y_end = out.y.copy()
        return np.array(rec_t), np.array(rec_y), np.array(rec_s)


def make_solver(prob):
    """Build the IDA object with the fixed event directions of the module.

    ``direction`` and ``terminal`` are attributes of the events callable, read
    once when IDA sets itself up; a bound method cannot carry attributes, so
    it is wrapped in a plain function. ``calc_initcond="yp0"`` makes every
    ``init_step`` (the start, each root, each kink of the input) recompute a
    consistent yp for the new state.
    """
    def events(t, y, yp, g):
        prob.events(t, y, yp, g)

    events.direction = rh.event_directions(1)
    events.terminal = [False] * rh.N_SLOTS
    prob.solver = IDA(prob.res, jacfn=prob.jac, eventsfn=events, num_events=rh.N_SLOTS,
                      rtol=prob.rtol, atol=prob.atol, calc_initcond="yp0", calc_init_dt=1e-3,
                      linsolver="dense", max_num_steps=200000)
    return prob


def run(prob, t_end, t_out=()):
    make_solver(prob)
    return prob._loop(t_end, t_out)


# ----------------------------------------------------------------------------- closed forms


def reference_elongation(knots, K_e, C_e, C_f, F_cr, K_l, d0, d_min, h):
    """Piecewise closed-form response of one element (spring lock) to a piecewise-linear e(t).

    Written from the model equations only (not from hexbem.rheology). In
    stick and lock ε_B is constant. In slip with ė = b and direction σ,
    (C_e + C_f) ε̇_B = K_e (e − ε_B) + C_e b − σ F_cr is linear first order
    with time constant τ = (C_e + C_f)/K_e, so
    ε_B(t) = e(t) − (σ F_cr + C_f b)/K_e + A exp(−(t − t_s)/τ).
    Slip ends (σ F_tr = F_cr, i.e. ε̇_B = 0) at
    t_s + τ ln(K_e A / ((C_e + C_f) b)). Stick ends when the linear F_tr(t)
    reaches ±F_cr (1 + h); lock starts when e(t) falls through d_min − d0 with
    ė < −h. The lock spring is anchored at the elongation e_lock where its lock
    began and is released when ė > h (only at a kink here, since ė is piecewise
    constant), dissipating ½ K_l (e − e_lock)².

    At a kink, the rules that are due with the new rate b are applied until
    none is: release (ė > h; on to slip if |F_tr| > F_cr (1 + h)), re-lock below
    d_min (e < d_min − d0 and ė < −h), slip end (σ F_tr < F_cr), slip start
    (|F_tr| > F_cr (1 + h)).

    Returns (events, phases, lock_dissipation): events = [(t, old, new)],
    phases = [(t_start, t_stop, state, sigma, t_seg, e_seg, b, epsB_start)].
    """
    tau = (C_e + C_f) / K_e
    ek = d_min - d0
    kt = np.array(knots, float)
    t, st, sg, eB, e_lock = kt[0, 0], 0, 0, 0.0, ek
    events, phases, lock_diss = [], [], 0.0

    for k in range(len(kt) - 1):
        ts, es, te = kt[k, 0], kt[k, 1], kt[k + 1, 0]
        b = (kt[k + 1, 1] - es) / (te - ts)

        def e_of(tt):
            return es + b * (tt - ts)

        while k > 0:  # rules at a kink, with the new rate b, until none is due
            Ftr = K_e * (e_of(t) - eB) + C_e * b
            if st == 2 and b > h:
                lock_diss += 0.5 * K_l * (e_of(t) - e_lock) ** 2
                new = (1, int(np.sign(Ftr))) if abs(Ftr) > F_cr * (1 + h) else (0, 0)
            elif st in (0, 1) and e_of(t) < ek and b < -h:
                new = (2, 0)
                e_lock = e_of(t)
            elif st == 1 and sg * Ftr < F_cr:
                new = (0, 0)
            elif st == 0 and abs(Ftr) > F_cr * (1 + h):
                new = (1, int(np.sign(Ftr)))
            else:
                break
            events.append((t, st, new[0]))
            st, sg = new
        while True:
            cand = [(te, None)]
            if b < -h and st in (0, 1) and e_of(t) > ek:
                cand.append((ts + (ek - es) / b, (2, 0)))
            if st == 0 and b != 0:
                target = np.sign(b) * F_cr * (1 + h)
                # K_e (e(t) - eB) + C_e b = target
                cand.append((ts + ((target - C_e * b) / K_e + eB - es) / b, (1, int(np.sign(b)))))
            if st == 1:
                A = eB - e_of(t) + (sg * F_cr + C_f * b) / K_e
                ratio = (C_e + C_f) * b / (K_e * A) if A != 0 else -1.0
                if 0 < ratio < 1:
                    cand.append((t - tau * np.log(ratio), (0, 0)))
            cand = [c for c in cand if c[0] > t * (1 + 1e-15) + 1e-15 and c[0] <= te]
            tn, new = min(cand, key=lambda c: c[0])
            phases.append((t, tn, st, sg, ts, es, b, eB))
            if st == 1:
                A = eB - e_of(t) + (sg * F_cr + C_f * b) / K_e
                eB = e_of(tn) - (sg * F_cr + C_f * b) / K_e + A * np.exp(-(tn - t) / tau)
            t = tn
            if new is None:
                break
            if new[0] == 2:
                e_lock = ek
            events.append((t, st, new[0]))
            st, sg = new
    return events, phases, lock_diss


def reference_epsB(phases, tt, K_e, C_e, C_f, F_cr):
    tau = (C_e + C_f) / K_e
    out = np.empty_like(tt)
    for i, t in enumerate(tt):
        for (t0, t1, st, sg, ts, es, b, eB0) in phases:
            if t0 <= t <= t1:
                break
        if st == 1:
            e0 = es + b * (t0 - ts)
            A = eB0 - e0 + (sg * F_cr + C_f * b) / K_e
            out[i] = es + b * (t - ts) - (sg * F_cr + C_f * b) / K_e + A * np.exp(-(t - t0) / tau)
        else:
            out[i] = eB0
    return out


def damped(x0, v0, s, m, K, C):
    """Free response of m x'' + C x' + K x = 0 (underdamped): (x(s), v(s))."""
    g = C / (2 * m)
    w0 = np.sqrt(K / m)
    wd = np.sqrt(w0**2 - g**2)
    B = (v0 + g * x0) / wd
    ex = np.exp(-g * s)
    x = ex * (x0 * np.cos(wd * s) + B * np.sin(wd * s))
    v = ex * (v0 * np.cos(wd * s) - (w0**2 * x0 + g * v0) / wd * np.sin(wd * s))
    return x, v


def first_velocity_zero(x0, v0, m, K, C):
    """Smallest s > 0 with v(s) = 0 for the free damped oscillator, in closed form.

    v(s) ∝ v0 cos(ω_d s) − B' sin(ω_d s) = R cos(ω_d s + φ) with
    tan φ = B'/v0, so ω_d s = π/2 − φ (mod π).
    """
    g = C / (2 * m)
    w0 = np.sqrt(K / m)
    wd = np.sqrt(w0**2 - g**2)
    Bp = (w0**2 * x0 + g * v0) / wd
    phi = np.arctan2(Bp, v0)
    th = np.mod(np.pi / 2 - phi, np.pi)
    if th <= 0:
        th += np.pi
    return th / wd


# ----------------------------------------------------------------------------- IDA tests

PARS_RAMP = dict(K_e=1 / 3, C_e=0.01, C_f=0.2, F_cr=0.01, K_l=1.0)
D0, DMIN = 1.0, 0.9


def test_elongation_ramp_through_all_states():
    """Prescribed e(t): ramp up, reverse, compress into lock, reverse again.

    Sequence (closed form in reference_elongation): stick → slip(+) at
    t* = (F_cr(1+h) − C_e a)/(K_e a); the ramp reverses at t = 6 while slipping;
    slip → stick when σF_tr = F_cr; stick → slip(−); slip → lock at
    e = d_min − d0 (spring anchored there); the second reversal (t = 25, ė = +a > h)
    makes the release due: the due cascade releases the lock straight into slip(−)
    at d = 0.87 < d_min, where it does not lock again (ė > 0); slip ends; then
    stick → slip(+).
    """
    a = 0.01
    knots = [(0, 0), (6, 6 * a), (25, -13 * a), (40, 2 * a)]
    p = ElementParams.from_rest_lengths(d0=[D0], **PARS_RAMP, lock="spring")
    ref_ev, phases, ref_lock = reference_elongation(knots, d0=D0, d_min=DMIN, h=H, **PARS_RAMP)
    prob = OneElement(p, D0, "elong", knots=knots)
    T, Y, S = run(prob, 40.0, np.linspace(0, 40, 401))

    # the same transitions in the same order
    assert [(x[2], x[3]) for x in prob.log] == [(o, n) for (_, o, n) in ref_ev]
    assert [(o, n) for (_, o, n) in ref_ev] == [(0, 1), (1, 0), (0, 1), (1, 2), (2, 1), (1, 0), (0, 1)]
    # every switch is an IDA root except the release, which the kink at t = 25 makes due (slot 0)
    assert [(x.kind, x.slot) for x in prob.log] == [("root", 0), ("root", 0), ("root", 1), ("root", 2),
                                                    ("due", 0), ("root", 0), ("root", 0)]
    assert prob.log[4].t == 25.0
    # the spring is anchored where the lock began (the root d = d_min, exact to rounding since e(t)
    # is prescribed); the release moves d_lock to the release length d(25) = 0.87
    assert abs(prob.log[3].d_lock - DMIN) < 1e-13
    assert prob.log[4].d_lock == pytest.approx(D0 - 0.13, abs=1e-15)
    t_ida = np.array([x[0] for x in prob.log])
    t_ref = np.array([x[0] for x in ref_ev])
    # stick -> slip first: F_tr is linear in t, so IDA's root finder lands on
    # the closed form to rounding (measured 4e-16).
    t_star = (PARS_RAMP["F_cr"] * (1 + H) - PARS_RAMP["C_e"] * a) / (PARS_RAMP["K_e"] * a)
    assert abs(t_ida[0] - t_star) < 1e-12
    # The other roots depend on the integrated ε_B: measured 2.3e-10 for
    # rtol = 1e-10. 1e-8 allows a factor ~40 while still being ~100 RTOL.
    assert np.max(np.abs(t_ida - t_ref)) < 1e-8

    # ε_B against the piecewise closed form at 401 output times:
    # measured 4.3e-11 of a range of 0.088 (5e-10 relative, i.e. ~5 RTOL);
    # 1e-9 absolute leaves a factor 20.
    ref = reference_epsB(phases, T, **{k: PARS_RAMP[k] for k in ("K_e", "C_e", "C_f", "F_cr")})
    assert np.max(np.abs(Y[:, 0] - ref)) < 1e-9

    # stick-phase force K_e a t + C_e a, exact up to the first root
    ts = T[(T > 0) & (T < t_star)]
    Fs = [rh.element_force(STICK, 0, a * t, a, Y[T == t][0, 0], 0.0, D0 + a * t, p)[0] for t in ts]
    np.testing.assert_allclose(Fs, PARS_RAMP["K_e"] * a * ts + PARS_RAMP["C_e"] * a, rtol=1e-13)

    # at the slip -> stick root, sigma F_tr = F_cr (sigma = +1 in the first slip
    # phase), evaluated from IDA's y at the root: measured 3e-17, i.e. the
    # root-location error times dF_tr/dt; bound 1e-12 = 1e-10 F_cr.
    sw = next(x for x in prob.log if (x.old, x.new) == (SLIP, STICK))
    Ftr = rh.trial_force(6 * a - a * (sw.t - 6), -a, sw.y[0], p)[0]
    assert abs(Ftr - PARS_RAMP["F_cr"]) < 1e-12

    # lock release at the kink: ½ K_l (d − d_lock)² with d_lock = d_min and e(25) = −0.13, exact
    # to the rounding of d_lock (2·1e-15/0.03 relative)
    assert prob.lock_diss == pytest.approx(0.5 * 1.0 * 0.03**2, rel=1e-12)
    assert ref_lock == pytest.approx(prob.lock_diss, rel=1e-12)

    # energy balance W = stored + D_v + D_b + D_f + D_lock: measured 3e-9 of W
    # (~30 RTOL, the quadratures accumulate the local errors of ~400 steps).
    W, K, U, Dv, Db, Df, Dl = prob.energies(T[-1], Y[-1])
    assert abs(W - (K + U + Dv + Db + Df + Dl)) < 1e3 * RTOL * W


def test_mass_into_lock_and_release():
    """Free particle compressing its element into lock (stick → lock), the lock
    oscillation with stiffness K_e + K_l, release once the particle moves back
    out at ẋ = h (an IDA root, slot 0 in lock: ė − h), and the stick oscillation
    afterwards. The release happens below d_min, and the released element does
    not lock again while its particles separate (slot 2 = max(d − d_min, ė + h) > 0).

    F_cr is large so the element never slips. Closed forms: damped free
    vibration in each phase; the lock time by bracketing the closed-form x(t)
    (brentq to 1e-15), the release time by bracketing the closed-form ẋ(t) − h
    just after the turning point (first_velocity_zero), the end time in closed
    form (first_velocity_zero).
    """
    m, K_e, C_e, K_l = 1.0, 1 / 3, 0.02, 1.0
    p = ElementParams.from_rest_lengths(d0=[D0], K_e=K_e, C_e=C_e, C_f=0.1, F_cr=1.0, K_l=K_l, lock="spring")
    v0 = -0.2
    dd = D0 - DMIN
    # phase 1: stick, from x = 0, v = v0
    s_min = first_velocity_zero(0.0, v0, m, K_e, C_e)
    assert damped(0.0, v0, s_min, m, K_e, C_e)[0] < -dd  # it does reach the lock distance
    t_lock = brentq(lambda s: damped(0.0, v0, s, m, K_e, C_e)[0] + dd, 0.0, s_min, xtol=1e-15)
    v_lock = damped(0.0, v0, t_lock, m, K_e, C_e)[1]
    # phase 2: lock, stiffness K_e + K_l about x_eq = −K_l Δd / (K_e + K_l) (the spring is anchored
    # at the lock length d_min); released where ẋ rises through h, a little after the turning point
    K2 = K_e + K_l
    x_eq = -K_l * dd / K2
    s_turn = first_velocity_zero(-dd - x_eq, v_lock, m, K2, C_e)
    quarter = 0.5 * np.pi / np.sqrt(K2 / m)
    s_rel = brentq(lambda s: damped(-dd - x_eq, v_lock, s, m, K2, C_e)[1] - H, s_turn, s_turn + quarter,
                   xtol=1e-15)
    t_rel = t_lock + s_rel
    x_rel, v_rel = damped(-dd - x_eq, v_lock, s_rel, m, K2, C_e)
    x_rel += x_eq
    assert x_rel < -dd and v_rel == pytest.approx(H, rel=1e-6)   # released below d_min, separating
    E_rel = 0.5 * K_l * (x_rel + dd) ** 2
    # phase 3: stick from x_rel with ẋ = h, observed to the next extension maximum
    s3 = first_velocity_zero(x_rel, v_rel, m, K_e, C_e)
    t_end = t_rel + s3
    x_end = damped(x_rel, v_rel, s3, m, K_e, C_e)[0]

    prob = OneElement(p, D0, "mass", force=[(0.0, lambda t: 0.0)], v0=v0)
    T, Y, S = run(prob, t_end, [t_end])
    assert [(x.kind, x.slot, x.old, x.new) for x in prob.log] == [("root", 2, STICK, LOCK),
                                                                  ("root", 0, LOCK, STICK)]
    # d_lock: the lock length (the root d = d_min; measured 0 to rounding), then the release length
    assert abs(prob.log[0].d_lock - DMIN) < 1e-14
    assert abs(prob.log[1].d_lock - (D0 + prob.log[1].y[0])) < 1e-15
    # root times: measured 3.1e-11 and 1.1e-10 (rtol 1e-10 on x ~ 0.1, and
    # the release root sits where v is flat in x); 1e-9 leaves a factor ~10. The release
    # at ẋ = h comes 4.6e-8 after the turning point, so the bound tells the two rules apart.
    assert s_rel - s_turn > 40 * 1e-9
    assert abs(prob.log[0].t - t_lock) < 1e-9
    assert abs(prob.log[1].t - t_rel) < 1e-9
    # released energy ½ K_l (d − d_lock)²: measured 1.9e-9 relative. It is quadratic in
    # x_rel + Δd ≈ 0.14, whose ~1e-10 error doubles in relative terms; bound 2e-8.
    assert prob.log[1].dissipated == pytest.approx(E_rel, rel=2e-8)
    # state after phase 3: x at the extension maximum, measured 5.1e-11 (x) and
    # 4.3e-11 (v); bound 1e-9
    assert abs(Y[-1, 0] - x_end) < 1e-9
    assert abs(Y[-1, 1]) < 1e-9
    # energy balance: initial kinetic = kinetic + stored + viscous + lock release;
    # measured 1.2e-9 relative (~10 RTOL); 1e3 RTOL bound.
    W, K, U, Dv, Db, Df, Dl = prob.energies(T[-1], Y[-1])
    E0 = 0.5 * m * v0**2
    assert Db == 0 and Df == 0
    assert abs(E0 - (K + U + Dv + Dl)) < 1e3 * RTOL * E0


def forced_cycle(linear, rtol=RTOL):
    p = ElementParams.from_rest_lengths(d0=[D0], K_e=1 / 3, C_e=0.02, C_f=0.1, F_cr=0.01, K_l=1.0,
                                        linear=linear, lock="spring")
    F0, Om = 0.03, 0.5
    Tp = 2 * np.pi / Om
    prob = OneElement(p, D0, "mass", force=[(0.0, lambda t: -F0 * np.sin(Om * t)), (Tp, lambda t: 0.0)],
                      rtol=rtol, atol=rtol * 1e-3)
    T, Y, S = run(prob, 40.0, np.linspace(0, 40, 81))
    return prob, T, Y, S


def test_energy_balance_forced_cycle():
    """A one-period sine force (compression first, single-sinus like the
    paper's load) then free decay: stick → slip(−) → lock → (release straight
    into) slip(−) → stick → slip(+) → stick. The input work equals kinetic +
    stored + viscous + Bingham + friction + lock-release energy.
    """
    prob, T, Y, S = forced_cycle(False)
    trans = [(x.old, x.new) for x in prob.log]
    assert trans == [(0, 1), (1, 2), (2, 1), (1, 0), (0, 1), (1, 0)]
    assert all(x.kind == "root" for x in prob.log)
    # the lock begins at d = d_min (its spring anchored there) and is released at ẋ = h below d_min;
    # the released element does not lock again while it separates. The release dissipates
    # ½ K_l (d − d_lock)² with the anchor, and d_lock moves to the release length.
    lock_in, release = prob.log[1], prob.log[2]
    assert abs(lock_in.d_lock - DMIN) < 1e-14
    assert release.y[1] == pytest.approx(H, rel=1e-6) and D0 + release.y[0] < DMIN
    assert release.dissipated == pytest.approx(0.5 * 1.0 * (D0 + release.y[0] - lock_in.d_lock) ** 2, rel=1e-14)
    assert release.d_lock == D0 + release.y[0]
    W, K, U, Dv, Db, Df, Dl = prob.energies(T[-1], Y[-1])
    assert min(Dv, Db, Df, Dl) > 0
    # measured |imbalance| 2.2e-9·W at rtol 1e-10 (the quadratures accumulate
    # local errors over many steps and 6 restarts; 6.7e-8, 7.4e-8, 1.5e-8,
    # 2.2e-9, 5.9e-10 at rtol 1e-7 … 1e-11); bound 1e3 RTOL·W.
    err = abs(W - (K + U + Dv + Db + Df + Dl))
    assert err < 1e3 * RTOL * W
    # and it is an integration error: rtol 1e-7 gives a 30x larger imbalance
    prob2, T2, Y2, _ = forced_cycle(False, rtol=1e-7)
    W2, *rest = prob2.energies(T2[-1], Y2[-1])
    assert abs(W2 - sum(rest)) > 10 * err


def test_linear_element_never_switches():
    """The same load on a linear (Γ) element: no roots at all, ε_B stays 0, and
    the motion is the linear damped oscillator (free decay checked against
    the closed form after the force ends)."""
    prob, T, Y, S = forced_cycle(True)
    assert prob.log == []
    assert np.all(S == STICK) and np.all(Y[:, 2] == 0.0)
    # free decay after the pulse from the state at t = 4π
    Tp = 4 * np.pi
    i0 = np.argmin(np.abs(T - Tp))
    assert abs(T[i0] - Tp) < 1e-12
    x, v = damped(Y[i0, 0], Y[i0, 1], T[i0:] - Tp, 1.0, 1 / 3, 0.02)
    # measured 6.3e-9 for |x| <= 0.26 (2.4e-8 relative): without events IDA
    # takes long steps and the phase error accumulates over ~2.5 periods.
    # 5e-8 (about 2e-7 relative, 2000 RTOL over the run) leaves a factor 8.
    assert np.max(np.abs(Y[i0:, 0] - x)) < 5e-8
    # large free vibration also stays root-free, although it passes d < d_min
    p = ElementParams.from_rest_lengths(d0=[D0], K_e=1 / 3, C_e=0.02, C_f=0.1, F_cr=0.01, K_l=1.0,
                                        linear=True, lock="spring")
    prob = OneElement(p, D0, "mass", force=[(0.0, lambda t: 0.0)], v0=-0.5)
    T, Y, S = run(prob, 20.0, np.linspace(0, 20, 41))
    assert prob.log == [] and Y[:, 0].min() < DMIN - D0
    x, v = damped(0.0, -0.5, T, 1.0, 1 / 3, 0.02)
    # measured 1.8e-9 for |x| <= 0.84 (same phase-error argument as above)
    assert np.max(np.abs(Y[:, 0] - x)) < 2e-8


# ----------------------------------------------------------------------------- pure functions


def mixed_params(n=6, seed=0, lock="spring"):
    rng = np.random.default_rng(seed)
    return ElementParams.from_rest_lengths(
        d0=rng.uniform(0.9, 1.1, n), K_e=rng.uniform(0.1, 0.5, n), C_e=rng.uniform(0.0, 0.05, n),
        C_f=rng.uniform(0.01, 0.3, n), F_cr=rng.uniform(0.005, 0.02, n), K_l=rng.uniform(0.5, 2.0, n),
        lock=lock)


def one(lock, **kw):
    """One element with d0 = 1, d_min = 0.9 and the given lock rule."""
    pars = dict(K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0)
    pars.update(kw)
    return ElementParams.from_rest_lengths(d0=[1.0], lock=lock, **pars)


def cascade(state, sigma, e, edot, epsB, d, p, h=H, d_lock=None, lam=0.0, max_rounds=10):
    """The due cascade (the replacement of rh.settle): event_values → due_rootinfo → apply_roots,
    repeated until nothing is due. Returns (state, sigma, d_lock, [SwitchResult per round])."""
    n = p.n
    state = np.array(np.broadcast_to(state, (n,)), np.int8)
    sigma = np.array(np.broadcast_to(sigma, (n,)), np.int8)
    d_lock = p.d_min.copy() if d_lock is None else np.array(np.broadcast_to(d_lock, (n,)), float)
    rounds = []
    for _ in range(max_rounds):
        g = rh.event_values(state, sigma, e, edot, epsB, d, p, h, d_lock=d_lock, lam=lam)
        due = rh.due_rootinfo(g)
        if not due.any():
            return state, sigma, d_lock, rounds
        sw = rh.apply_roots(state, sigma, due, e, edot, epsB, d, p, h, d_lock=d_lock)
        state, sigma, d_lock = sw.state, sw.sigma, sw.d_lock
        rounds.append(sw)
    raise AssertionError(f"the cascade did not settle in {max_rounds} rounds")


def test_state_codes_and_directions():
    assert (STICK, SLIP, LOCK) == (0, 1, 2)
    assert all(np.asarray(c).dtype == np.int8 for c in (STICK, SLIP, LOCK))
    assert rh.FLAG_VALUES.dtype == np.int8 and rh.FLAG_VALUES.tolist() == [0, 1, 2]
    assert rh.FLAG_MEANINGS == "stick slip lock" == " ".join(rh.STATE_NAMES)
    assert rh.EVENT_DIRECTIONS.tolist() == [1, -1, -1]
    assert rh.event_directions(3).tolist() == [1, -1, -1] * 3
    assert rh.LOCK_RULES == ("rigid", "spring")


def test_params_validation():
    p = ElementParams(K_e=[1.0, 2.0], C_e=0.1, C_f=0.0, F_cr=0.01, K_l=1.0, d_min=0.9)
    assert p.n == 2 and p.C_f.shape == (2,) and not p.linear.any()
    assert not p.K_e.flags.writeable
    assert p.lock == "rigid" and p.rigid                  # the default lock rule
    np.testing.assert_allclose(p.inv_c, [10.0, 10.0])
    q = p.subset([1])
    assert q.n == 1 and q.K_e[0] == 2.0 and q.lock == "rigid"
    s = ElementParams.from_rest_lengths(d0=[1.0, 1.2], K_e=1, C_e=0.1, C_f=0.1, F_cr=0.01, K_l=1, lock="spring")
    assert s.lock == "spring" and not s.rigid and s.subset([1]).lock == "spring"
    np.testing.assert_allclose(s.d_min, [0.9, 1.08])
    with pytest.raises(ValueError, match="lock must be one of"):
        ElementParams(K_e=1.0, C_e=0.1, C_f=0.1, F_cr=0.01, K_l=1.0, d_min=0.9, lock="soft")
    with pytest.raises(ValueError, match="length"):
        ElementParams(K_e=[1.0, 2.0], C_e=[0.1, 0.1, 0.1], C_f=0.1, F_cr=0.01, K_l=1.0, d_min=0.9)
    with pytest.raises(ValueError, match="K_e must be > 0"):
        ElementParams(K_e=[1.0, -1.0], C_e=0.1, C_f=0.1, F_cr=0.01, K_l=1.0, d_min=0.9)
    with pytest.raises(ValueError, match="F_cr"):
        ElementParams(K_e=1.0, C_e=0.1, C_f=0.1, F_cr=0.0, K_l=1.0, d_min=0.9)
    with pytest.raises(ValueError, match="C_e \\+ C_f"):
        ElementParams(K_e=1.0, C_e=0.0, C_f=0.0, F_cr=0.01, K_l=1.0, d_min=0.9)
    with pytest.raises(ValueError, match="finite"):
        ElementParams(K_e=1.0, C_e=np.nan, C_f=0.1, F_cr=0.01, K_l=1.0, d_min=0.9)
    with pytest.raises(ValueError, match="d_min_ratio"):
        ElementParams.from_rest_lengths(d0=1.0, K_e=1, C_e=0.1, C_f=0.1, F_cr=0.01, K_l=1, d_min_ratio=1.2)
    # linear elements: friction parameters are not used and not checked
    lin = ElementParams(K_e=1.0, C_e=0.0, C_f=np.nan, F_cr=0.0, K_l=-1.0, d_min=0.0, linear=True)
    assert lin.inv_c[0] == 0.0


def test_modes_initial_and_copy():
    p = mixed_params(4)
    m = rh.Modes.initial(p)
    assert m.state.dtype == np.int8 and m.sigma.dtype == np.int8
    assert m.state.tolist() == [STICK] * 4 and m.sigma.tolist() == [0] * 4
    np.testing.assert_array_equal(m.d_lock, p.d_min)          # before any lock, d_lock = d_min
    assert m.d_lock.flags.writeable and not np.shares_memory(m.d_lock, p.d_min)
    c = m.copy()
    c.state[0], c.sigma[0], c.d_lock[0] = LOCK, 1, 0.5
    assert m.state[0] == STICK and m.sigma[0] == 0 and m.d_lock[0] == p.d_min[0]


def test_force_and_residual_match_box_III():
    p = mixed_params()
    n = p.n
    rng = np.random.default_rng(1)
    e, ed, eB = rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), rng.normal(0, 0.02, n)
    d = 1.0 + e
    Ftr = p.K_e * (e - eB) + p.C_e * ed
    # stick (Eq. 39): residual ε̇_B, force F_tr
    st = np.zeros(n, np.int8)
    np.testing.assert_array_equal(rh.epsB_residual(st, 0, e, ed, eB, 0.3, p), 0.3)
    np.testing.assert_allclose(rh.element_force(st, 0, e, ed, eB, 0.0, d, p), Ftr, rtol=1e-15)
    # slip (Eq. 42): (C_e+C_f) r = −[C_e(ė−ε̇_B) + K_e(e−ε_B) − C_f ε̇_B − F_cr σ]
    st[:] = SLIP
    sg = np.where(rng.random(n) < 0.5, 1, -1)
    eBd = rng.normal(0, 0.05, n)
    r = rh.epsB_residual(st, sg, e, ed, eB, eBd, p)
    eq42 = p.C_e * (ed - eBd) + p.K_e * (e - eB) - p.C_f * eBd - p.F_cr * sg
    np.testing.assert_allclose((p.C_e + p.C_f) * r, -eq42, rtol=1e-12, atol=1e-17)
    # on the slip solution the force is both F_KV and the Bingham force (Eq. 40)
    eBd0 = (Ftr - sg * p.F_cr) / (p.C_e + p.C_f)
    assert np.max(np.abs(rh.epsB_residual(st, sg, e, ed, eB, eBd0, p))) < 1e-15
    F = rh.element_force(st, sg, e, ed, eB, eBd0, d, p)
    np.testing.assert_allclose(F, p.K_e * (e - eB) + p.C_e * (ed - eBd0), rtol=1e-14)
    np.testing.assert_allclose(F, p.C_f * eBd0 + p.F_cr * sg, rtol=1e-12)
    # spring lock (Eq. 41): F_tr + K_l (e + Δd), Δd = d0 − d_min, when anchored at d_min (d_lock None)
    st[:] = LOCK
    d0 = p.d_min / rh.DEFAULT_D_MIN_RATIO
    d = d0 + e
    np.testing.assert_allclose(rh.element_force(st, 0, e, ed, eB, 0.0, d, p),
                               Ftr + p.K_l * (e + (d0 - p.d_min)), rtol=1e-13)
    np.testing.assert_array_equal(rh.epsB_residual(st, 0, e, ed, eB, -0.2, p), -0.2)
    # anchored at d_lock: F_tr + K_l (d − d_lock); λ plays no part in the spring rule
    d_lock = p.d_min - rng.uniform(0, 0.05, n)
    F = rh.element_force(st, 0, e, ed, eB, 0.0, d, p, d_lock=d_lock, lam=rng.normal(0, 1, n))
    np.testing.assert_allclose(F, Ftr + p.K_l * (d - d_lock), rtol=1e-13)
    np.testing.assert_allclose(rh.lock_force(st, d, p, d_lock), p.K_l * (d - d_lock), rtol=1e-15)
    # outside lock, neither d_lock nor λ enters the force
    for s in (STICK, SLIP):
        stt = np.full(n, s, np.int8)
        np.testing.assert_array_equal(rh.element_force(stt, sg, e, ed, eB, eBd, d, p, d_lock=d_lock, lam=0.7),
                                      rh.element_force(stt, sg, e, ed, eB, eBd, d, p))
        np.testing.assert_array_equal(rh.lock_force(stt, d, p, d_lock, 0.7), 0.0)


def test_rigid_lock_force_is_the_contact_force():
    p = mixed_params(lock="rigid")
    n = p.n
    rng = np.random.default_rng(11)
    e, ed, eB, d = rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), rng.normal(0, 0.02, n), rng.uniform(0.8, 1, n)
    lam = -rng.uniform(0, 0.1, n)
    Ftr = rh.trial_force(e, ed, eB, p)
    st = np.full(n, LOCK, np.int8)
    # lock: F = F_tr + λ; neither d nor d_lock nor K_l enters (the rigid lock has no spring)
    np.testing.assert_allclose(rh.element_force(st, 0, e, ed, eB, 0.0, d, p, d_lock=d - 0.01, lam=lam),
                               Ftr + lam, rtol=1e-15)
    np.testing.assert_array_equal(rh.lock_force(st, d, p, d_lock=0.3, lam=lam), lam)
    np.testing.assert_array_equal(rh.lock_force(st, d + 0.1, p, lam=lam), lam)
    # outside lock λ is ignored
    np.testing.assert_array_equal(rh.lock_force(np.zeros(n, np.int8), d, p, lam=lam), 0.0)
    np.testing.assert_array_equal(rh.element_force(np.zeros(n, np.int8), 0, e, ed, eB, 0.0, d, p, lam=lam), Ftr)


@pytest.mark.parametrize("lock", rh.LOCK_RULES)
@pytest.mark.parametrize("state", [STICK, SLIP, LOCK])
def test_partials_by_complex_step(state, lock):
    """Jacobian partials against complex-step derivatives (exact to rounding,
    so the bound is 1e-14 relative); ∂F/∂λ against the exact difference of an
    affine function (λ is cast to float by lock_force, so no complex step)."""
    p = mixed_params(lock=lock)
    n = p.n
    rng = np.random.default_rng(2)
    base = dict(e=rng.normal(0, 0.05, n), edot=rng.normal(0, 0.05, n), epsB=rng.normal(0, 0.02, n),
                epsBdot=rng.normal(0, 0.05, n), d=1.0 + rng.normal(0, 0.05, n))
    d_lock = p.d_min - rng.uniform(0, 0.05, n)
    lam = rng.normal(0, 0.05, n)
    st = np.full(n, state, np.int8)
    sg = np.where(rng.random(n) < 0.5, 1, -1) if state == SLIP else np.zeros(n)
    fp = rh.force_partials(st, p)
    rp = rh.residual_partials(st, p)
    hstep = 1e-30
    for var, dF, dr in [("e", fp.dF_de, rp.dr_de), ("edot", fp.dF_dedot, rp.dr_dedot),
                        ("epsB", fp.dF_depsB, rp.dr_depsB), ("epsBdot", fp.dF_depsBdot, rp.dr_depsBdot),
                        ("d", fp.dF_dd, None)]:
        args = {k: v.astype(complex) for k, v in base.items()}
        args[var] = args[var] + 1j * hstep
        F = rh.element_force(st, sg, args["e"], args["edot"], args["epsB"], args["epsBdot"], args["d"], p,
                             d_lock=d_lock, lam=lam)
        np.testing.assert_allclose(F.imag / hstep, dF, rtol=1e-14, atol=0, err_msg=var)
        if dr is not None:
            r = rh.epsB_residual(st, sg, args["e"], args["edot"], args["epsB"], args["epsBdot"], p)
            np.testing.assert_allclose(r.imag / hstep, dr, rtol=1e-14, atol=0, err_msg=var)
    Fp, Fm = (rh.element_force(st, sg, *base.values(), p, d_lock=d_lock, lam=lam + s) for s in (1.0, -1.0))
    np.testing.assert_allclose((Fp - Fm) / 2, fp.dF_dlam, rtol=0, atol=1e-15)
    # the lock enters through K_l (spring) or λ (rigid), never both
    locked = state == LOCK
    np.testing.assert_array_equal(fp.dF_dd, p.K_l if locked and lock == "spring" else 0.0)
    np.testing.assert_array_equal(fp.dF_dlam, 1.0 if locked and lock == "rigid" else 0.0)


@pytest.mark.parametrize("lock", rh.LOCK_RULES)
@pytest.mark.parametrize("state", [STICK, SLIP, LOCK])
def test_power_identity(state, lock):
    """F ė = dU/dt + viscous + Bingham + friction power (+ λ ė for the rigid lock,
    whose contact force is not stored energy) on the solution manifold (ε̇_B from
    residual = 0), with dU/dt by complex step along (ė, ε̇_B, ḋ = ė). Pure algebra,
    so the bound is rounding (1e-13 relative to F ė)."""
    p = mixed_params(lock=lock)
    n = p.n
    rng = np.random.default_rng(3)
    e, ed, eB = rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), rng.normal(0, 0.02, n)
    d = p.d_min / rh.DEFAULT_D_MIN_RATIO + e
    d_lock = p.d_min - rng.uniform(0, 0.05, n)
    lam = -rng.uniform(0, 0.05, n)
    st = np.full(n, state, np.int8)
    Ftr = rh.trial_force(e, ed, eB, p)
    if state == SLIP:
        sg = np.sign(Ftr).astype(np.int8)
        eBd = (Ftr - sg * p.F_cr) / (p.C_e + p.C_f)
        # make it a genuine slip: σ ε̇_B > 0 needs |F_tr| > F_cr; drop the others
        ok = np.abs(Ftr) > p.F_cr
        eBd = np.where(ok, eBd, 0.0)
        st = np.where(ok, SLIP, STICK).astype(np.int8)
    else:
        sg = np.zeros(n, np.int8)
        eBd = np.zeros(n)
    F = rh.element_force(st, sg, e, ed, eB, eBd, d, p, d_lock=d_lock, lam=lam)
    hs = 1e-30
    U = rh.stored_energy(st, e + 1j * hs * ed, eB + 1j * hs * eBd, d + 1j * hs * ed, p, d_lock=d_lock)
    dUdt = U.imag / hs
    P = rh.dissipation_power(st, ed, eBd, p)
    assert np.all(P.viscous >= 0) and np.all(P.bingham >= 0) and np.all(P.friction >= 0)
    contact = rh.lock_force(st, d, p, d_lock, lam) * ed if lock == "rigid" else 0.0
    np.testing.assert_allclose(dUdt + P.total + contact, F * ed, rtol=1e-12,
                               atol=1e-13 * np.max(np.abs(F * ed)))
    if state == LOCK and lock == "spring":
        assert np.all(rh.stored_energy(st, e, eB, d, p, d_lock) >= 0.5 * p.K_l * (d - d_lock) ** 2)
    if state == LOCK and lock == "rigid":
        assert np.all(contact != 0.0)                 # the λ ė term is exercised (ė ≠ 0 off the constraint)
    if lock == "rigid":   # no lock term at all
        np.testing.assert_array_equal(rh.stored_energy(st, e, eB, d, p, d_lock), 0.5 * p.K_e * (e - eB) ** 2)


def test_event_values_sign_conventions():
    """The spring lock's event table (the friction slots are the same for both rules)."""
    p = one("spring")
    Fcr, h = 0.01, 1e-6

    def g(state, sigma, e, edot=0.0, epsB=0.0, d=None, d_lock=None):
        return rh.event_values(state, sigma, e, edot, epsB, 1.0 + e if d is None else d, p, h, d_lock=d_lock)[0]

    # stick, |F_tr| < F_cr: slot 0 below, slot 1 above zero, slot 2 = max(d − d_min, ė + h) = 0.1 > 0
    g0 = g(STICK, 0, 0.0)
    assert g0[0] == pytest.approx(-Fcr * (1 + h)) and g0[1] == pytest.approx(Fcr * (1 + h))
    assert g0[2] == pytest.approx(0.1)
    # slot 0 rises (direction +1) through 0 exactly at F_tr = F_cr(1+h)
    e_up = Fcr * (1 + h) / (1 / 3)
    assert abs(g(STICK, 0, e_up)[0]) < 1e-17 and g(STICK, 0, 1.01 * e_up)[0] > 0
    # slot 1 falls (direction −1) through 0 at F_tr = −F_cr(1+h)
    assert abs(g(STICK, 0, -e_up)[1]) < 1e-17 and g(STICK, 0, -1.01 * e_up)[1] < 0
    # slot 2 falls through 0 as d → d_min while approaching faster than h
    assert g(STICK, 0, -0.05, edot=-0.01)[2] == pytest.approx(0.05)
    assert g(STICK, 0, -0.11, edot=-0.01)[2] == pytest.approx(-0.01 + h) and g(STICK, 0, -0.11, edot=-0.01)[2] < 0
    # ... but below d_min it is ė + h: at rest a distance h from its root, positive while separating,
    # and it only falls through 0 when the particles approach again (ė < −h); |ė| < h never locks
    assert g(STICK, 0, -0.11)[2] == h
    assert g(STICK, 0, -0.11, edot=0.02)[2] == pytest.approx(0.02 + h)
    assert g(STICK, 0, -0.1, edot=-0.5 * h)[2] == pytest.approx(0.5 * h)
    assert g(STICK, 0, -0.11, edot=-h)[2] == 0.0
    # the spring's entry uses d_min, not d_lock (d_lock is the anchor of the spring only)
    np.testing.assert_array_equal(g(STICK, 0, -0.05, edot=-0.01, d_lock=0.97), g(STICK, 0, -0.05, edot=-0.01))
    # slip σ = +1 with F_tr > F_cr: slot 0 = F_cr − F_tr < 0, rises as F_tr falls back
    gs = g(SLIP, 1, 2 * e_up)
    assert gs[0] < 0 and gs[1] == 1.0 and gs[2] == pytest.approx(2 * e_up + 0.1)
    assert g(SLIP, 1, 0.9 * e_up / (1 + h))[0] > 0
    # slip σ = −1 mirrored; its lock entry follows the same rule as in stick
    assert g(SLIP, -1, -2 * e_up)[0] < 0 and g(SLIP, -1, -0.9 * e_up)[0] > 0
    assert g(SLIP, -1, -0.11, edot=0.01)[2] > 0 and g(SLIP, -1, -0.11, edot=-0.01)[2] < 0
    # lock: slot 0 = ė − h (rises through 0 once the particles separate at rate h), 1 and 2 held
    np.testing.assert_array_equal(g(LOCK, 0, -0.12, edot=-0.05), [-0.05 - h, 1.0, 1.0])
    assert g(LOCK, 0, -0.12, edot=h)[0] == 0.0 and g(LOCK, 0, -0.12, edot=2 * h)[0] > 0
    # linear elements: all slots held, whatever the state, load and lock rule
    for lock in rh.LOCK_RULES:
        pl = ElementParams.from_rest_lengths(d0=[1.0], K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0,
                                             linear=True, lock=lock)
        for st in (STICK, SLIP, LOCK):
            # held on the non-firing side of each slot: −1 for the rising slot 0, +1 for the falling ones
            np.testing.assert_array_equal(rh.event_values(st, 1, -0.5, -1.0, 0.0, 0.5, pl, lam=5.0),
                                          [[-1.0, 1.0, 1.0]])
    # flat layout for IDA: events[3k + slot]
    pm = mixed_params(4)
    gv = rh.event_values(np.array([0, 1, 2, 0], np.int8), [0, 1, 0, 0], 0.01, 0.0, 0.0, 1.0, pm)
    assert gv.shape == (4, 3) and gv.ravel()[3 * 2 + 1] == 1.0  # element 2 (lock), slot 1


def test_rigid_lock_event_functions():
    """Rigid lock: release slot 0 = λ − h F_cr (fires when the contact force rises above h F_cr, i.e.
    turns tensile); entry slot 2 = d − d_lock (1 − h), whatever ė."""
    p = one("rigid")
    Fcr, h, dmin = 0.01, 1e-6, 0.9

    def g(state, sigma, d, edot=0.0, lam=0.0, d_lock=None, epsB=0.0):
        return rh.event_values(state, sigma, d - 1.0, edot, epsB, d, p, h, d_lock=d_lock, lam=lam)[0]

    # lock: release at λ = h F_cr, rising; compressive contact (λ < 0) is far from it; ė plays no part
    assert g(LOCK, 0, 0.9, lam=-0.02)[0] == pytest.approx(-0.02 - h * Fcr)
    assert g(LOCK, 0, 0.9, lam=0.0)[0] == pytest.approx(-h * Fcr) and g(LOCK, 0, 0.9, lam=0.0)[0] < 0
    assert g(LOCK, 0, 0.9, lam=h * Fcr)[0] == 0.0
    assert g(LOCK, 0, 0.9, lam=2 * h * Fcr)[0] > 0
    np.testing.assert_array_equal(g(LOCK, 0, 0.9, edot=0.3, lam=-0.02), g(LOCK, 0, 0.9, edot=-0.3, lam=-0.02))
    np.testing.assert_array_equal(g(LOCK, 0, 0.9, lam=-0.02)[1:], [1.0, 1.0])
    # stick and slip: entry at d = d_lock (1 − h), d_min before any lock; ė plays no part
    for st, sg in ((STICK, 0), (SLIP, -1)):
        assert g(st, sg, dmin * (1 - h))[2] == 0.0
        assert g(st, sg, dmin)[2] == pytest.approx(h * dmin)      # at d_min: h d_min before its root
        assert g(st, sg, 0.95, edot=-0.1)[2] == pytest.approx(0.95 - dmin * (1 - h))
        assert g(st, sg, 0.89, edot=+0.1)[2] < 0
        assert g(st, sg, 0.85 * (1 - h), d_lock=0.85)[2] == 0.0
        assert g(st, sg, 0.86, d_lock=0.85)[2] == pytest.approx(0.86 - 0.85 * (1 - h))
    # λ only enters in lock
    np.testing.assert_array_equal(g(STICK, 0, 0.95, lam=3.0), g(STICK, 0, 0.95))
    # the friction slots are those of the spring rule
    ps = one("spring")
    for st, sg in ((STICK, 0), (SLIP, 1), (SLIP, -1)):
        for e in (-0.05, 0.0, 0.02, 0.04):
            np.testing.assert_array_equal(rh.event_values(st, sg, e, 0.01, 0.0, 1 + e, p, h)[0, :2],
                                          rh.event_values(st, sg, e, 0.01, 0.0, 1 + e, ps, h)[0, :2])
    # fired by the cascade: entry sets d_lock to the current d and dissipates nothing; the locked
    # element is not due (λ = 0 until the DAE computes it); release at λ > h F_cr, again without
    # dissipation, moves d_lock to the release length, where entry is h d away from its root
    q = one("rigid", F_cr=1.0)      # no slip at these elongations
    d = 0.89
    st, sg, dl, rounds = cascade(STICK, 0, d - 1.0, 0.05, 0.0, d, q, h)
    assert st.tolist() == [LOCK] and dl.tolist() == [d] and [r.slot.tolist() for r in rounds] == [[2]]
    assert rounds[0].dissipated.tolist() == [0.0]
    for lam in (-0.5, 0.0, h):      # compressive or below h F_cr: stays locked
        assert cascade(LOCK, 0, d - 1.0, 0.0, 0.0, d, q, h, d_lock=d, lam=lam)[0].tolist() == [LOCK]
    st, sg, dl, rounds = cascade(LOCK, 0, 0.8905 - 1.0, 0.0, 0.0, 0.8905, q, h, d_lock=d, lam=2 * h)
    assert st.tolist() == [STICK] and dl.tolist() == [0.8905] and rounds[0].dissipated.tolist() == [0.0]
    assert rh.event_values(st, sg, 0.8905 - 1.0, 0.0, 0.0, 0.8905, q, h, d_lock=dl)[0, 2] == \
        pytest.approx(h * 0.8905)


@pytest.mark.parametrize("state,sigma,slot,new_state,new_sigma", [
    (STICK, 0, 0, SLIP, 1),
    (STICK, 0, 1, SLIP, -1),
    (STICK, 0, 2, LOCK, 0),
    (SLIP, 1, 0, STICK, 0),
    (SLIP, -1, 0, STICK, 0),
    (SLIP, 1, 2, LOCK, 0),
    (LOCK, 0, 0, STICK, 0),
])
@pytest.mark.parametrize("lock", rh.LOCK_RULES)
def test_transition_table(state, sigma, slot, new_state, new_sigma, lock):
    p = one(lock)
    # a small elongation so that a lock release stays in stick
    st, sg = rh.transition([state], [sigma], [slot], [-0.001], [0.0], [0.0], p)
    assert (st[0], sg[0]) == (new_state, new_sigma)
    assert st.dtype == np.int8 and sg.dtype == np.int8


def test_transition_release_goes_on_to_slip_and_index_form():
    p = mixed_params(5)
    # elements 1 and 3 released: 1 compressed hard (|F_tr| > F_cr → slip −), 3 barely
    idx = np.array([1, 3])
    e = np.array([-0.2, -1e-4])
    st, sg = rh.transition([LOCK, LOCK], [0, 0], [0, 0], e, [0.0, 0.0], [0.0, 0.0], p, index=idx)
    assert st.tolist() == [SLIP, STICK] and sg.tolist() == [-1, 0]


def test_release_threshold_is_that_of_the_stick_event():
    """A released lock goes straight on to slip only above |F_tr| = F_cr (1 + h), the threshold of the
    stick event itself (no longer F_cr (1 + h/2)), so a released element left in stick is not due."""
    h, Ke, Fcr = 1e-6, 1.0, 0.01
    p = one("spring", K_e=Ke, C_e=0.0, F_cr=Fcr)
    for sign in (1, -1):
        for factor, expect in ((1 + 0.75 * h, STICK), (1 + 1.25 * h, SLIP)):
            e = sign * factor * Fcr / Ke
            st, sg = rh.transition([LOCK], [0], [0], [e], [0.0], [0.0], p, hysteresis=h)
            assert st[0] == expect and sg[0] == (sign if expect == SLIP else 0)
            g = rh.event_values(st, sg, e, 2 * h, 0.0, 1.0 + e, p, h)
            assert not rh.due_rootinfo(g).any()


@pytest.mark.parametrize("state,slot", [(SLIP, 1), (LOCK, 1), (LOCK, 2), (3, 0), (STICK, 3)])
def test_transition_impossible_raises(state, slot):
    p = one("spring")
    with pytest.raises(ValueError, match="impossible event"):
        rh.transition([state], [1], [slot], [0.0], [0.0], [0.0], p)


def test_transition_linear_element_raises():
    p = ElementParams.from_rest_lengths(d0=[1.0], K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0,
                                        linear=True)
    with pytest.raises(ValueError, match="linear"):
        rh.transition([STICK], [0], [0], [0.1], [0.0], [0.0], p)


def test_just_switched_element_is_off_its_roots():
    """After each transition, taken at its exact threshold, every slot that can
    fire next is at least ~h F_cr/2 (friction), h (spring lock, a rate) or h d
    (rigid lock, a length) on its non-firing side (PRACTICE: "Root found at and
    very near t")."""
    h = 1e-8
    Ke, Fcr = 1 / 3, 0.01
    p = one("spring", K_e=Ke, C_e=0.0, F_cr=Fcr)
    cases = [  # (state, sigma, slot, e) at the threshold of that slot
        (STICK, 0, 0, Fcr * (1 + h) / Ke),
        (STICK, 0, 1, -Fcr * (1 + h) / Ke),
        (SLIP, 1, 0, Fcr / Ke),
        (SLIP, -1, 0, -Fcr / Ke),
    ]
    for state, sigma, slot, e in cases:
        st, sg = rh.transition([state], [sigma], [slot], [e], [0.0], [0.0], p, hysteresis=h)
        g = rh.event_values(st, sg, e, 0.0, 0.0, 1.0 + e, p, h)[0]
        assert g[0] <= -0.4 * h * Fcr          # slot 0 fires rising: must start below
        assert g[1] >= 0.4 * h * Fcr           # slots 1 and 2 fire falling: must start above
        assert g[2] > 0
    # locks, each switched at its root: spring entry at d = d_min while approaching, release at ė = h
    # (below d_min here); rigid entry at d = d_min (1 − h), release at λ = h F_cr
    for rule, e_in, e_out, ed_out, lam_out in (("spring", -0.1, -0.12, h, 0.0),
                                               ("rigid", 0.9 * (1 - h) - 1, -0.12, 0.0, h * 1.0)):
        q = one(rule, K_e=Ke, C_e=0.0, F_cr=1.0)    # no slip at these elongations
        g = rh.event_values(STICK, 0, e_in, -0.05, 0.0, 1 + e_in, q, h)[0]
        assert abs(g[2]) < 1e-15
        sw = rh.apply_roots([STICK], [0], [0, 0, 1], e_in, -0.05, 0.0, 1 + e_in, q, h)
        assert sw.state[0] == LOCK and sw.d_lock[0] == 1 + e_in
        g = rh.event_values(sw.state, sw.sigma, e_in, -0.05, 0.0, 1 + e_in, q, h, d_lock=sw.d_lock, lam=0.0)[0]
        assert g[0] <= -h * (1 - 1e-9)                 # ė − h = −0.05 − h, or λ − h F_cr = −h (λ = 0)
        g = rh.event_values([LOCK], [0], e_out, ed_out, 0.0, 1 + e_out, q, h, d_lock=[1 + e_in], lam=lam_out)[0]
        assert g[0] == 0.0
        sw = rh.apply_roots([LOCK], [0], [1, 0, 0], e_out, ed_out, 0.0, 1 + e_out, q, h, d_lock=[1 + e_in])
        g = rh.event_values(sw.state, sw.sigma, e_out, ed_out, 0.0, 1 + e_out, q, h, d_lock=sw.d_lock)[0]
        assert sw.state[0] == STICK
        # slot 2: max(d − d_min, ė + h) = 2h (spring), d − d (1 − h) = h d (rigid); friction slots far
        assert g[2] >= (2 * h if rule == "spring" else h * (1 + e_out)) * (1 - 1e-9)
        assert g[0] < -0.5 and g[1] > 0.5


@pytest.mark.parametrize("lock", rh.LOCK_RULES)
def test_due_rootinfo_friction_cascade(lock):
    """The due cascade from stick and slip across the friction thresholds: a stick element is due on
    slot 0 (1) above F_tr = F_cr (1 + h) (below −F_cr (1 + h)); a slip element is due on slot 0 once
    σ F_tr < F_cr, and goes on to slip the other way in a second round if −σ F_tr > F_cr (1 + h).
    After the cascade nothing is due."""
    h, Ke, Fcr = 1e-6, 1.0, 0.01
    p = one(lock, K_e=Ke, C_e=0.0, F_cr=Fcr)
    for F in Fcr * np.array([0.0, 0.5, 1 - 0.5 * h, 1.0, 1 + 0.5 * h, 1 + h, 1 + 2 * h, 3.0]):
        for Ftr in (F, -F):
            e = Ftr / Ke
            for state, sigma in ((STICK, 0), (SLIP, 1), (SLIP, -1)):
                st, sg, dl, rounds = cascade(state, sigma, e, 0.0, 0.0, 1.0 + e, p, h)
                if state == SLIP and sigma * Ftr >= Fcr:
                    exp = (SLIP, sigma)                      # still slipping: nothing due
                elif abs(Ftr) > Fcr * (1 + h):
                    exp = (SLIP, int(np.sign(Ftr)))
                else:
                    exp = (STICK, 0)
                assert (st[0], sg[0]) == exp, (Ftr / Fcr, state, sigma)
                # each round switches this element once: slip → stick → slip(−σ) takes two
                assert len(rounds) == (0 if (state, sigma) == exp else
                                       2 if state == SLIP and exp[0] == SLIP else 1)
                assert dl.tolist() == p.d_min.tolist()          # no lock switch: d_lock untouched
                g = rh.event_values(st, sg, e, 0.0, 0.0, 1.0 + e, p, h)
                assert not rh.due_rootinfo(g).any()


def test_due_rootinfo_layout_and_roots():
    # flat int layout of IDA's rootinfo, g · direction > 0 strictly: a slot exactly at its root is not due
    g = np.array([[1e-300, -1e-300, -1e-300], [-1e-300, 1e-300, 1e-300], [0.0, 0.0, 0.0], [0.0, -0.0, -0.0]])
    ri = rh.due_rootinfo(g)
    assert ri.dtype == np.int64 and ri.tolist() == [1, 1, 1] + [0, 0, 0] * 3
    assert rh.due_rootinfo(g.ravel()).tolist() == ri.tolist()
    h = 1e-8
    p = one("spring", K_e=1.0, C_e=0.0, F_cr=0.01)
    # a stick element with F_tr above F_cr (1 + h) is due on slot 0, and after apply_roots nothing is
    e = 0.012
    due = rh.due_rootinfo(rh.event_values(STICK, 0, e, 0.0, 0.0, 1 + e, p, h))
    assert due.tolist() == [1, 0, 0]
    sw = rh.apply_roots(STICK, 0, due, e, 0.0, 0.0, 1 + e, p, h)
    assert (sw.state[0], sw.sigma[0]) == (SLIP, 1) and sw.slot.tolist() == [0]
    assert not rh.due_rootinfo(rh.event_values(sw.state, sw.sigma, e, 0.0, 0.0, 1 + e, p, h)).any()
    # elements exactly at a root (g = 0 in floating point) are not due: stick at F_tr = F_cr (1 + h)
    # (K_e = 1, C_e = 0: F_tr = e exactly), slip at σ F_tr = F_cr, spring lock at ė = h
    thr = p.F_cr[0] * (1.0 + h)
    for state, sigma, e, edot, slot in ((STICK, 0, thr, 0.0, 0), (STICK, 0, -thr, 0.0, 1),
                                        (SLIP, 1, 0.01, 0.0, 0), (LOCK, 0, -0.15, h, 0)):
        g = rh.event_values(state, sigma, e, edot, 0.0, 1 + e, p, h)
        assert g[0, slot] == 0.0 and not rh.due_rootinfo(g).any()
    # rigid lock at its roots: release at λ = h F_cr, entry at d = d_lock (1 − h)
    q = one("rigid", K_e=1.0, C_e=0.0, F_cr=0.01)
    g = rh.event_values([LOCK, STICK], 0, [-0.1, 0.0], 0.0, 0.0, [0.9, 0.85 * (1.0 - h)], q.subset([0, 0]), h,
                        d_lock=[0.9, 0.85], lam=h * q.F_cr[0])
    assert g[0, 0] == 0.0 and g[1, 2] == 0.0 and not rh.due_rootinfo(g).any()


def test_due_cascade_rules():
    """What settle did, now as the due cascade (spring lock): a lock approaching stays; a lock
    separating faster than h releases (straight into slip when |F_tr| > F_cr (1 + h)), dissipating
    ½ K_l (d − d_lock)²; a stick element below d_min approaching faster than h locks (slot 2 wins over
    the slot 1 that is due at the same time) with d_lock = its d; a slip element with σ F_tr < F_cr
    sticks; a stick element with F_tr > F_cr (1 + h) slips. A released element below d_min that
    separates is not locked again in the second round."""
    p = ElementParams.from_rest_lengths(d0=[1.0] * 5, K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0,
                                        lock="spring")
    state = np.array([LOCK, LOCK, STICK, SLIP, STICK], np.int8)
    sigma = np.array([0, 0, 0, 1, 0], np.int8)
    e = np.array([-0.12, -0.2, -0.11, 0.0, 0.06])
    edot = np.array([-0.01, 0.01, -0.01, 0.0, 0.0])
    d = 1.0 + e
    g = rh.event_values(state, sigma, e, edot, 0.0, d, p)
    assert rh.due_rootinfo(g).reshape(5, 3).tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 1], [1, 0, 0], [1, 0, 0]]
    st, sg, dl, rounds = cascade(state, sigma, e, edot, 0.0, d, p)
    assert st.tolist() == [LOCK, SLIP, LOCK, STICK, SLIP]
    assert sg.tolist() == [0, -1, 0, 0, 1]
    assert len(rounds) == 1 and rounds[0].index.tolist() == [1, 2, 3, 4] and rounds[0].slot.tolist() == [0, 2, 0, 0]
    # released at d = 0.8 from its anchor d_min (d_lock None → d_min): ½ K_l 0.1²; nothing else dissipates
    np.testing.assert_allclose(rounds[0].dissipated, [0.5 * 0.1**2, 0, 0, 0], rtol=1e-14, atol=1e-18)
    # d_lock: unchanged for the lock that stays and for the friction switches, the current d for the
    # element that locked and for the one released
    np.testing.assert_array_equal(dl, [0.9, d[1], d[2], 0.9, 0.9])
    assert state.tolist() == [LOCK, LOCK, STICK, SLIP, STICK]   # inputs untouched


def test_spring_relock_below_d_min():
    """An element released from a spring lock below d_min locks again when its particles approach
    again (ė < −h), anchored at its current length: its lock force is zero there, so the force is
    continuous and the stored energy does not jump."""
    h = 1e-8
    p = one("spring", C_e=0.01, F_cr=1.0, K_l=2.0)    # F_cr large: no slip here
    e, d = -0.15, 0.85
    for edot in (0.02, 0.0, -0.5 * h, -h):             # separating, at rest, approaching slower than h
        g = rh.event_values(STICK, 0, e, edot, 0.0, d, p, h)
        assert g[0, 2] >= 0 and not rh.due_rootinfo(g).any()
    edot = -0.02
    g = rh.event_values(STICK, 0, e, edot, 0.0, d, p, h)
    assert rh.due_rootinfo(g).tolist() == [0, 0, 1]
    sw = rh.apply_roots(STICK, 0, rh.due_rootinfo(g), e, edot, 0.0, d, p, h, d_lock=[0.9])
    assert sw.state.tolist() == [LOCK] and sw.d_lock.tolist() == [d] and sw.dissipated.tolist() == [0.0]
    assert not rh.due_rootinfo(rh.event_values(sw.state, sw.sigma, e, edot, 0.0, d, p, h, d_lock=sw.d_lock)).any()
    # the lock force starts from zero at d_lock: force and stored energy are continuous across the entry
    assert rh.lock_force(sw.state, d, p, sw.d_lock)[0] == 0.0
    assert rh.element_force(sw.state, 0, e, edot, 0.0, 0.0, d, p, d_lock=sw.d_lock)[0] == \
        rh.element_force(STICK, 0, e, edot, 0.0, 0.0, d, p)[0]
    assert rh.stored_energy(sw.state, e, 0.0, d, p, sw.d_lock)[0] == rh.stored_energy(STICK, e, 0.0, d, p)[0]
    # (anchored at d_min, as Eq. 41 reads, the force would jump by K_l (d − d_min) = −0.1)
    assert rh.lock_force(sw.state, d, p)[0] == pytest.approx(-0.1)
    # further in, the spring pushes from d_lock: K_l (d − d_lock)
    assert rh.lock_force(sw.state, 0.84, p, sw.d_lock)[0] == pytest.approx(2.0 * (0.84 - d))
    # released again at ė > h: dissipates ½ K_l (d − d_lock)² from this anchor (not from d_min), and
    # d_lock moves to the release length
    e2 = -0.16
    g = rh.event_values(sw.state, sw.sigma, e2, 2 * h, 0.0, 1 + e2, p, h, d_lock=sw.d_lock)
    rel = rh.apply_roots(sw.state, sw.sigma, rh.due_rootinfo(g), e2, 2 * h, 0.0, 1 + e2, p, h, d_lock=sw.d_lock)
    assert rel.state.tolist() == [STICK] and rel.slot.tolist() == [0]
    assert rel.dissipated[0] == pytest.approx(0.5 * 2.0 * 0.01**2, rel=1e-12)
    assert rel.d_lock[0] == 1 + e2
    assert sw.d_lock.tolist() == [d]                   # apply_roots does not modify its inputs


def test_switch_dissipation_uses_the_anchor_and_rigid_is_free():
    ps = ElementParams.from_rest_lengths(d0=[1.0] * 3, K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=2.0,
                                         lock="spring")
    old = np.array([LOCK, LOCK, STICK], np.int8)
    new = np.array([STICK, SLIP, LOCK], np.int8)
    d = np.array([0.84, 0.80, 0.85])
    d_lock = np.array([0.85, 0.88, 0.7])
    # spring release: ½ K_l (d − d_lock)²; entry dissipates nothing whatever d_lock
    np.testing.assert_allclose(rh.switch_dissipation(old, new, d, ps, d_lock), [0.01**2, 0.08**2, 0.0],
                               rtol=1e-12)
    # d_lock None: anchored at d_min
    np.testing.assert_allclose(rh.switch_dissipation(old, new, d, ps), [0.06**2, 0.1**2, 0.0], rtol=1e-12)
    # and apply_roots uses the anchor from before the switch
    sw = rh.apply_roots(old, 0, [1, 0, 0, 1, 0, 0, 0, 0, 1], d - 1, [0.1, 0.1, -0.1], 0.0, d, ps, d_lock=d_lock)
    np.testing.assert_allclose(sw.dissipated, [0.01**2, 0.08**2, 0.0], rtol=1e-12)
    # rigid: no switch dissipates (the impact loss is the DAE's, a kinetic energy)
    pr = ElementParams.from_rest_lengths(d0=[1.0] * 3, K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=2.0,
                                         lock="rigid")
    for dl in (None, d_lock):
        np.testing.assert_array_equal(rh.switch_dissipation(old, new, d, pr, dl), 0.0)
    sw = rh.apply_roots(old, 0, [1, 0, 0, 1, 0, 0, 0, 0, 1], d - 1, 0.0, 0.0, d, pr, d_lock=d_lock)
    assert sw.new_state[0] != LOCK and sw.new_state[2] == LOCK
    np.testing.assert_array_equal(sw.dissipated, 0.0)
    np.testing.assert_array_equal(sw.d_lock, d)        # every element entered or left lock


def test_fired_events_and_apply_roots():
    p = mixed_params(4)
    ri = np.zeros(12, int)
    ri[3 * 0 + 0] = 1    # element 0 (stick): slot 0
    ri[3 * 2 + 0] = 1    # element 2 (slip): slot 0 and slot 2 at once -> lock wins
    ri[3 * 2 + 2] = -1
    ri[3 * 3 + 0] = 1    # element 3 (lock): release
    idx, slot = rh.fired_events(ri, 4)
    assert idx.tolist() == [0, 2, 3] and slot.tolist() == [0, 2, 0]
    state = np.array([STICK, STICK, SLIP, LOCK], np.int8)
    sigma = np.array([0, 0, 1, 0], np.int8)
    d = p.d_min.copy()
    d[3] -= 0.05
    d_lock = p.d_min.copy()
    d_lock[3] -= 0.02            # element 3 locked 0.02 inside d_min
    d_lock_in = d_lock.copy()
    e = d - p.d_min / rh.DEFAULT_D_MIN_RATIO
    res = rh.apply_roots(state, sigma, ri, e, 0.0, e - 0.001, d, p, d_lock=d_lock)
    assert res.state.tolist()[:3] == [SLIP, STICK, LOCK]
    assert res.index.tolist() == [0, 2, 3] and res.old_state.tolist() == [STICK, SLIP, LOCK]
    np.testing.assert_allclose(res.dissipated, [0, 0, 0.5 * p.K_l[3] * 0.03**2], rtol=1e-12)
    # d_lock: the current d where a lock begins (2) or ends (3), unchanged elsewhere
    np.testing.assert_array_equal(res.d_lock, [p.d_min[0], p.d_min[1], d[2], d[3]])
    assert state.tolist() == [STICK, STICK, SLIP, LOCK]  # inputs untouched
    np.testing.assert_array_equal(d_lock, d_lock_in)
    # without d_lock: d_min before the switch
    res = rh.apply_roots(state, sigma, ri, e, 0.0, e - 0.001, d, p)
    np.testing.assert_allclose(res.dissipated, [0, 0, 0.5 * p.K_l[3] * 0.05**2], rtol=1e-12)
    with pytest.raises(ValueError, match="entries"):
        rh.fired_events(np.zeros(5), 2)


@pytest.mark.parametrize("lock", rh.LOCK_RULES)
def test_vectorised_equals_elementwise(lock):
    p = mixed_params(9, seed=5, lock=lock)
    rng = np.random.default_rng(6)
    n = p.n
    st = rng.integers(0, 3, n).astype(np.int8)
    sg = np.where(st == SLIP, rng.choice([-1, 1], n), 0)
    args = [rng.normal(0, 0.05, n) for _ in range(5)]
    e, ed, eB, eBd, d = args
    d = d + 1.0
    dl = p.d_min - rng.uniform(0, 0.05, n)
    lam = rng.normal(0, 0.05, n)
    F = rh.element_force(st, sg, e, ed, eB, eBd, d, p, d_lock=dl, lam=lam)
    G = rh.event_values(st, sg, e, ed, eB, d, p, d_lock=dl, lam=lam)
    U = rh.stored_energy(st, e, eB, d, p, d_lock=dl)
    for k in range(n):
        pk = p.subset([k])
        assert rh.element_force(st[k], sg[k], e[k], ed[k], eB[k], eBd[k], d[k], pk, d_lock=dl[k], lam=lam[k])[0] == F[k]
        np.testing.assert_array_equal(
            rh.event_values(st[k], sg[k], e[k], ed[k], eB[k], d[k], pk, d_lock=dl[k], lam=lam[k])[0], G[k])
        assert rh.stored_energy(st[k], e[k], eB[k], d[k], pk, d_lock=dl[k]) == U[k]


@pytest.mark.parametrize("lock", rh.LOCK_RULES)
def test_linear_elements_are_never_due(lock):
    # IDA never reports a held slot; the due cascade must not either.
    p = ElementParams.from_rest_lengths(d0=[1.0], K_e=1 / 3, C_e=0.01, C_f=0.1, F_cr=0.01, K_l=1.0,
                                        linear=True, lock=lock)
    for st in (STICK, SLIP, LOCK):
        assert not rh.due_rootinfo(rh.event_values(st, 0, 0.0, 0.0, 0.0, 1.0, p)).any()


def test_empty_element_set():
    # A lattice with no BKV elements (the linear cases) has an empty parameter set, not a one-element one.
    p = ElementParams.from_rest_lengths(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0),
                                        np.zeros(0))
    assert p.n == 0
    assert rh.Modes.initial(p).d_lock.shape == (0,)
    assert rh.due_rootinfo(rh.event_values(np.zeros(0, np.int8), np.zeros(0), [], [], [], [], p)).shape == (0,)
