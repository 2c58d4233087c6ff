"""The near-field BKV lattice as an implicit DAE F(t, y, ẏ) = 0 (Section 4.1, Eqs. 37–43).

This module holds the *equations* only; :mod:`hexbem.solver` drives IDA over them.

Variables, in one fixed layout for every state (PRACTICE.md, re-initialisation):
``y = [u (2F), v (2F), ε_B (B), λ (B)]`` for the F particles that carry dofs, interleaved x, z, and
the B nonlinear (BKV) elements. Residuals:

- ``u̇ − v = 0``;
- ``M v̇ + f_int(u, v, ε_B, ε̇_B, λ) − f_ext(t) − f_Γ = 0`` with f_int the element forces (Eqs. 37–38,
  with the erratum sin α for the lock term of Eq. 38) and f_Γ the far field's force on Γ;
- one row per BKV element from :func:`hexbem.rheology.epsB_residual` (Eq. 42 in slip, ε̇_B = 0
  otherwise);
- one row per BKV element for its contact force λ, an algebraic variable. In a rigid lock it is the
  multiplier of the length constraint d = d_lock, imposed at acceleration level with drift feedback,
  ``μ (ë + 2a ė + a² (d − d_lock)) = 0`` (μ the reduced mass of the two particles, a =
  :data:`LOCK_STABILIZATION`), which keeps the DAE index 1 for IDA; otherwise ``λ = 0``.

An inelastic collision (a rigid lock beginning while the particles approach) is a velocity jump,
:meth:`LatticeDAE.impact`: the smallest change of the velocities in the mass metric that brings
every locked element to ė = 0, with compressive impulses only.

Geometry. With ``geometry = "nonlinear"`` the element directions and lengths come from the
current positions x = X + u inside the residual (exact kinematics in IDA's Newton solve, rather
than the paper's angles frozen per step); with ``"linear"`` they stay at their rest values,
e = n0·(u_j − u_i).

The Jacobian ∂F/∂y + c_j ∂F/∂ẏ is analytic and sparse with a pattern that does not depend on
the element states; :meth:`LatticeDAE.jacobian_values` fills its CSC data.
All quantities are dimensionless (hexbem.conventions §1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from . import elementloops as loops
from . import rheology as rh
from .assembly import ELEMENT_STIFFNESS

#: Rate a (in ω0) of the drift feedback in a rigid lock's constraint, ë + 2a ė + a² (d − d_lock) = 0:
#: IDA solves it to its tolerance at every step, and the feedback returns what remains to d_lock.
LOCK_STABILIZATION = 1.0

#: Time step (in 1/ω0) of the forward difference that gives IDA the rate of the contact forces at a restart:
#: small against the lattice's periods (≥ 2π/√(8/3)·… ≈ 4) and large against rounding.
LAMBDA_RATE_STEP = 1e-7

#: Impact laws of the rigid lock (:meth:`LatticeDAE.impact`).
IMPACT_LAWS = ("projection", "complementarity")

#: After a one-sided impact, a locked element with no impulse separates (is released) when its ė exceeds this
#: fraction of the largest approach rate of the impact; below it, it stays locked and its contact force
#: decides. Far above the drift a held lock's ė shows (IDA's tolerance), far below an impact's speeds.
IMPACT_SEPARATION_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class LatticeDAE:
    """The residual, Jacobian and events of a near-field lattice (see module docstring).

    Parameters
    ----------
    position : (P, 2) reference positions X.
    bonds : (E, 2) element end particles.
    mass : (P,) masses used in the momentum rows (for a BEM boundary the Γ rows carry M_Γ + M_F).
    free : (F,) particles that carry dofs; the others are held fixed at u = 0.
    K_e, C_e : (E,) element stiffness and damping.
    nonlinear : (E,) bool, BKV elements (friction and lock); the rest are Kelvin–Voigt.
    params : :class:`hexbem.rheology.ElementParams` of the nonlinear elements (length B).
    geometric : (E,) bool, elements with nonlinear geometry.
    load_particle, load_direction, pulse : one load, the force pulse(t) · direction on particle index
        ``load_particle`` (``pulse`` a :class:`hexbem.loads.Signal`); shorthand for ``loads`` with one entry.
    loads : several loads, ``(particle index, direction (2,), signal)`` triples; f_ext(t) is their sum
        and the input power Σ_k F_k(t) d_k · v_k. Give either this or the three above. With exactly one
        load, ``load_particle``, ``load_direction`` and ``pulse`` are that load either way; with several
        they are None.
    hysteresis : the event functions' offset h (:mod:`hexbem.rheology`).
    impact_law : the rigid lock's impact, one of :data:`IMPACT_LAWS` (:meth:`impact`).
    boundary : None (Γ fixed or absent), or a far field on Γ with attributes ``gamma`` (particle
        indices, all free), ``far_mass`` (per Γ particle) and ``history`` (a
        :class:`hexbem.convolution.HistoryConvolution`). The Γ momentum rows then read
        (M_Γ + M_F) v̇_Γ + f_int,Γ + M_F [H(t) + 2α(v_Γ + β̇*g) + α²(u_Γ + β*g)] = 0 (Eq. 46 in
        index-1 form with drift feedback at rate α = ``history.stabilization``; see
        :mod:`hexbem.convolution`), and ``mass`` stays the near-field share used for energies.
    """

    position: np.ndarray
    bonds: np.ndarray
    mass: np.ndarray
    free: np.ndarray
    K_e: np.ndarray
    C_e: np.ndarray
    nonlinear: np.ndarray
    params: rh.ElementParams
    geometric: np.ndarray
    load_particle: int | None = None
    load_direction: np.ndarray | None = None
    pulse: object = None
    hysteresis: float = rh.DEFAULT_HYSTERESIS
    impact_law: str = "projection"
    boundary: object = None
    loads: tuple = ()
    _cache: dict = field(default_factory=dict, repr=False)   # sparsity pattern, last kinematics

    def __post_init__(self):
        if self.impact_law not in IMPACT_LAWS:
            raise ValueError(f"impact_law must be one of {IMPACT_LAWS}, got {self.impact_law!r}")
        single = (self.load_particle, self.load_direction, self.pulse)
        if self.pulse is not None and self.loads:
            raise ValueError("give one load (load_particle, load_direction, pulse) or loads, not both")
        loads = ((single,) if self.pulse is not None else tuple(self.loads))
        loads = tuple((int(i), np.asarray(d, dtype=float).reshape(2), sig) for i, d, sig in loads)
        # Frozen: the normalised loads are set once, here; with one load the shorthand fields mirror it.
        object.__setattr__(self, "loads", loads)
        if len(loads) == 1:
            for name, value in zip(("load_particle", "load_direction", "pulse"), loads[0]):
                object.__setattr__(self, name, value)

    # ----------------------------------------------------------------- layout
    @property
    def n_particles(self) -> int:
        return len(self.position)

    @property
    def n_free(self) -> int:
        return len(self.free)

    @property
    def nl_index(self) -> np.ndarray:
        return np.flatnonzero(self.nonlinear)

    @property
    def n_nonlinear(self) -> int:
        return int(self.nonlinear.sum())

    @property
    def size(self) -> int:
        return 4 * self.n_free + 2 * self.n_nonlinear

    @property
    def momentum_mass(self) -> np.ndarray:
        """Masses of the momentum rows (P,): the near-field masses plus M_F on Γ when a far field is attached."""
        if self.boundary is None:
            return self.mass
        m = self.mass.copy()
        m[self.boundary.gamma] += self.boundary.far_mass
        return m

    def split(self, y):
        """Views (u, v, ε_B) of a state vector; u and v have shape (F, 2)."""
        f2 = 2 * self.n_free
        return y[:f2].reshape(-1, 2), y[f2:2 * f2].reshape(-1, 2), y[2 * f2:2 * f2 + self.n_nonlinear]

    def contact_force(self, y):
        """View of the contact forces λ (B,) of a state vector (zero outside a rigid lock)."""
        return y[4 * self.n_free + self.n_nonlinear:]

    def full(self, a_free):
        """Per-free-particle (F, 2) values scattered into all P particles (fixed ones zero), read-only.

        With every particle free and in order (a far field on Γ) that is ``a_free`` itself, as a read-only
        view: the residual asks for it a dozen times per call, and the copies were 5 % of a run at N = 24.
        """
        if self._all_free():
            out = a_free.view()
        else:
            out = np.zeros((self.n_particles, 2))
            out[self.free] = a_free
        out.setflags(write=False)
        return out

    def _all_free(self) -> bool:
        if "all_free" not in self._cache:
            self._cache["all_free"] = bool(np.array_equal(self.free, np.arange(self.n_particles)))
        return self._cache["all_free"]

    # ----------------------------------------------------------------- kinematics
    def kinematics(self, u, v):
        """Per element: unit direction n (E, 2), length d, elongation e, rate ė, and Δv (all particles' u, v).

        The residual, the powers, the interface force and the events all ask for the same (u, v) within one
        IDA call, so the last result is kept (read-only) and returned while the inputs are unchanged.
        """
        last = self._cache.get("kinematics")
        if last is not None and np.array_equal(last[0], u) and np.array_equal(last[1], v):
            return last[2]
        out = self._kinematics(u, v)
        for a in out:
            a.setflags(write=False)
        self._cache["kinematics"] = (u.copy(), v.copy(), out)
        return out

    def _kinematics_data(self):
        """(bonds, rest vectors, rest lengths d0, rest directions n0, geometric): the fixed reference geometry."""
        if "rest" not in self._cache:
            i, j = self.bonds[:, 0], self.bonds[:, 1]
            rest = self.position[j] - self.position[i]
            d0 = np.linalg.norm(rest, axis=1)
            self._cache["rest"] = (np.ascontiguousarray(self.bonds, dtype=np.int64), rest, d0, rest / d0[:, None],
                                   np.ascontiguousarray(self.geometric, dtype=np.bool_))
        return self._cache["rest"]

    def _kinematics(self, u, v):
        return loops.element_kinematics(*self._kinematics_data(), np.ascontiguousarray(u, dtype=float),
                                   np.ascontiguousarray(v, dtype=float))

    def element_forces(self, modes, e, edot, d, epsB, epsBdot, lam):
        """Axial force of every element (tension positive): KV for linear ones, BKV law for the others."""
        F = self.K_e * e + self.C_e * edot
        nl = self.nonlinear
        if nl.any():
            F[nl] = rh.element_force(modes.state, modes.sigma, e[nl], edot[nl], epsB, epsBdot, d[nl], self.params,
                                     d_lock=modes.d_lock, lam=lam)
        return F

    def internal_force(self, F, n):
        """Restoring nodal forces f_int (P, 2) of element forces F along n: −F n at the first end, +F n at the second.

        A tensile element pulls its first end towards the second (force +F n on it), so the restoring
        force that stands with M v̇ on the left of the momentum equation is −F n there.
        """
        return loops.nodal_forces(self._kinematics_data()[0], np.ascontiguousarray(F, dtype=float),
                             np.ascontiguousarray(n, dtype=float), self.n_particles)

    def external_force(self, t):
        """f_ext (P, 2) at time t: Σ_k F_k(t) d_k on the loaded particles (several may share one)."""
        f = np.zeros((self.n_particles, 2))
        for i, direction, signal in self.loads:
            f[i] += float(signal.value(t)) * direction
        return f

    # ----------------------------------------------------------------- the rigid lock
    def _rigid_locked(self, modes):
        """Mask (B,) of the elements held by a rigid lock."""
        if not self.params.rigid:
            return np.zeros(self.n_nonlinear, bool)
        return modes.state == rh.LOCK

    def _reduced_mass(self):
        m = self.momentum_mass
        i, j = self.bonds[self.nonlinear, 0], self.bonds[self.nonlinear, 1]
        return m[i] * m[j] / (m[i] + m[j])

    def _constraint_drift(self, n, d, edot, dv, modes):
        """Per nonlinear element: the velocity term of ë (Δvᵀ(I − n nᵀ)Δv / d, geometric only) plus the
        drift feedback 2a ė + a² (d − d_lock)."""
        nl = self.nonlinear
        a = LOCK_STABILIZATION
        dvn = dv[nl]
        along = np.einsum("ek,ek->e", n[nl], dvn)
        curv = np.where(self.geometric[nl], (np.einsum("ek,ek->e", dvn, dvn) - along**2) / d[nl], 0.0)
        return curv + 2 * a * edot[nl] + a * a * (d[nl] - modes.d_lock)

    def _lock_operator(self, n, index):
        """D (2F × L) sparse: column k maps element ``index[k]``'s force to the restoring nodal forces, so that
        Dᵀ v is the elongation rate ė of those elements (−n on the first end's dofs, +n on the second's)."""
        dof = self._dof_of_particle()
        glob = self.nl_index[index]
        rows, cols, vals = [], [], []
        for b, sb in ((0, -1.0), (1, 1.0)):
            db = dof[self.bonds[glob, b]]
            ok = db >= 0
            for q in (0, 1):
                rows.append(2 * db[ok] + q)
                cols.append(np.arange(len(index))[ok])
                vals.append(sb * n[glob[ok], q])
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(2 * self.n_free, len(index)))

    def impact(self, y, modes):
        """The perfectly inelastic collision of the rigidly locked elements: the velocities after it.

        Returns ``(y_after, energy_lost, released)``. The velocity jump is Δv = M⁻¹ D q with impulses q
        (D as in :meth:`_lock_operator`, so Dᵀ v is ė), the smallest jump in the kinetic-energy metric
        that brings the locked elements to ė⁺ = 0: the M-orthogonal projection of v onto their
        constraints, min ‖M^-½ D q + M^½ v‖. The kinetic energy lost, ½ (v⁻ᵀ M v⁻ − v⁺ᵀ M v⁺) ≥ 0,
        is the lock dissipation. With ``impact = "projection"`` (the default) every locked element is
        held; with ``"complementarity"`` impulses only push (q ≥ 0, :func:`scipy.optimize.nnls`), and
        locked elements that the impact opens (q = 0, ė⁺ > 0) are ``released`` (indices among the
        nonlinear elements).

        Why the projection: a particle pressed into the wedge of two locked bonds (the loaded particle
        and its two lower neighbours) bounces between them under the one-sided law, each impact opening
        the other bond: an inelastic rocking whose alternating projections converge to the projection
        onto both constraints (von Neumann). Measured on ``cases/nonlinear-N8-2MN`` to t = 100
        (``python validation/lock_rules.py``): 948 events (nearly all this rocking, every 0.003–0.007
        in t ∈ [2.5, 4]) with the one-sided law, 52 events in the same 20 elements with the
        projection, and the same permanent displacement of (0, 0) to 1e-4 and the same smallest
        triangle (0.645). After the projection, a locked element
        whose contact force turns tensile is released by its event, as any other.
        """
        locked = np.flatnonzero(self._rigid_locked(modes))
        y = y.copy()
        if locked.size == 0:
            return y, 0.0, np.zeros(0, int)
        u_f, v_f, _ = self.split(y)
        n, d, e, edot, dv = self.kinematics(self.full(u_f), self.full(v_f))
        m = np.repeat(self.momentum_mass[self.free], 2)
        v = v_f.ravel().copy()
        D = self._lock_operator(n, locked)
        rows = np.unique(D.indices)            # only the dofs the locked elements touch
        A = (sp.diags(1.0 / np.sqrt(m[rows])) @ D[rows]).toarray()
        b = -np.sqrt(m[rows]) * v[rows]
        if self.impact_law == "complementarity":
            from scipy.optimize import nnls

            q, _ = nnls(A, b)
        else:
            q = np.linalg.lstsq(A, b, rcond=None)[0]
        v_new = v.copy()
        v_new[rows] += (D[rows] @ q) / m[rows]
        released = np.zeros(0, int)
        if self.impact_law == "complementarity":
            rate = D.T @ v_new
            scale = max(float(np.abs(D.T @ v).max()), 1e-300)
            released = locked[(q <= 0) & (rate > IMPACT_SEPARATION_TOLERANCE * scale)]
        lost = 0.5 * float(np.sum(m[rows] * (v[rows] ** 2 - v_new[rows] ** 2)))
        y[2 * self.n_free:4 * self.n_free] = v_new
        return y, lost, released

    # ----------------------------------------------------------------- residual
    def residual(self, t, y, yp, modes, extra_force=None):
        """F(t, y, ẏ) for the given element modes; ``extra_force`` (F, 2) is added to f_ext on free dofs."""
        return self.residual_and_interface(t, y, yp, modes, extra_force)[0]

    def residual_and_interface(self, t, y, yp, modes, extra_force=None):
        """(F(t, y, ẏ), g): the residual and the interface force g of :meth:`interface_force` that it
        contains (None without a far field), so that the radiated power needs no second evaluation."""
        g = None
        u_f, v_f, epsB = self.split(y)
        up_f, vp_f, epsBdot = self.split(yp)
        lam = self.contact_force(y)
        u, v = self.full(u_f), self.full(v_f)
        n, d, e, edot, dv = self.kinematics(u, v)
        F = self.element_forces(modes, e, edot, d, epsB, epsBdot, lam)
        f_int = self.internal_force(F, n)
        f = f_int - self.external_force(t)
        r_v = self.momentum_mass[self.free, None] * vp_f + f[self.free]
        vp = self.full(vp_f)
        if self.boundary is not None:
            b = self.boundary
            g = self._interface(vp, f_int)
            known, Q = b.history.split(t)
            alpha = b.history.stabilization
            # The stabilised boundary equation (see hexbem.convolution): the constraint u_Γ + β*g = 0 and its
            # rate are fed back with rate α so that errors do not drift as a rigid motion of the near field.
            drift = 2 * alpha * v[b.gamma] + alpha**2 * u[b.gamma]
            r_v[b.rows] += b.far_mass[:, None] * ((known + Q @ g).reshape(-1, 2) + drift)
        if extra_force is not None:
            r_v = r_v - extra_force
        nl = self.nonlinear
        r_e = rh.epsB_residual(modes.state, modes.sigma, e[nl], edot[nl], epsB, epsBdot, self.params)
        r_l = lam.copy()
        held = self._rigid_locked(modes)
        if held.any():
            i, j = self.bonds[nl, 0], self.bonds[nl, 1]
            accel = np.einsum("ek,ek->e", n[nl], vp[j] - vp[i])
            ddot = accel + self._constraint_drift(n, d, edot, dv, modes)
            r_l = np.where(held, self._reduced_mass() * ddot, lam)
        return np.concatenate([(up_f - v_f).ravel(), r_v.ravel(), r_e, r_l]), g

    def interface_force(self, t, y, yp, modes):
        """g = M_Γ v̇_Γ + f_int,Γ (2nΓ,), the force of the far field on the near field's Γ particles.

        f_int on Γ needs only the elements with an end on Γ. When they are all linear (the nonlinearity kept
        inside the near field, as in every shipped case) only they are evaluated: the far field's history
        asks for g at every accepted step, and at N = 24 that is 290 of 2 812 elements.
        """
        u_f, v_f, epsB = self.split(y)
        _, vp_f, epsBdot = self.split(yp)
        u, v, vp = self.full(u_f), self.full(v_f), self.full(vp_f)
        touching = self._interface_elements()
        if touching is None:
            n, d, e, edot, _ = self.kinematics(u, v)
            F = self.element_forces(modes, e, edot, d, epsB, epsBdot, self.contact_force(y))
            return self._interface(vp, self.internal_force(F, n))
        data, K, C = touching
        n, _, e, edot, _ = loops.element_kinematics(*data, np.ascontiguousarray(u, dtype=float),
                                               np.ascontiguousarray(v, dtype=float))
        return self._interface(vp, loops.nodal_forces(data[0], K * e + C * edot, n, self.n_particles))

    def _interface_elements(self):
        """(kinematics data, K_e, C_e) of the elements with an end on Γ, or None if one of them is nonlinear."""
        if "interface_elements" not in self._cache:
            on_gamma = np.zeros(self.n_particles, bool)
            on_gamma[self.boundary.gamma] = True
            sub = np.flatnonzero(on_gamma[self.bonds].any(axis=1))
            self._cache["interface_elements"] = None if self.nonlinear[sub].any() else (
                tuple(np.ascontiguousarray(a[sub]) for a in self._kinematics_data()), self.K_e[sub], self.C_e[sub])
        return self._cache["interface_elements"]

    def _interface(self, vp, f_int):
        gamma = self.boundary.gamma
        return (self.mass[gamma, None] * vp[gamma] + f_int[gamma]).ravel()

    def radiated_power(self, t, y, yp, modes) -> float:
        """Power flowing from the near field into the far field, −g · v_Γ (0 without a far field)."""
        if self.boundary is None:
            return 0.0
        return self.power_into_far_field(self.interface_force(t, y, yp, modes), y)

    def power_into_far_field(self, g, y) -> float:
        """−g · v_Γ for the interface force g (2nΓ,) at the state y."""
        v = self.full(self.split(y)[1])
        return -float(g @ v[self.boundary.gamma].ravel())

    # ----------------------------------------------------------------- events
    def events(self, t, y, yp, modes):
        """Event values (B·3,) from the given t, y, ẏ (never from a cache; PRACTICE.md)."""
        u_f, v_f, epsB = self.split(y)
        n, d, e, edot, _ = self.kinematics(self.full(u_f), self.full(v_f))
        nl = self.nonlinear
        return rh.event_values(modes.state, modes.sigma, e[nl], edot[nl], epsB, d[nl], self.params,
                               hysteresis=self.hysteresis, d_lock=modes.d_lock,
                               lam=self.contact_force(y)).ravel()

    # ----------------------------------------------------------------- Jacobian
    def _dof_of_particle(self):
        dof = np.full(self.n_particles, -1)
        dof[self.free] = np.arange(self.n_free)
        return dof

    def _entries(self, t, y, yp, modes, slot=None):
        """The Jacobian ∂F/∂y + c_j ∂F/∂ẏ, both parts on one pattern (its blocks are listed in
        :func:`hexbem.elementloops.jacobian_entries`).

        Without ``slot``: COO (rows, cols, ∂F/∂y, ∂F/∂ẏ), zeros kept so that the pattern is state-independent;
        the blocks run over all elements, and an entry on a fixed particle has row −1. With ``slot`` (the CSC
        slot of every COO entry, nnz for the dropped ones; :meth:`sparsity`): (∂F/∂y, ∂F/∂ẏ) as CSC data.
        """
        index = slot is None
        Fn, B = self.n_free, self.n_nonlinear
        dof = self._dof_of_particle()
        u_f, v_f, epsB = self.split(y)
        _, vp_f, epsBdot = self.split(yp)
        lam = self.contact_force(y)
        n, d, e, edot, dv = self.kinematics(self.full(u_f), self.full(v_f))
        nl = self.nonlinear
        # Element force partials: KV for linear elements, the state law for BKV ones.
        Fe, Fed = self.K_e.copy(), self.C_e.copy()
        F = self.element_forces(modes, e, edot, d, epsB, epsBdot, lam)
        if B:
            fp = rh.force_partials(modes.state, self.params)
            rp = rh.residual_partials(modes.state, self.params)
            Fe[nl] = fp.dF_de + fp.dF_dd
            Fed[nl] = fp.dF_dedot
            held = self._rigid_locked(modes)
            mu = np.where(held, self._reduced_mass(), 0.0)
            element = (fp.dF_depsB, fp.dF_depsBdot, fp.dF_dlam, rp.dr_de, rp.dr_dedot, rp.dr_depsB, rp.dr_depsBdot,
                       held, mu)
        else:
            element = (np.zeros(0),) * 7 + (np.zeros(0, bool), np.zeros(0))
        vp = self.full(vp_f)
        i, j = self.bonds[nl, 0], self.bonds[nl, 1]
        if self.boundary is not None:
            bd = self.boundary
            gdof = (2 * dof[bd.gamma][:, None] + np.arange(2)).ravel()
            mf, alpha = np.repeat(bd.far_mass, 2).astype(float), float(bd.history.stabilization)
        else:
            gdof, mf, alpha = np.zeros(0, np.int64), np.zeros(0), 0.0
        bonds, _, _, _, geometric = self._kinematics_data()
        E = len(bonds)
        size = 32 * E + 26 * B + 6 * Fn + 2 * gdof.size
        rows = np.empty(size if index else 0, np.int64)
        cols = np.empty(size if index else 0, np.int64)
        out = size if index else self._cache["pattern"].nnz + 1      # the last slot takes the dropped entries
        vals, vals_p = np.zeros(out), np.zeros(out)
        loops.jacobian_entries(
            bonds, dof, geometric, n, d, dv, Fe, Fed, F,
            np.ascontiguousarray(self.nl_index, dtype=np.int64), *element, LOCK_STABILIZATION,
            np.ascontiguousarray(vp[j] - vp[i]), np.repeat(self.momentum_mass[self.free], 2).astype(float),
            gdof.astype(np.int64), mf, alpha, rows, cols, np.zeros(0, np.int64) if index else slot, vals, vals_p)
        return (rows, cols, vals, vals_p) if index else (vals[:-1], vals_p[:-1])

    def jacobian(self, t, y, yp, cj, modes) -> sp.csc_matrix:
        """The Jacobian ∂F/∂y + c_j ∂F/∂ẏ as a CSC matrix on :meth:`sparsity`'s pattern."""
        pat = self.sparsity()
        dy, dyp = self.jacobian_parts(t, y, yp, modes)
        return sp.csc_matrix((dy + cj * dyp, pat.indices, pat.indptr), shape=pat.shape)

    def sparsity(self) -> sp.csc_matrix:
        """The state-independent sparsity pattern (ones), and a cached map from COO entries to CSC slots."""
        if "pattern" not in self._cache:
            y = np.zeros(self.size)
            r, c, _, _ = self._entries(0.0, y, y, rh.Modes.initial(self.params))
            on = r >= 0
            # Entries 1..nnz → CSC: the summed data tell which CSC slot every COO entry lands in.
            pat = sp.coo_matrix((np.ones(on.sum()), (r[on], c[on])), shape=(self.size, self.size)).tocsc()
            pat.sum_duplicates()
            pat.data[:] = 1.0
            lookup = sp.coo_matrix((np.arange(1, pat.nnz + 1, dtype=float),
                                    (*_csc_coords(pat),)), shape=pat.shape).tocsc()
            # Entries on fixed particles go to slot nnz, one past the pattern's, which is dropped.
            slot = np.full(len(r), pat.nnz, dtype=np.int64)
            slot[on] = np.asarray(lookup[r[on], c[on]]).ravel().astype(np.int64) - 1
            self._cache.update(pattern=pat, slot=slot, n_entries=len(r))
        return self._cache["pattern"]

    def jacobian_parts(self, t, y, yp, modes):
        """(∂F/∂y, ∂F/∂ẏ) at (t, y, ẏ) as the CSC data of :meth:`sparsity` (the Jacobian is their sum with c_j)."""
        self.sparsity()
        return self._entries(t, y, yp, modes, slot=self._cache["slot"])

    def jacobian_values(self, t, y, yp, cj, modes, out):
        """Fill ``out`` (the CSC data of :meth:`sparsity`) with the Jacobian at (t, y, ẏ)."""
        dy, dyp = self.jacobian_parts(t, y, yp, modes)
        out[:] = dy + cj * dyp

    # ----------------------------------------------------------------- energy
    def _element_rates(self, y, yp):
        u_f, v_f, epsB = self.split(y)
        _, _, epsBdot = self.split(yp)
        u, v = self.full(u_f), self.full(v_f)
        n, d, e, edot, _ = self.kinematics(u, v)
        return u, v, d, e, edot, epsB, epsBdot

    def energy(self, y, modes):
        """(kinetic, stored) energy of the state y: ½ Σ M v², ½ Σ K_e (e − ε_B)² plus spring locks."""
        u, v, d, e, edot, epsB, epsBdot = self._element_rates(y, y)
        kinetic = 0.5 * float(np.sum(self.mass[:, None] * v * v))
        lin = ~self.nonlinear
        stored = 0.5 * float(np.sum(self.K_e[lin] * e[lin] ** 2))
        if self.nonlinear.any():
            nl = self.nonlinear
            stored += float(np.sum(rh.stored_energy(modes.state, e[nl], epsB, d[nl], self.params, modes.d_lock)))
        return kinetic, stored

    def powers(self, t, y, yp, modes):
        """Power of the load and the dissipation powers (viscous, Bingham dashpot, friction) at one instant."""
        u, v, d, e, edot, epsB, epsBdot = self._element_rates(y, yp)
        p_in = sum(float(signal.value(t)) * float(direction @ v[i]) for i, direction, signal in self.loads)
        lin = ~self.nonlinear
        viscous = float(np.sum(self.C_e[lin] * edot[lin] ** 2))
        bingham = friction = 0.0
        if self.nonlinear.any():
            pw = rh.dissipation_power(modes.state, edot[self.nonlinear], epsBdot, self.params)
            viscous += float(np.sum(pw.viscous))
            bingham, friction = float(np.sum(pw.bingham)), float(np.sum(pw.friction))
        return p_in, viscous, bingham, friction

    def consistent(self, t, y, modes, extra_force=None):
        """(y, ẏ) that satisfy the residual exactly at (t, u, v, ε_B): the contact forces λ in y, and ẏ.

        The contact forces are algebraic, but IDA's first step after a restart predicts them from ẏ too,
        and an error in λ̇ costs an error-test failure per factor of four in the step (measured: the
        reproducer of issue 12 at rtol 1e-9 failed with h = 1.3e-8 after a release while λ̇ was set to
        0). So λ̇ is the forward difference of λ along (t + δ, y + δ ẏ), δ = :data:`LAMBDA_RATE_STEP`.
        """
        y, yp = self._consistent_at(t, y, modes, extra_force)
        if self._rigid_locked(modes).any():
            y2, _ = self._consistent_at(t + LAMBDA_RATE_STEP, y + LAMBDA_RATE_STEP * yp, modes, extra_force)
            lam_rate = (self.contact_force(y2) - self.contact_force(y)) / LAMBDA_RATE_STEP
            yp[4 * self.n_free + self.n_nonlinear:] = lam_rate
        return y, yp

    def _consistent_at(self, t, y, modes, extra_force=None):
        """(y, ẏ) of :meth:`consistent` without λ̇ (zero).

        u̇ = v, ε̇_B from its row; the momentum rows are linear in v̇ (diagonal mass) and in λ, and the
        rigid locks' rows are linear in v̇, so v̇ = −M⁻¹(r₀ + D λ) with (Dᵀ M⁻¹ D) λ = w − Dᵀ M⁻¹ r₀, where r₀
        is the momentum residual at v̇ = 0, λ = 0 and w the constraint's velocity and drift terms. Used at
        the start and after every state switch. With a far field, t must be the last accepted history
        time, where the implicit weight Q vanishes (λ never acts on a Γ particle: locks are away from Γ).
        """
        y = y.copy()
        lam = self.contact_force(y)
        lam[:] = 0.0
        yp = np.zeros_like(y)
        f2 = 2 * self.n_free
        yp[:f2] = y[f2:2 * f2]
        r = self.residual(t, y, yp, modes, extra_force)
        yp[2 * f2:2 * f2 + self.n_nonlinear] = -r[2 * f2:2 * f2 + self.n_nonlinear]
        r = self.residual(t, y, yp, modes, extra_force)
        r0 = r[f2:2 * f2]
        minv = 1.0 / np.repeat(self.momentum_mass[self.free], 2)
        held = np.flatnonzero(self._rigid_locked(modes))
        if held.size:
            u_f, v_f, _ = self.split(y)
            n, d, e, edot, dv = self.kinematics(self.full(u_f), self.full(v_f))
            D = self._lock_operator(n, held)
            S = (D.T @ sp.diags(minv) @ D).toarray()
            w = self._constraint_drift(n, d, edot, dv, modes)[held]
            try:
                lam[held] = np.linalg.solve(S, w - D.T @ (minv * r0))
            except np.linalg.LinAlgError:
                raise LockError(f"the rigidly locked elements {self.nl_index[held].tolist()[:10]} over-constrain "
                                f"their particles (a rigid cluster): their contact forces are not unique") from None
            r0 = r0 + D @ lam[held]
        yp[f2:2 * f2] = -r0 * minv
        return y, yp

    def element_kinematics(self, y):
        """(e, ė, ε_B, d) of the nonlinear elements from a state vector (for switching at a root)."""
        u_f, v_f, epsB = self.split(y)
        n, d, e, edot, _ = self.kinematics(self.full(u_f), self.full(v_f))
        nl = self.nonlinear
        return e[nl], edot[nl], epsB, d[nl]


class LockError(ArithmeticError):
    """The rigid locks cannot be resolved (their constraints are dependent)."""


def _csc_coords(m: sp.csc_matrix):
    rows = m.indices
    cols = np.repeat(np.arange(m.shape[1]), np.diff(m.indptr))
    return rows, cols


def element_constants(lattice, zeta: float):
    """K_e and C_e of every element of a lattice: fraction × weak factor × (1/3, 2ζ/3) (hexbem.conventions §1, §3);
    in a layered lattice (:func:`hexbem.lattice.build_layered_reference`) each of the element's triangles adds half
    an element × its layer's (e, 2ζ′e) instead."""
    if lattice.layer_weights is not None:
        _, e, d = lattice.layer_weights
        half = 0.5 * lattice.factor * ELEMENT_STIFFNESS
        edges = lattice.edge_bond.ravel()
        return (half * np.bincount(edges, np.repeat(e, 3), minlength=lattice.n_bonds),
                half * np.bincount(edges, np.repeat(d, 3), minlength=lattice.n_bonds))
    k = lattice.fraction * lattice.factor * ELEMENT_STIFFNESS
    return k, 2.0 * zeta * k
