r"""Time-domain response of the plain viscoelastic half-plane of particles to a pulse load (Fig. 9's reference).

u(t) at chosen particles for a load F(t)·d at one particle is the inverse Laplace transform of

    ũ(s) = g_u(s)[receiver, :, source] · d · F̃(s)

(:func:`hexbem.laplace.halfplane_response`: the Green's displacements of :mod:`hexbem.greens`
times the load transform, e.g. :meth:`hexbem.loads.Pulse.laplace`). Everything is dimensionless
(hexbem.conventions §1). This is the reference curve of the paper's Fig. 9 and of the solver's linear
validation: the BKV lattice with the boundary method must reproduce it.

A sine pulse A sin(Ωt) on [0, T] is inverted as two smooth parts,
u = L⁻¹[g_u d A Ω/(s²+Ω²)](t) − H(t − T) L⁻¹[g_u d A (Ω cos ΩT + s sin ΩT)/(s²+Ω²)](t − T),
because the pulse's end is a kink (F' jumps) that inside a de Hoog period would make the Padé
acceleration converge only algebraically (measured: 4e-7 with M = 144 against 1e-10 split). Other
loads are inverted directly from ``pulse.laplace``.

Method: de Hoog on the Bromwich line (:func:`hexbem.ilt.dehoog_adaptive`, ``algorithm="toeplitz"``)
with the windows and M rule of the kernels (:func:`hexbem.kernel.window_edges`: ratio 4 up to
t = 64, then 2; M = max(64, ceil(0.57 T)), raised ×1.5 per window until the estimate meets ``tol``).
g_u(s) is singular on the same spectral arcs as β(s) (through s = 0, Re s ≈ −ζ(Im s)²), which rules
out Talbot contours over long ranges; the pulse's transform contains e^{−sT} (T = its duration),
which is harmless on the Bromwich line (|e^{−sT}| = e^{−γT} ≤ 1). The estimate is de Hoog's (M against M − M/8 and M − M/4 from the same
samples, aliasing, rounding), relative to max|u| over all receivers, components and times.

Measured (tests/test_halfplane.py): against a fixed big lattice (modal superposition, exact until
its edge reflections return) ≤ 1e-10 of max|u| on t ≤ 30, well inside the estimate.

>>> from hexbem.loads import Pulse
>>> r = time_response((0, 0), (0.0, 1.0), Pulse(amplitude=1.0), [(0, 0)], [2.0, 4.0], tol=1e-8)
>>> r.values.shape, bool(r.values[1, 0, 1] > 0), bool(r.params["estimate"] < 1e-8)
((2, 1, 2), True, True)
"""

from __future__ import annotations

import math
import time as _time
from types import MappingProxyType

import numpy as np

from . import greens as gr
from . import ilt
from .kernel import DEFAULT_OPTIONS, window_edges
from .laplace import halfplane_response

__all__ = ["time_response", "time_response_for_case"]

#: Options of :func:`time_response` and their defaults (those of the kernels, plus ``green_tol``).
OPTIONS = MappingProxyType({
    **{k: DEFAULT_OPTIONS[k] for k in ("M", "M_per_T", "M_max", "growth", "gamma_T", "T_factor",
                                         "ratio_early", "ratio_late", "t_switch")},
    "green_tol": 1e-12,
})


def time_response(source, direction, pulse, receivers, t, zeta: float | None = None, tol: float = 1e-10,
                  method: str = "dehoog", progress=None, medium=None, **options) -> ilt.InverseResult:
    """Displacement history of ``receivers`` for the load ``pulse(t)·direction`` at ``source``.

    Parameters
    ----------
    source : (m, n) of the loaded particle (any half-plane particle).
    direction : (x, z) of the load (z into the medium), used as given (not normalised).
    pulse : a :class:`hexbem.loads.Pulse` (dimensionless amplitude), or any object with a vectorised
        ``laplace(s)``.
    receivers : particles (m, n) whose displacement is returned.
    t : 1-D array of positive times (u(0) = 0 from rest).
    zeta : damping ratio of the half-plane (default 0.2).
    medium : a layered medium (:class:`hexbem.layers.Layering`) instead of the half-plane; ζ is then its
        (leave ``zeta`` out). The Bromwich line (Re s > 0) is where its Green's function is defined.
    tol : requested accuracy relative to max|u| (over receivers, components, times); windows are
        refined until the estimate meets it or stops improving (the floor is about 1e-10).
        ``params["reached"]`` says whether it was met; nothing is refused here.
    method : "dehoog" (Talbot cannot serve the singular arc through s = 0 over long ranges).
    progress : optional ``progress(done, total)`` per batch of nodes.
    options : see :data:`OPTIONS`; ``green_tol`` is the quadrature tolerance of g_u(s).

    Returns
    -------
    InverseResult
        ``values`` and ``error`` of shape (len(t), len(receivers), 2), components (x, z);
        ``params``: ``estimate`` (max error / max|u|), ``reached``, ``tol``, ``scale`` (max|u|),
        ``nodes``, ``wall_time``, and under ``parts`` those of :func:`hexbem.ilt.dehoog_adaptive`
        for each inverted part.
    """
    if method != "dehoog":
        raise ValueError(f"method must be 'dehoog' (Talbot cannot serve beta's or g_u's singular arc "
                         f"through s = 0 over long ranges), got {method!r}")
    unknown = set(options) - set(OPTIONS)
    if unknown:
        raise ValueError(f"unknown option(s) {sorted(unknown)}; valid: {sorted(OPTIONS)}")
    opts = dict(OPTIONS)
    opts.update(options)
    layering, z = gr.check_medium(medium, zeta)
    zeta_g = None if layering is not None else z
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError("t must be a 1-D array of positive finite times")
    receivers = [tuple(int(v) for v in p) for p in np.asarray(receivers, dtype=np.int64).reshape(-1, 2)]
    load = getattr(pulse, "laplace", None)
    if not callable(load):
        raise ValueError("pulse must have a vectorised laplace(s) method, e.g. hexbem.loads.Pulse")
    green_tol = float(opts["green_tol"])
    t0 = _time.perf_counter()
    M0, per_T = int(opts["M"]), float(opts["M_per_T"])
    counter = {"done": 0, "total": 0, "parts": {}}

    def invert(F, times, part):
        def prog(done, total):
            counter["parts"][part] = (done, total)
            if progress is not None:
                progress(sum(d for d, _ in counter["parts"].values()),
                         sum(n for _, n in counter["parts"].values()))
        edges = window_edges(float(times.min()), float(times.max()), opts["ratio_early"], opts["ratio_late"],
                             opts["t_switch"])
        return ilt.dehoog_adaptive(
            F, times, tol=float(tol), M=lambda T: max(M0, int(math.ceil(per_T * T))),
            M_max=int(opts["M_max"]), growth=float(opts["growth"]), progress=prog, batch=16, edges=edges,
            T_factor=float(opts["T_factor"]), gamma_T=float(opts["gamma_T"]), algorithm="toeplitz")

    split = _sine_split(pulse)
    if split is None:
        def F(s):
            return halfplane_response(s, source, direction, load, receivers, zeta=zeta_g, tol=green_tol,
                                      medium=layering)

        res = invert(F, t, "u")
        values, error, parts = res.values, res.error, {"u": res.params}
    else:
        # F(t) = A sin(Ωt) H(t) − H(t − T) A sin(Ω(t − T) + ΩT): two smooth originals, the second
        # delayed. Inverting e^{−sT}F̃₂ as one would put the pulse end's kink (a jump of F') inside
        # de Hoog's period, where the Padé acceleration converges only algebraically.
        F1, F2, T_p = split

        def green(s):
            return halfplane_response(s, source, direction, None, receivers, zeta=zeta_g, tol=green_tol,
                                      medium=layering)

        r1 = invert(lambda s: green(s) * F1(s)[:, None, None], t, "u1")
        values, error = r1.values.copy(), r1.error.copy()
        parts = {"u1": r1.params}
        late = t > T_p
        if np.any(late):
            r2 = invert(lambda s: green(s) * F2(s)[:, None, None], t[late] - T_p, "u2")
            values[late] -= r2.values
            error[late] += r2.error
            parts["u2"] = r2.params
    peak = float(np.abs(values).max())
    estimate = float(error.max()) / (peak if peak > 0 else 1.0)
    params = {
        "estimate": estimate, "reached": bool(estimate <= tol), "tol": float(tol), "scale": peak,
        "parts": parts, "nodes": sum(int(p["nodes"]) for p in parts.values()),
        "wall_time": _time.perf_counter() - t0, "zeta": z, "source": tuple(source),
        "direction": tuple(float(v) for v in direction), "receivers": tuple(receivers), "options": opts,
    }
    return ilt.InverseResult(t=t, values=values, error=error, method="dehoog",
                             params=MappingProxyType(params))


def _sine_split(pulse):
    """(F̃₁, F̃₂, T) with F̃ = F̃₁ − e^{−sT} F̃₂ for a :class:`hexbem.loads.Pulse` sine; else None."""
    from .loads import Pulse

    if not isinstance(pulse, Pulse) or pulse.shape != "sine":
        return None
    A, W, T = pulse.amplitude, pulse.frequency, pulse.duration
    c, s_ = math.cos(W * T), math.sin(W * T)

    def F1(s):
        return A * W / (s * s + W * W)

    def F2(s):
        return A * (W * c + s * s_) / (s * s + W * W)

    return F1, F2, T


def time_response_for_case(case, receivers=None, t=None, progress=None, **options) -> ilt.InverseResult:
    """:func:`time_response` for a case's load, medium and receivers.

    Defaults: ``receivers = case.output.receivers``, ``t = output_interval, 2·output_interval, …,
    case.time.end`` (dimensionless), the case's load particle, direction and pulse, ζ =
    ``case.medium.damping_ratio`` (or the case's layered medium, ``case.layering``), tol = 1e-10 (so that u is accurate to ≤ 1e-8 of max|u| with a
    margin; the estimate says what was reached).
    """
    if receivers is None:
        receivers = case.output.receivers
    if t is None:
        dt = case.time.output_interval
        t = dt * np.arange(1, int(math.floor(case.time.end / dt + 1e-9)) + 1)
    if case.layering is not None:
        return time_response(case.load.particle, case.load.direction, case.pulse(), receivers, t,
                             medium=case.layering, progress=progress, **options)
    return time_response(case.load.particle, case.load.direction, case.pulse(), receivers, t,
                         zeta=case.medium.damping_ratio, progress=progress, **options)
