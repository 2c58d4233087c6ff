"""Time integration of a :class:`~hexbem.model.LatticeDAE` with SUNDIALS IDA (scikit-sundae).

The solver owns the element states and IDA; the model owns the equations. At every root of the
event functions the fired elements switch state (:func:`hexbem.rheology.apply_roots`), the event is
logged, and IDA is re-initialised with a consistent ẏ computed from the model. Energies are
integrated as five extra quadrature variables (load work, viscous, Bingham and friction
dissipation, and the work done on the far field), so that the energy balance is a check and not a
by-product of output sampling.

IDA steps one internal step at a time (every accepted step enters the far field's history) and stops only
at the load's kinks and the end. The output times are read from IDA's interpolating polynomial over the
step that passed them (of the order of the method, so within IDA's own local error); in a step that ended
at a root, from the cubic Hermite interpolant of its end points. Outputs therefore do not change the
integration (beyond IDA's step cap, the largest output spacing, kept from before). Landing on each of them
(IDA's tstop, as hexbem did before) cut the steps into slivers and changed c_j at every output, and cost
1.9× the steps and 5× the Jacobians (nonlinear-N12-2MN to t = 200).

IDA's Newton iterations are solved either by SUNDIALS' SuperLU_MT on the full sparse Jacobian, or by IDA's
GMRES preconditioned with the exact LU of the Jacobian reduced to the displacements (:mod:`hexbem.linsolve`),
the faster from N = 8 on (:data:`LINEAR_SOLVERS`, :data:`REDUCED_MIN_FREE`).

Pitfalls designed around (PRACTICE.md): event functions are evaluated from the (t, y, ẏ) IDA
passes, never from a residual cache; impossible transitions are held at a constant; event
bookkeeping on the IDA object is not carried across roots (a new object is made after each one); SuperLU_MT's OpenMP spin-wait is avoided by ``OMP_WAIT_POLICY=PASSIVE``,
set by the CLI and tests before the library loads.
"""

from __future__ import annotations

import time as _time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from . import rheology as rh
from .linsolve import Reduction
from .model import LockError

#: IDA's first step after a state switch, as a fraction of the last full step before it. IDA's own
#: estimate starts far too small after a root and then needs ~25 Jacobians per event to grow the step
#: back; a quarter of the last step (error-tested like any other) halved the Jacobians and cut the
#: steps by a fifth on nonlinear-N8-2MN to t = 20 (70 events), with the same events.
FIRST_STEP_FRACTION = 0.25

#: IDA's linear solvers (:func:`integrate`): "reduced" is GMRES preconditioned by the exact LU of the Jacobian
#: reduced to the displacements (:mod:`hexbem.linsolve`); "superlu" is SUNDIALS' SuperLU_MT on the full Jacobian;
#: "auto" is "reduced" from :data:`REDUCED_MIN_FREE` free particles on, "superlu" below.
LINEAR_SOLVERS = ("auto", "reduced", "superlu")

#: "auto" takes the reduced solver from this many free particles on. Its Python work per Newton iteration
#: (two preconditioner solves, the products) is fixed while the LU it saves grows with the lattice. Measured
#: at 1434fca to t = 200, each pair in one sitting (validation/bench_scale.py --linear-solver):
#: nonlinear-N12-2MN (247 free) reduced 28.4 s / superlu 32.7 s, nonlinear-N24-2MN (925) 85.1 s / 159.1 s;
#: and at d41d2cd (the reduced matrix assembled without sparse products), nonlinear-N8-2MN (117 free) to
#: t = 100 in the order superlu, reduced, reduced, superlu: 15.8, 13.1, 15.7, 17.4 s (1220 LUs against
#: 2223), and its Γ-fixed near field to t = 200 74.6 s (superlu) / 76.4 s (reduced).
REDUCED_MIN_FREE = 100

#: With the "reduced" solver, IDA's request for a new Jacobian is met by the last Jacobian and its LU while
#: IDA's c_j is within this fraction of the c_j they were made for: GMRES's products take them at the current
#: c_j (J_y + c_j J_ẏ, still IDA's modified Newton, with a Jacobian as fresh as IDA's own), and the LU
#: preconditions them. Measured on nonlinear-N24-2MN to t = 50 (re-assembling at every request, only the LU
#: kept): 0 (an LU per request) 1324 LUs and 8294 GMRES iterations; 0.6: 744 LUs, 8739 iterations, the same
#: 52 events; 1.5: GMRES stops converging within its 5 iterations and IDA takes 5× the steps. On
#: nonlinear-N48-2MN to t = 200 (at 1434fca): 0.6, 2083 LUs and an energy residual of 1.9e-6; 0 or 0.25 (IDA's
#: own rule then asks for every LU), 4005 LUs and 5.7e-7, the same 52 events. The reuse costs accuracy at the
#: 1e-6 level only, within what rtol 1e-8 asks (README "Scale").
REFACTOR_CJ = 0.6

#: Order of the quadrature variables appended to the state.
QUADRATURES = ("work_input", "dissipated_viscous", "dissipated_bingham", "dissipated_friction", "radiated")


class SimulationError(RuntimeError):
    """The integration could not continue (solver failure or an event storm); the partial result is kept."""


@dataclass
class History:
    """What a run produced, sampled at the output times reached (possibly fewer than asked for)."""

    time: list = field(default_factory=list)
    y: list = field(default_factory=list)
    state: list = field(default_factory=list)
    d_lock: list = field(default_factory=list)
    event_time: list = field(default_factory=list)
    event_element: list = field(default_factory=list)
    event_from: list = field(default_factory=list)
    event_to: list = field(default_factory=list)
    lock_dissipated: float = 0.0
    lock_dissipated_at: list = field(default_factory=list)
    complete: bool = False
    message: str = ""
    stats: dict = field(default_factory=dict)


def _hermite(t0, y0, yp0, t1, y1, yp1, t):
    """The cubic Hermite interpolant of (y, ẏ) at t0 and t1, at t0 ≤ t ≤ t1."""
    h = t1 - t0
    s = (t - t0) / h
    h00, h10, h01, h11 = (1 + 2 * s) * (1 - s) ** 2, s * (1 - s) ** 2, s * s * (3 - 2 * s), s * s * (s - 1)
    return h00 * y0 + h10 * h * yp0 + h01 * y1 + h11 * h * yp1


def _events_storm(times: list, window: float, limit: int) -> bool:
    """True when more than ``limit`` events fell within the last ``window`` of time (a Zeno sequence)."""
    if len(times) <= limit:
        return False
    return times[-1] - times[-1 - limit] < window


def integrate(dae, t_out, *, rtol=1e-8, atol=1e-12, max_events=100000, stops=(), progress=None,
              storm_window=1e-6, storm_limit=200, max_rounds=None, linear_solver="auto") -> History:
    """Integrate ``dae`` from rest at t = 0 and sample it at the times ``t_out`` (increasing, > 0).

    Parameters
    ----------
    stops : times where IDA is stopped and restarted (the load's kinks, e.g. the pulse end). A restart
        changes nothing but IDA's history: the element modes there follow from the event functions
        alone (:func:`switch`), so extra stops leave the results unchanged to the integration error.
    progress : a callable ``progress(t, n_events)`` called after every output time, or None.
    storm_window, storm_limit : an event storm (more than ``storm_limit`` events within
        ``storm_window`` of simulated time) stops the run with a :class:`SimulationError` message.
    max_rounds : at most this many rounds of transitions at one instant (default 3 B + 10).
    linear_solver : one of :data:`LINEAR_SOLVERS`, how IDA's Newton iterations are solved; both solve
        the same equations to IDA's tolerances.

    Returns a :class:`History`; on failure or Ctrl-C it holds what was computed, with
    ``complete = False`` and the reason in ``message``.
    """
    from sksundae.ida import IDA, IDAJacTimes, IDAPrecond

    if linear_solver not in LINEAR_SOLVERS:
        raise ValueError(f"linear_solver must be one of {LINEAR_SOLVERS}, got {linear_solver!r}")
    if linear_solver == "auto":
        linear_solver = "reduced" if dae.n_free >= REDUCED_MIN_FREE else "superlu"
    B = dae.n_nonlinear
    n_dae = dae.size
    n_q = len(QUADRATURES)
    modes = rh.Modes.initial(dae.params)
    hist = History()
    counters = {"residuals": 0, "jacobians": 0, "factorizations": 0, "linear_iterations": 0, "events": 0,
                "steps": 0, "restarts": 0}
    max_rounds = 3 * B + 10 if max_rounds is None else max_rounds

    def resfn(t, y, yp, res):
        counters["residuals"] += 1
        yd, ypd = y[:n_dae], yp[:n_dae]
        res[:n_dae], g = dae.residual_and_interface(t, yd, ypd, modes)
        p_in, visc, bing, fric = dae.powers(t, yd, ypd, modes)
        p_rad = 0.0 if g is None else dae.power_into_far_field(g, yd)
        res[n_dae:] = yp[n_dae:] - np.array([p_in, visc, bing, fric, p_rad])

    dae_pattern = dae.sparsity()
    pattern = sp.block_diag([dae_pattern, sp.identity(n_q)], format="csc")
    nnz_dae = dae_pattern.nnz

    def jacfn(t, y, yp, res, cj, JJ):
        counters["jacobians"] += 1
        counters["factorizations"] += 1
        out = np.empty(nnz_dae)
        dae.jacobian_values(t, y[:n_dae], yp[:n_dae], cj, modes, out)
        JJ[:nnz_dae] = out
        # The quadratures do not feed back; their rows' dependence on y is left out of the Newton matrix.
        JJ[nnz_dae:] = cj

    # The "reduced" linear solver: IDA's GMRES with the products of the Jacobian at the current c_j (without
    # the far field's O(h) current-step term, as jacfn) and, as preconditioner, the LU of the Jacobian reduced
    # to the displacements (exact at its own c_j, so GMRES then converges in one iteration).
    reduction = Reduction.from_pattern(dae_pattern, dae.n_free, dae.n_nonlinear) \
        if linear_solver == "reduced" else None
    lin = {"factor": None}

    def on_pattern(data):
        return sp.csc_matrix((data, dae_pattern.indices, dae_pattern.indptr), shape=dae_pattern.shape)

    def psetup(t, y, yp, res, cj):
        factor = lin["factor"]
        if factor is not None and abs(cj / factor.cj - 1.0) <= REFACTOR_CJ:
            return
        counters["jacobians"] += 1
        counters["factorizations"] += 1
        jy, jyp = dae.jacobian_parts(t, y[:n_dae], yp[:n_dae], modes)
        lin["jy"], lin["jyp"] = on_pattern(jy), on_pattern(jyp)
        lin["factor"] = reduction.factor(jy + cj * jyp, cj)

    def psolve(t, y, yp, res, r, z, cj, delta):
        counters["linear_iterations"] += 1
        z[:n_dae] = lin["factor"].solve(r[:n_dae])
        z[n_dae:] = r[n_dae:] / cj

    def jtimes(t, y, yp, res, v, Jv, cj):
        vd = v[:n_dae]
        Jv[:n_dae] = lin["jy"] @ vd + cj * (lin["jyp"] @ vd)
        Jv[n_dae:] = cj * v[n_dae:]

    def eventsfn(t, y, yp, events):
        events[:] = dae.events(t, y[:n_dae], yp[:n_dae], modes) if B else 1.0

    # IDA's steps never exceed the largest output spacing, as when it landed on every output time. A precaution,
    # not a measured need: the far field's product integration (g linear over a step, second order in h) is
    # outside IDA's error test. Measured: no change on the N = 2 half-plane drift test; on nonlinear-N12-2MN
    # 4122 steps with the cap against 4499 without, inside the counts' rounding spread.
    max_step = float(np.diff(np.concatenate([[0.0], t_out])).max())
    n_events = max(3 * B, 1)
    eventsfn.direction = rh.event_directions(B) if B else np.array([0])
    eventsfn.terminal = [False] * n_events

    def new_solver(first_step=0.0):
        # A fresh IDA object after every root: scikit-sundae keeps a copy of y and ẏ for every root on
        # the object and copies that whole log into every step's result, which made long runs with many
        # events slow and memory-hungry (measured: 85 kB per step at 5000 equations and 20 events).
        with warnings.catch_warnings():
            # scikit-sundae warns that its own sparse finite-difference Jacobian is unused: we give jacfn.
            warnings.filterwarnings("ignore", message="Custom sparse Jacobian approximation")
            common = dict(eventsfn=eventsfn, num_events=n_events, rtol=rtol, atol=atol, max_num_steps=100000,
                          max_step=max_step, first_step=first_step)
            if linear_solver == "superlu":
                return IDA(resfn, jacfn=jacfn, linsolver="sparse", sparsity=pattern, **common)
            # The element states changed: the last LU is of another Jacobian.
            lin["factor"] = None
            return IDA(resfn, linsolver="gmres", precond=IDAPrecond(psetup, psolve),
                       jactimes=IDAJacTimes(None, jtimes), **common)

    def consistent(t, y):
        y = y.copy()
        y[:n_dae], yp_d = dae.consistent(t, y[:n_dae], modes)
        yp = np.zeros_like(y)
        yp[:n_dae] = yp_d
        p_in, visc, bing, fric = dae.powers(t, y[:n_dae], yp_d, modes)
        yp[n_dae:] = [p_in, visc, bing, fric, dae.radiated_power(t, y[:n_dae], yp_d, modes)]
        return y, yp

    boundary = dae.boundary

    def accept(t, y, yp):
        # Every accepted step (and every root and restart point) enters the far field's history.
        if boundary is not None:
            boundary.history.accept(t, dae.interface_force(t, y[:n_dae], yp[:n_dae], modes))

    def log(t, switch):
        for idx, old, new in zip(switch.index, switch.old_state, switch.new_state):
            hist.event_time.append(t)
            hist.event_element.append(int(idx))
            hist.event_from.append(int(old))
            hist.event_to.append(int(new))
        counters["events"] = len(hist.event_time)

    def switch(t, y, rootinfo):
        """Apply the transitions that fired at t, then every one they make due, until none is.

        One rule at roots and restarts: IDA's fired slots first; then, after the impact of any rigid lock
        that began (a velocity jump) and the consistent ẏ and contact forces, the slots that stand past
        their root (:func:`hexbem.rheology.due_rootinfo`). Every switch is logged as an event.
        """
        rootinfo = np.asarray(rootinfo)
        for _ in range(max_rounds):
            opened = np.zeros(B, int)      # locks an impact opens (one-sided impact law): released next
            if rootinfo.any():
                e, edot, epsB, d = dae.element_kinematics(y[:n_dae])
                sw = rh.apply_roots(modes.state, modes.sigma, rootinfo, e, edot, epsB, d, dae.params,
                                    hysteresis=dae.hysteresis, d_lock=modes.d_lock)
                modes.state[:], modes.sigma[:], modes.d_lock[:] = sw.state, sw.sigma, sw.d_lock
                log(t, sw)
                hist.lock_dissipated += float(sw.dissipated.sum())
                if dae.params.rigid and np.any((sw.new_state == rh.LOCK) & (sw.old_state != rh.LOCK)):
                    y[:n_dae], lost, released = dae.impact(y[:n_dae], modes)
                    hist.lock_dissipated += lost
                    opened[released] = 1
                hist.lock_dissipated_at.append((t, hist.lock_dissipated))
                if counters["events"] > max_events:
                    raise SimulationError(f"more than max_events = {max_events} state events by t = {t:.6g}")
                if _events_storm(hist.event_time, storm_window, storm_limit):
                    raise SimulationError(f"event storm at t = {t:.6g}: more than {storm_limit} events within "
                                          f"{storm_window:g} (chattering elements "
                                          f"{sorted(set(hist.event_element[-storm_limit:]))[:8]})")
            y, yp = consistent(t, y)
            if not B:
                return y, yp
            rootinfo = rh.due_rootinfo(dae.events(t, y[:n_dae], yp[:n_dae], modes))
            rootinfo.reshape(B, rh.N_SLOTS)[:, 0] |= opened
            if not rootinfo.any():
                return y, yp
        raise SimulationError(f"the transitions at t = {t:.6g} did not settle in {max_rounds} rounds")

    y = np.zeros(n_dae + n_q)
    t = 0.0
    if boundary is not None:
        boundary.history.accept(0.0, np.zeros(2 * len(boundary.gamma)))
    h_last = 0.0
    wall = _time.perf_counter()
    stops = sorted(s for s in stops if 0 < s < t_out[-1])
    k = 0
    try:
        y, yp_cur = switch(t, y, np.zeros(3 * B, int))
        solver = new_solver()
        solver.init_step(t, y, yp_cur)

        interpolated = False

        def record(t_k, y_k):
            nonlocal k
            hist.time.append(t_k)
            hist.y.append(y_k)
            hist.state.append(modes.state.copy())
            hist.d_lock.append(modes.d_lock.copy())
            k += 1
            if progress is not None:
                progress(t_k, counters["events"])

        def record_passed(t_now, before_switch, root=None):
            """Record the output times that the last step (t_prev, t_now] passed (before a switch at t_now:
            those before it): from IDA's interpolant over that step (IDA_NORMAL with tout behind IDA's t returns
            y(tout) without a step); in a step that ended at a root, which IDA must not be asked about again
            (its root search would restart), from the cubic Hermite interpolant of (y, ẏ) at the step's ends,
            ``root`` = (y, ẏ) at the root."""
            nonlocal interpolated
            while k < len(t_out) and (t_out[k] < t_now * (1 - 1e-14) - 1e-14 if before_switch
                                      else t_out[k] <= t_now * (1 + 1e-14) + 1e-14):
                if abs(t_out[k] - t_now) <= 1e-12 * max(1.0, t_now):
                    record(t_out[k], y.copy())
                elif root is not None:
                    record(t_out[k], _hermite(t_prev, y_prev, yp_prev, t_now, *root, t_out[k]))
                else:
                    out_k = solver.step(float(t_out[k]), method="normal")
                    interpolated = True
                    record(t_out[k], np.array(np.atleast_2d(out_k.y)[0]))

        while k < len(t_out):
            stop = next((s for s in stops if s > t * (1 + 1e-14) + 1e-14), None)
            tstop = t_out[-1] if stop is None else stop
            # One internal step at a time: the far field's history needs every accepted step. IDA stops only at
            # the load's kinks and the end; the output times are interpolated (record_passed), because landing
            # on each of them cut IDA's steps into slivers and changed c_j at every output: measured on
            # nonlinear-N12-2MN to t = 200, 7854 steps and 1754 Jacobians then, 4122 and 334 now.
            out = solver.step(tstop, method="onestep", tstop=tstop)
            if out.status < 0:
                raise SimulationError(f"IDA failed at t = {float(np.atleast_1d(out.t)[0]):.6g}: {out.message}")
            t_new = float(np.atleast_1d(out.t)[0])
            if out.status == 0 and t_new <= t:
                if interpolated:
                    interpolated = False
                    continue    # IDA returns its last step once more after an interpolated output: no new step
                # A step that does not advance t: IDA's steps have shrunk below t's rounding (it creeps up to a
                # point past which the residual fails, e.g. NaN), and it would go on to max_num_steps.
                raise SimulationError(f"IDA failed at t = {t:.6g}: its steps no longer advance t (step size below "
                                      "the rounding of t)")
            interpolated = False
            if out.status != 2 and t_new > t:
                h_last = t_new - t          # the last full step (a root cuts its step short)
            t_prev, y_prev, yp_prev = t, y, yp_cur
            t = t_new
            y = np.array(np.atleast_2d(out.y)[0])
            yp_cur = np.array(np.atleast_2d(out.yp)[0])
            counters["steps"] += 1
            accept(t, y, yp_cur)
            at_stop = stop is not None and abs(t - stop) <= 1e-12 * max(1.0, stop)
            if out.status == 2 or at_stop:
                # A root, or a stop at a kink of the load: the outputs before it, then switch what is due and
                # restart IDA there.
                record_passed(t, before_switch=True, root=(y, yp_cur) if out.status == 2 else None)
                y, yp_new = switch(t, y, out.i_events[-1] if out.status == 2 else np.zeros(3 * B, int))
                counters["restarts"] += out.status != 2
                accept(t, y, yp_new)
                solver = new_solver(FIRST_STEP_FRACTION * h_last)
                solver.init_step(t, y, yp_new)
                yp_cur = yp_new
            record_passed(t, before_switch=False)
        hist.complete = True
        hist.message = f"completed t = {t_out[-1]:g}"
    except (SimulationError, LockError) as exc:
        hist.message = str(exc)
    except KeyboardInterrupt:
        hist.message = f"interrupted by the user at t = {t:.6g}"
    hist.stats = {"steps": counters["steps"], "residual_evaluations": counters["residuals"],
                  "jacobian_evaluations": counters["jacobians"], "factorizations": counters["factorizations"],
                  "linear_iterations": counters["linear_iterations"], "events": counters["events"],
                  "restarts": counters["restarts"],
                  "wall_time_s": _time.perf_counter() - wall}
    return hist
