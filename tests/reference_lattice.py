"""An independent explicit reference for the nonlinear time-domain lattice (issue 17, part 2).

A small BKV lattice integrated by classical RK4 at a fixed step, with every state transition located by
bisection on the RK4 step itself (re-integrating from the step's start with a shorter step until the
crossing is bracketed to :data:`EVENT_TIME_TOLERANCE`), then switched, with the inelastic impact of a
rigid lock and the cascade of transitions that become due at the same instant. It shares no code with
:mod:`hexbem.model`, :mod:`hexbem.rheology` or :mod:`hexbem.solver`: the physics below is re-implemented
from their module docstrings, and :func:`from_dae` only *reads* the lattice data and parameters that a
:class:`~hexbem.model.LatticeDAE` holds (arrays and the pulse's parameters; none of its methods).

Model (dimensionless, hexbem.conventions §1). Particles with masses m (diagonal); the particles without dofs
are held at u = 0 (here: through a zero inverse mass). Each element between particles i and j acts
along its unit direction n with elongation e and rate ė:

- nonlinear geometry: n = (x_j − x_i)/d, d = |x_j − x_i|, e = d − d0, ė = n·(v_j − v_i);
- frozen geometry: n = n0 (rest direction), e = n0·(u_j − u_i), d = d0 + e, ė = n0·(v_j − v_i).

Linear (Kelvin–Voigt) elements: F = K e + C ė. BKV elements carry a Bingham elongation ε_B and a mode
(stick, slip with direction σ, lock) with F_tr = K (e − ε_B) + C ė:

- stick: ε̇_B = 0, F = F_tr;
- slip: (C + C_f) ε̇_B = F_tr − σ F_cr, F = F_tr − C ε̇_B;
- lock (rigid): ε̇_B = 0, F = F_tr + λ, with the contact forces λ of all locked elements solved together
  at every RK stage from ë = −2a ė − a² (d − d_lock) (a = 1, the same drift feedback as hexbem), where
  ë = n·Δa + (|Δv|² − ė²)/d for nonlinear geometry.

Momentum: m a = f_ext − Σ (restoring forces), a tensile F pulling i towards j (+F n on i, −F n on j).
The load is pulse(t) · direction on one particle, pulse = A sin(Ω t) on [0, periods · 2π/Ω], else 0.

Transitions, with h the hysteresis and each written as a function φ that is negative until it fires:

- stick → slip (σ = ±1):  φ = ±F_tr − F_cr (1 + h);
- slip → stick:           φ = F_cr − σ F_tr;
- stick/slip → lock:      φ = d_lock (1 − h) − d; d_lock := d at entry;
- lock → stick:           φ = λ − h F_cr; d_lock := d at release.

d_lock starts at d_min. A lock entry is an inelastic impact: v⁺ = v − M⁻¹D (DᵀM⁻¹D)⁻¹ Dᵀ v over all
locked elements (D's column: −n at i, +n at j, so Dᵀ v = ė). After any switch (and impact) every φ is
re-evaluated in the new modes (with the new λ) and all that stand positive are switched too, round
after round, at the same instant; each switch is one logged event.

Accuracy: between events the RK4 error is O(dt⁴); the crossing is located on the RK4 solution to
:data:`EVENT_TIME_TOLERANCE`, so event times and the states after them inherit the same O(dt⁴).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STICK, SLIP, LOCK = 0, 1, 2
NAMES = ("stick", "slip", "lock")

#: Width of the final bisection bracket of an event time.
EVENT_TIME_TOLERANCE = 1e-12

#: Rate a of the rigid lock's drift feedback ë + 2a ė + a² (d − d_lock) = 0 (the same as hexbem's).
STABILIZATION = 1.0

#: At most this many rounds of transitions at one instant.
MAX_ROUNDS = 200


@dataclass
class Event:
    time: float
    element: int      # index among the BKV elements
    old: int
    new: int


@dataclass
class Result:
    time: np.ndarray                 # output times
    u: np.ndarray                    # (n_out, P, 2) displacements of all particles
    epsB: np.ndarray                 # (n_out, B)
    state: np.ndarray                # (n_out, B)
    events: list = field(default_factory=list)
    steps: int = 0
    rhs_evaluations: int = 0
    max_lock_drift: float = 0.0      # max |d − d_lock| / d_lock over locked elements at step ends


class ReferenceLattice:
    """The lattice's data, the right-hand side, the event functions and the switching rules."""

    def __init__(self, *, position, bonds, mass, free, K_e, C_e, nonlinear, geometric, C_f, F_cr, d_min,
                 load_particle, load_direction, amplitude, frequency, periods, hysteresis,
                 stabilization=STABILIZATION):
        X = np.asarray(position, float)
        bonds = np.asarray(bonds, int)
        P, E = len(X), len(bonds)
        self.X, self.P, self.E = X, P, E
        self.i, self.j = bonds[:, 0].copy(), bonds[:, 1].copy()
        dX = X[self.j] - X[self.i]
        self.d0 = np.hypot(dX[:, 0], dX[:, 1])
        self.n0 = dX / self.d0[:, None]
        self.inv_m = np.zeros(P)
        free = np.asarray(free, int)
        self.inv_m[free] = 1.0 / np.asarray(mass, float)[free]
        self.K = np.asarray(K_e, float).copy()
        self.C = np.asarray(C_e, float).copy()
        self.nl = np.flatnonzero(np.asarray(nonlinear, bool))
        self.geo = np.asarray(geometric, bool).copy()
        self.B = len(self.nl)
        self.K_nl, self.C_nl = self.K[self.nl], self.C[self.nl]
        self.C_f = np.asarray(C_f, float).copy()
        self.F_cr = np.asarray(F_cr, float).copy()
        self.d_min = np.asarray(d_min, float).copy()
        self.inv_cf = 1.0 / (self.C_nl + self.C_f)
        self.h = float(hysteresis)
        self.alpha = float(stabilization)
        # Incidence: nodal restoring force f = A @ (F n), +F n on the first end, −F n on the second.
        A = np.zeros((P, E))
        A[self.i, np.arange(E)] += 1.0
        A[self.j, np.arange(E)] -= 1.0
        self.A = A
        self.load_particle = int(load_particle)
        self.load_direction = np.asarray(load_direction, float).copy()
        self.amplitude, self.frequency, self.periods = float(amplitude), float(frequency), float(periods)
        self.duration = self.periods * 2.0 * np.pi / self.frequency
        self.n_rhs = 0

    # --- the model -------------------------------------------------------------------------------

    def pulse(self, t):
        return self.amplitude * np.sin(self.frequency * t) if 0.0 <= t <= self.duration else 0.0

    def kinematics(self, u, v):
        du, dv = u[self.j] - u[self.i], v[self.j] - v[self.i]
        n = self.n0.copy()
        e = np.einsum("ec,ec->e", self.n0, du)
        g = self.geo
        dx = self.X[self.j[g]] - self.X[self.i[g]] + du[g]
        dg = np.hypot(dx[:, 0], dx[:, 1])
        n[g] = dx / dg[:, None]
        e[g] = dg - self.d0[g]
        d = self.d0 + e
        edot = np.einsum("ec,ec->e", n, dv)
        return n, d, e, edot, dv

    def evaluate(self, t, u, v, epsB, modes):
        """Accelerations (P, 2), ε̇_B (B,), and the quantities the events need: F_tr, d and λ (B,)."""
        self.n_rhs += 1
        state, sigma, d_lock = modes
        n, d, e, edot, dv = self.kinematics(u, v)
        F = self.K * e + self.C * edot
        nl = self.nl
        F_tr = F[nl] - self.K_nl * epsB
        epsBdot = np.zeros(self.B)
        slip = state == SLIP
        epsBdot[slip] = (F_tr[slip] - sigma[slip] * self.F_cr[slip]) * self.inv_cf[slip]
        F[nl] = F_tr - self.C_nl * epsBdot
        f = self.A @ (F[:, None] * n)
        f[self.load_particle] += self.pulse(t) * self.load_direction
        a = f * self.inv_m[:, None]
        lam = np.zeros(self.B)
        L = np.flatnonzero(state == LOCK)
        if len(L):
            b, G, MG, S = self._locked_operator(n, L)
            w = np.where(self.geo[b], (np.einsum("kc,kc->k", dv[b], dv[b]) - edot[b] ** 2) / d[b], 0.0)
            target = -2.0 * self.alpha * edot[b] - self.alpha ** 2 * (d[b] - d_lock[L])
            lam[L] = np.linalg.solve(S, np.einsum("pck,pc->k", G, a) + w - target)
            a = a - np.einsum("pck,k->pc", MG, lam[L])
        return a, epsBdot, F_tr, d[nl], lam

    def _locked_operator(self, n, L):
        """For the locked BKV elements L: their element indices, G (P, 2, L) with Gᵀv = ė, M⁻¹G and GᵀM⁻¹G."""
        b = self.nl[L]
        k = np.arange(len(L))
        G = np.zeros((self.P, 2, len(L)))
        G[self.i[b], :, k] = -n[b]
        G[self.j[b], :, k] = n[b]
        MG = G * self.inv_m[:, None, None]
        return b, G, MG, np.einsum("pck,pcl->kl", G, MG)

    def split(self, y):
        P2 = 2 * self.P
        return y[:P2].reshape(self.P, 2), y[P2:2 * P2].reshape(self.P, 2), y[2 * P2:]

    def rhs(self, t, y, modes):
        u, v, epsB = self.split(y)
        a, epsBdot, *_ = self.evaluate(t, u, v, epsB, modes)
        return np.concatenate([v.ravel(), a.ravel(), epsBdot])

    def rk4(self, t, y, dt, modes):
        k1 = self.rhs(t, y, modes)
        k2 = self.rhs(t + dt / 2, y + dt / 2 * k1, modes)
        k3 = self.rhs(t + dt / 2, y + dt / 2 * k2, modes)
        k4 = self.rhs(t + dt, y + dt * k3, modes)
        return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def phi(self, t, y, modes):
        """Event functions (B, 3), negative until they fire; slots that cannot fire in a state are −1."""
        state, sigma, d_lock = modes
        u, v, epsB = self.split(y)
        _, _, F_tr, d, lam = self.evaluate(t, u, v, epsB, modes)
        h, F_cr = self.h, self.F_cr
        out = -np.ones((self.B, 3))
        st, sl, lk = state == STICK, state == SLIP, state == LOCK
        out[st, 0] = F_tr[st] - F_cr[st] * (1 + h)
        out[st, 1] = -F_tr[st] - F_cr[st] * (1 + h)
        out[sl, 0] = F_cr[sl] - sigma[sl] * F_tr[sl]
        entry = st | sl
        out[entry, 2] = d_lock[entry] * (1 - h) - d[entry]
        out[lk, 0] = lam[lk] - h * F_cr[lk]
        return out

    def impact(self, y, modes):
        """Velocities projected M-orthogonally onto ė = 0 of every locked element (inelastic impact)."""
        state = modes[0]
        u, v, epsB = self.split(y)
        L = np.flatnonzero(state == LOCK)
        n, *_ = self.kinematics(u, v)
        _, G, MG, S = self._locked_operator(n, L)
        q = np.linalg.solve(S, np.einsum("pck,pc->k", G, v))
        v_new = v - np.einsum("pck,k->pc", MG, q)
        return np.concatenate([u.ravel(), v_new.ravel(), epsB])

    def switch(self, t, y, modes, fired, events):
        """Apply the fired slots, the impact of new locks, then every transition made due, until none is."""
        state, sigma, d_lock = modes
        for _ in range(MAX_ROUNDS):
            elements = np.flatnonzero(fired.any(axis=1))
            if not len(elements):
                return y
            _, d, *_ = self.kinematics(*self.split(y)[:2])
            d = d[self.nl]
            new_lock = False
            for k in elements:
                old = int(state[k])
                if old in (STICK, SLIP) and fired[k, 2]:
                    state[k], sigma[k], d_lock[k] = LOCK, 0, d[k]
                    new_lock = True
                elif old == STICK:
                    state[k], sigma[k] = SLIP, (1 if fired[k, 0] else -1)
                elif old == SLIP:
                    state[k], sigma[k] = STICK, 0
                else:
                    state[k], sigma[k], d_lock[k] = STICK, 0, d[k]
                events.append(Event(t, int(k), old, int(state[k])))
            if new_lock:
                y = self.impact(y, modes)
            fired = self.phi(t, y, modes) > 0
        raise RuntimeError(f"transitions at t = {t} did not settle in {MAX_ROUNDS} rounds")

    # --- the integration -------------------------------------------------------------------------

    def integrate(self, t_out, dt, stops=()) -> Result:
        """RK4 from rest at t = 0 with steps of at most ``dt`` on a grid that contains ``t_out`` and ``stops``."""
        t_out = np.asarray(t_out, float)
        t_end = float(t_out[-1])
        n_grid = int(np.ceil(t_end / dt - 1e-9))
        grid = np.concatenate([np.arange(1, n_grid + 1) * dt, t_out, [s for s in stops if 0 < s < t_end]])
        grid = np.sort(grid[grid <= t_end * (1 + 1e-14)])
        keep = np.concatenate([[True], np.diff(grid) > 1e-9 * dt])
        grid = grid[keep]
        # Snap to the exact output times and stops (they are the values we compare at).
        for s in list(t_out) + list(stops):
            grid[np.abs(grid - s) <= 1e-9 * dt] = s
        stop_set = {float(s) for s in stops}
        modes = (np.zeros(self.B, int), np.zeros(self.B, int), self.d_min.copy())
        y = np.zeros(4 * self.P + self.B)
        events: list[Event] = []
        out_u, out_eps, out_state = [], [], []
        k_out = 0
        t = 0.0
        self.n_rhs = 0
        steps = 0
        drift = 0.0
        for tb in grid:
            while t < tb:
                h_step = tb - t
                y1 = self.rk4(t, y, h_step, modes)
                steps += 1
                if not (self.phi(tb, y1, modes) > 0).any():
                    t, y = tb, y1
                    break
                lo, hi = 0.0, h_step
                while hi - lo > EVENT_TIME_TOLERANCE:
                    mid = 0.5 * (lo + hi)
                    if (self.phi(t + mid, self.rk4(t, y, mid, modes), modes) > 0).any():
                        hi = mid
                    else:
                        lo = mid
                t_e = tb if hi == h_step else t + hi
                y_e = y1 if hi == h_step else self.rk4(t, y, hi, modes)
                fired = self.phi(t_e, y_e, modes) > 0
                t, y = t_e, self.switch(t_e, y_e, modes, fired, events)
            if float(tb) in stop_set:       # a kink of the load: switch whatever stands due there
                y = self.switch(tb, y, modes, self.phi(tb, y, modes) > 0, events)
            lk = np.flatnonzero(modes[0] == LOCK)
            if len(lk):
                _, d, *_ = self.kinematics(*self.split(y)[:2])
                drift = max(drift, float(np.max(np.abs(d[self.nl[lk]] - modes[2][lk]) / modes[2][lk])))
            if k_out < len(t_out) and tb == t_out[k_out]:
                u, _, epsB = self.split(y)
                out_u.append(u.copy())
                out_eps.append(epsB.copy())
                out_state.append(modes[0].copy())
                k_out += 1
        return Result(time=t_out.copy(), u=np.array(out_u), epsB=np.array(out_eps), state=np.array(out_state),
                      events=events, steps=steps, rhs_evaluations=self.n_rhs, max_lock_drift=drift)


def from_dae(dae) -> ReferenceLattice:
    """A reference lattice with the data of a :class:`~hexbem.model.LatticeDAE` (its arrays and its
    pulse's parameters are read; none of its methods is called). Only a fixed boundary (no far field),
    the rigid lock with the projection impact and a sine pulse are supported."""
    if dae.boundary is not None:
        raise ValueError("the reference supports a fixed boundary only")
    if dae.params.lock != "rigid" or dae.impact_law != "projection":
        raise ValueError("the reference supports the rigid lock with the projection impact only")
    if dae.pulse.shape != "sine":
        raise ValueError("the reference supports a sine pulse only")
    p = dae.params
    return ReferenceLattice(
        position=dae.position, bonds=dae.bonds, mass=dae.mass, free=dae.free, K_e=dae.K_e, C_e=dae.C_e,
        nonlinear=dae.nonlinear, geometric=dae.geometric, C_f=p.C_f, F_cr=p.F_cr, d_min=p.d_min,
        load_particle=dae.load_particle, load_direction=dae.load_direction, amplitude=dae.pulse.amplitude,
        frequency=dae.pulse.frequency, periods=dae.pulse.periods, hysteresis=dae.hysteresis)
