"""The validation report's figures (the paper's Figs. 7–9 and 11–14, and the convergence study).

Every function is pure: arrays (or results Datasets) in, a :class:`Plot` out — a
:class:`matplotlib.figure.Figure` and a caption that says what agreement to look for. Nothing is
written; :func:`hexbem.plots.save_figure` writes a figure atomically. Axes are dimensionless
(hexbem.conventions §1) with the SI value on a secondary axis when a :class:`~hexbem.units.Medium` is
given: time in ms, displacement in mm, frequency in rad/s, Laplace-domain displacement in m·s,
Laplace-domain force in N·s, energy in kJ.

Differences are shown as |a − b| / max|b| (the reference's own maximum over the curve, per
component), on a log scale.

>>> import numpy as np
>>> t = np.linspace(0.0, 10.0, 101)
>>> u = np.stack([np.sin(t), np.cos(t)], axis=1)
>>> p = fig9_time(t, {"reference": (t, u), "test": (t, u + 1e-9)}, reference="reference", receiver=(8, 4))
>>> len(p.figure.axes) >= 3, "reference" in p.caption
(True, True)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from matplotlib.figure import Figure

#: Smallest value drawn on a log-scale difference panel (exact zeros would vanish from the plot).
FLOOR = 1e-17

#: Colours of the paper's Figs. 11–12 (N small / N large at 1 MN and 2 MN).
NONLINEAR_STYLES = (
    {"color": "tab:blue", "ls": "-"}, {"color": "lightskyblue", "ls": "--"},
    {"color": "tab:red", "ls": "-"}, {"color": "darkgoldenrod", "ls": "--"},
)
PART_STYLES = {"Re": "tab:blue", "Im": "tab:orange", "|·|": "k"}
EVENT_COLOURS = {1: ("tab:blue", "slip events"), 2: ("tab:red", "lock events"),
                 3: ("tab:purple", "slip and lock events")}


class Plot(NamedTuple):
    """A figure and its caption (Markdown, one paragraph)."""

    figure: Figure
    caption: str


# --- helpers --------------------------------------------------------------------------------------

def _scales(medium):
    if medium is None:
        return None
    return {q: medium.scale(q) for q in ("time", "length", "force", "energy", "frequency")}


def _secondary_time(ax, sc):
    if sc:
        f = sc["time"] * 1e3
        ax.secondary_xaxis("top", functions=(lambda v: v * f, lambda v: v / f)).set_xlabel("t (ms)")


def _secondary_y(ax, factor, label):
    if factor:
        ax.secondary_yaxis("right", functions=(lambda v: v * factor, lambda v: v / factor)).set_ylabel(label)


def _secondary_omega(ax, sc):
    if sc:
        f = sc["frequency"]
        ax.secondary_xaxis("top", functions=(lambda v: v * f, lambda v: v / f)).set_xlabel("Ω ω0 (rad/s)")


def relative_difference(a, b, axis=0):
    """|a − b| / max|b| along ``axis`` (the reference ``b``'s maximum), floored at :data:`FLOOR`.

    >>> relative_difference(np.array([1.0, 2.5]), np.array([1.0, 2.0])).tolist()
    [1e-17, 0.25]
    """
    a, b = np.asarray(a), np.asarray(b)
    scale = np.abs(b).max(axis=axis, keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    return np.maximum(np.abs(a - b) / scale, FLOOR)


def direction(u_z: float) -> str:
    """The vertical sense of a displacement: z points into the medium, so u_z < 0 is "upwards" (towards the
    free surface) and u_z > 0 "downwards".

    >>> direction(-0.1), direction(0.14), direction(0.0)
    ('upwards', 'downwards', 'not displaced vertically')
    """
    u_z = float(u_z)
    return "upwards" if u_z < 0 else "downwards" if u_z > 0 else "not displaced vertically"


def tail_mean(t, values, fraction: float = 0.1) -> np.ndarray:
    """Mean of ``values`` (along axis 0) over the last ``fraction`` of the time span ``t[0]..t[-1]``: a
    permanent offset keeps its sign there, an oscillation about zero averages out.

    >>> t = np.linspace(0.0, 10.0, 101)
    >>> float(tail_mean(t, np.where(t >= 9.0, 2.0, 0.0)))
    2.0
    """
    t, values = np.asarray(t, float), np.asarray(values, float)
    start = t[-1] - fraction * (t[-1] - t[0])
    return values[t >= start - 1e-12 * max(1.0, abs(start))].mean(axis=0)


def _length(v: float, metres_per_unit=None) -> str:
    """A displacement in ℓ, and in mm when the length unit (the spacing ℓ in m) is known."""
    s = f"{float(v):+.3g} ℓ"
    return s + (f" ({float(v) * metres_per_unit * 1e3:+.3g} mm)" if metres_per_unit else "")


def _met(value: float, target: float) -> str:
    return "met" if np.isfinite(value) and value <= target else "**not met**"


def _l2(a, b) -> float:
    """‖a − b‖₂ / ‖b‖₂ over the rows finite in both."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    keep = np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1) if a.ndim > 1 else np.isfinite(a + b)
    den = np.linalg.norm(b[keep])
    return float(np.linalg.norm((a - b)[keep]) / den) if den > 0 else float("nan")


def _on_grid(t_ref, t, values):
    """``values`` (len(t), 2) on the times ``t_ref`` (exact match where the grids agree, else linear)."""
    t, values, t_ref = np.asarray(t), np.asarray(values), np.asarray(t_ref)
    if len(t) == len(t_ref) and np.allclose(t, t_ref, rtol=0, atol=1e-9):
        return values
    return np.stack([np.interp(t_ref, t, values[:, c], left=np.nan, right=np.nan)
                     for c in range(values.shape[1])], axis=1)


def _new(rows, cols=1, size=(9.0, 3.2)):
    fig = Figure(figsize=(size[0], size[1] * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


# --- Figs. 7 and 8: the Laplace domain ------------------------------------------------------------

def _parts(ax, omega, values, ls, label, lw=1.4):
    for part, f in (("Re", np.real), ("Im", np.imag), ("|·|", np.abs)):
        ax.plot(omega, f(values), ls=ls, color=PART_STYLES[part], lw=lw, label=f"{part} {label}")


def fig7_laplace(omega, pulse, u_half, u_bkv, receiver=(0, 0), medium=None, N=None) -> Plot:
    """Fig. 7: (a) the pulse F̃(iΩ); (b) ũ_z at ``receiver`` (the loaded particle): half-plane (solid)
    against the BKV system with the boundary (dashed); (c) their relative difference.

    ``pulse`` (n,), ``u_half`` and ``u_bkv`` (n,) complex, at s = iΩ for Ω = ``omega`` (dimensionless).
    """
    sc = _scales(medium)
    fig, axes = _new(3)
    a, b, c = axes[:, 0]
    _parts(a, omega, pulse, "-", "F̃")
    a.set_ylabel("F̃(iΩ) / (M ω0 ℓ)")
    a.set_title("(a) pulse load in the Laplace domain, s = iΩ")
    _secondary_y(a, sc and sc["force"] * sc["time"], "F̃ (N s)")
    _parts(b, omega, u_half, "-", "half-plane")
    _parts(b, omega, u_bkv, "--", f"BKV + boundary{f' (N = {N})' if N else ''}", lw=2.0)
    b.set_ylabel(f"ũ_z{tuple(receiver)} / (ℓ/ω0)")
    b.set_title(f"(b) vertical displacement of particle {tuple(receiver)}")
    _secondary_y(b, sc and sc["length"] * sc["time"], "ũ_z (m s)")
    c.semilogy(omega, relative_difference(u_bkv, u_half), color="k", label="|ũ_BKV − ũ_half| / max|ũ_half|")
    c.axhline(1e-10, color="tab:red", ls=":", label="target 1e-10")
    c.set_ylabel("relative difference")
    c.set_title("(c) difference")
    for ax in (a, b, c):
        ax.set_xlabel("Ω (units of ω0)")
        ax.legend(fontsize=7, ncol=2, loc="best")
        ax.grid(alpha=0.3)
    _secondary_omega(a, sc)
    worst = float(np.max(relative_difference(u_bkv, u_half)))
    caption = (f"**Fig. 7.** (a) The single-sine pulse in the Laplace domain at s = iΩ (real part, imaginary part, "
               f"modulus). (b) The vertical Laplace-domain displacement of the loaded particle {tuple(receiver)}: "
               f"the half-plane's Green's displacement (solid) and the BKV near field closed by the boundary "
               f"equation (44) (dashed). Look for: the dashed curves lie on the solid ones, and (c) the relative "
               f"difference stays at rounding level (≤ 1e-10) over the whole band — the near field plus the far "
               f"field is exactly the half-plane (hexbem.conventions §3). Here: max difference {worst:.1e}, target "
               f"{_met(worst, 1e-10)}.")
    return Plot(fig, caption)


def fig8_laplace(omega, u_half, u_bkv, receiver=(8, 4), medium=None, N=None) -> Plot:
    """Fig. 8: ũ_x and ũ_z at ``receiver`` in the Laplace domain, half-plane against BKV; difference panel.

    ``u_half`` and ``u_bkv`` are (n, 2) complex (components x, z).
    """
    sc = _scales(medium)
    fig, axes = _new(3)
    u_half, u_bkv = np.asarray(u_half), np.asarray(u_bkv)
    for k, (ax, comp) in enumerate(zip(axes[:2, 0], "xz")):
        _parts(ax, omega, u_half[:, k], "-", "half-plane")
        _parts(ax, omega, u_bkv[:, k], "--", f"BKV + boundary{f' (N = {N})' if N else ''}", lw=2.0)
        ax.set_ylabel(f"ũ_{comp}{tuple(receiver)} / (ℓ/ω0)")
        ax.set_title(f"({'ab'[k]}) {'horizontal' if comp == 'x' else 'vertical'} displacement of particle "
                     f"{tuple(receiver)}")
        _secondary_y(ax, sc and sc["length"] * sc["time"], f"ũ_{comp} (m s)")
    c = axes[2, 0]
    d = relative_difference(u_bkv, u_half)
    c.semilogy(omega, d[:, 0], color="tab:green", label="x: |ũ_BKV − ũ_half| / max|ũ_half|")
    c.semilogy(omega, d[:, 1], color="tab:purple", ls="--", label="z")
    c.axhline(1e-10, color="tab:red", ls=":", label="target 1e-10")
    c.set_ylabel("relative difference")
    c.set_title("(c) difference")
    for ax in axes[:, 0]:
        ax.set_xlabel("Ω (units of ω0)")
        ax.legend(fontsize=7, ncol=2, loc="best")
        ax.grid(alpha=0.3)
    _secondary_omega(axes[0, 0], sc)
    caption = (f"**Fig. 8.** Horizontal (a) and vertical (b) Laplace-domain displacement of particle "
               f"{tuple(receiver)} at s = iΩ: half-plane Green's displacement (solid) and BKV system with the "
               f"boundary (dashed). Look for: coincident curves and a difference (c) at rounding level "
               f"(≤ 1e-10) for both components. Here: max difference {float(d[:, 0].max()):.1e} (x), "
               f"{float(d[:, 1].max()):.1e} (z), target {_met(float(d.max()), 1e-10)}.")
    return Plot(fig, caption)


# --- Fig. 9: linear response in time ---------------------------------------------------------------

def fig9_time(t, curves: dict, reference: str, receiver=(8, 4), medium=None, t_reflect=None,
              windows: dict | None = None) -> Plot:
    """Fig. 9: u_x and u_z at ``receiver`` in time for several solutions, and their differences.

    ``curves`` maps a label to ``(t_i, values (len(t_i), 2))``; ``reference`` names the curve the others
    are compared with. ``t_reflect`` marks the first edge reflection of the big fixed lattice;
    ``windows`` optionally maps a label to the end of the time range where its difference is meaningful.
    """
    sc = _scales(medium)
    fig, axes = _new(3)
    t_ref, u_ref = curves[reference]
    styles = ["-", "--", ":", "-."]
    colours = ["tab:red", "gold", "tab:blue", "tab:green"]
    for k, comp in enumerate("xz"):
        ax = axes[k, 0]
        for i, (label, (ti, ui)) in enumerate(curves.items()):
            ax.plot(ti, np.asarray(ui)[:, k], ls=styles[i % 4], color=colours[i % 4], lw=2.2 if i else 1.4,
                    label=label)
        ax.set_ylabel(f"u_{comp}{tuple(receiver)} / ℓ")
        ax.set_title(f"({'ab'[k]}) {'horizontal' if comp == 'x' else 'vertical'} displacement of particle "
                     f"{tuple(receiver)}")
        _secondary_y(ax, sc and sc["length"] * 1e3, f"u_{comp} (mm)")
    c = axes[2, 0]
    measured = []
    for i, (label, (ti, ui)) in enumerate(curves.items()):
        if label == reference:
            continue
        on_ref = _on_grid(t_ref, ti, ui)
        d = relative_difference(on_ref, u_ref)
        end = (windows or {}).get(label)
        keep = np.ones(len(t_ref), bool) if end is None else np.asarray(t_ref) <= end
        e = _l2(on_ref[keep], np.asarray(u_ref)[keep])
        both = keep & np.isfinite(on_ref).all(axis=1)
        t_to = float(np.asarray(t_ref)[both][-1]) if both.any() else float("nan")
        measured.append(f"*{label}* against *{reference}*: relative L2 {e:.1e} over t ≤ {t_to:.1f} "
                        f"({_met(e, 1e-4)})")
        for k, comp in enumerate("xz"):
            c.semilogy(np.asarray(t_ref)[keep], d[keep, k], color=colours[i % 4], ls=["-", "--"][k],
                       label=f"{comp}: |{label} − {reference}| / max|{reference}|")
    c.axhline(1e-4, color="tab:red", ls=":", lw=1, label="target 1e-4 (rel. L2)")
    c.set_ylabel("relative difference")
    c.set_title("(c) differences")
    t_last = max(float(np.max(ti)) for ti, _ in curves.values())
    for ax in axes[:, 0]:
        if t_reflect is not None and np.isfinite(t_reflect) and t_reflect <= t_last:
            ax.axvline(t_reflect, color="0.5", ls="-.", lw=1, label="first edge reflection (fixed lattice)")
        ax.set_xlabel("t (units of 1/ω0)")
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    _secondary_time(axes[0, 0], sc)
    caption = (f"**Fig. 9.** Horizontal (a) and vertical (b) displacement of particle {tuple(receiver)} in time: "
               + ", ".join(f"*{k}*" for k in curves) + f". Reference: *{reference}*. Look for: the curves lie on "
               f"each other, no reflection from the boundary arrives, and (c) the differences stay far below "
               f"the response (relative L2 target ≤ 1e-4)"
               + (f"; the vertical line (t = {t_reflect:.1f}) marks the first reflection from the fixed edge of the "
                  f"big lattice (and of a finite far field of the same size): a lattice with a fixed edge equals the "
                  f"half-plane only before it, and differences are drawn only where they are meaningful"
                  if t_reflect is not None and np.isfinite(t_reflect) and t_reflect <= t_last else "") + "."
               + (" Here: " + "; ".join(measured) + "." if measured else ""))
    return Plot(fig, caption)


# --- Figs. 11-12: N small against N large -----------------------------------------------------------

def fig_nonlinear_receiver(small: dict, large: dict, receiver, N_small: int, N_large: int, medium=None,
                           number: int = 11, paper_sign: int | None = None) -> Plot:
    """Figs. 11–12: u_x and u_z at ``receiver`` for N_small (solid) and N_large (dashed) at each load
    amplitude, and the difference panel |u_small − u_large| / max|u_large| on the common times.

    ``small`` and ``large`` map an amplitude label (e.g. "1 MN") to ``(t, values (len(t), 2))``. The caption
    gives, from these data, each curve's final (permanent) u_z, its mean over the last 10 % of the run
    (:func:`tail_mean`) and the relative L2 difference of the two N per amplitude. ``paper_sign`` (−1 or +1)
    is the sign of the permanent u_z the paper reports for this receiver (−1, upwards, for the loaded
    particle in its Fig. 11b); with it, the caption says whether each curve agrees.

    >>> t = np.linspace(0.0, 10.0, 11)
    >>> u = np.stack([0 * t, -0.01 * t], axis=1)
    >>> cap = fig_nonlinear_receiver({"1 MN": (t, u)}, {"1 MN": (t, u)}, (0, 0), 8, 12, paper_sign=-1).caption
    >>> "1 MN, N = 8: final u_z = -0.1 ℓ, upwards" in cap, "agree with the paper" in cap
    (True, True)
    """
    sc = _scales(medium)
    fig, axes = _new(3)
    for k, comp in enumerate("xz"):
        ax = axes[k, 0]
        for j, amp in enumerate(small):
            for which, (data, N) in enumerate(((small, N_small), (large, N_large))):
                if amp not in data:
                    continue
                ti, ui = data[amp]
                st = NONLINEAR_STYLES[(2 * j + which) % 4]
                ax.plot(ti, np.asarray(ui)[:, k], lw=1.4 if which == 0 else 2.0, label=f"N = {N}, {amp}", **st)
        ax.set_ylabel(f"u_{comp}{tuple(receiver)} / ℓ")
        ax.set_title(f"({'ab'[k]}) {'horizontal' if comp == 'x' else 'vertical'} displacement of particle "
                     f"{tuple(receiver)}")
        _secondary_y(ax, sc and sc["length"] * 1e3, f"u_{comp} (mm)")
    c = axes[2, 0]
    diffs = []
    for j, amp in enumerate(small):
        if amp not in large:
            continue
        (ta, ua), (tb, ub) = small[amp], large[amp]
        t_common, ia, ib = np.intersect1d(np.round(ta, 9), np.round(tb, 9), return_indices=True)
        d = relative_difference(np.asarray(ua)[ia], np.asarray(ub)[ib])
        if len(t_common):
            e = _l2(np.asarray(ua)[ia], np.asarray(ub)[ib])
            diffs.append(f"{amp}: {e:.1e} over t ≤ {float(t_common[-1]):.1f} ({_met(e, 1e-3)})")
        for k, comp in enumerate("xz"):
            c.semilogy(t_common, d[:, k], color=NONLINEAR_STYLES[2 * j % 4]["color"], ls=["-", "--"][k],
                       label=f"{amp}, {comp}")
    c.axhline(1e-3, color="tab:red", ls=":", lw=1, label="target 1e-3 (rel. L2)")
    c.set_ylabel(f"|u(N={N_small}) − u(N={N_large})| / max|u(N={N_large})|", fontsize=8)
    c.set_title("(c) difference over the common time window")
    for ax in axes[:, 0]:
        ax.set_xlabel("t (units of 1/ω0)")
        ax.legend(fontsize=7, loc="best", ncol=2)
        ax.grid(alpha=0.3)
    _secondary_time(axes[0, 0], sc)
    length = sc and sc["length"]
    finals, verdicts = [], []
    for amp in dict.fromkeys([*small, *large]):
        for data, N in ((small, N_small), (large, N_large)):
            if amp not in data:
                continue
            ti, ui = data[amp]
            uz, mean = float(np.asarray(ui)[-1, 1]), float(tail_mean(ti, np.asarray(ui)[:, 1]))
            finals.append(f"{amp}, N = {N}: final u_z = {_length(uz, length)}, {direction(uz)} "
                          f"(t = {float(np.asarray(ti)[-1]):g}; mean over the last 10 % {_length(mean, length)})")
            if paper_sign:
                verdicts.append(np.sign(uz) == np.sign(paper_sign) and np.sign(mean) == np.sign(paper_sign))
    caption = (f"**Fig. {number}.** Nonlinear response of particle {tuple(receiver)}: horizontal (a) and vertical "
               f"(b) displacement for near fields N = {N_small} (solid) and N = {N_large} (dashed), matched "
               f"lattices, per load amplitude (z points into the medium: u_z < 0 is upwards). Look for: whether "
               f"the N = {N_small} and N = {N_large} curves coincide (they do when the boundary of the smaller "
               f"lattice reflects nothing and both models are the same system), the permanent offset after the "
               f"pulse (nonlinear events), and (c) the difference against the relative L2 target ≤ 1e-3. "
               f"Here: " + "; ".join(finals) + "."
               + (" Relative L2 difference N = " f"{N_small} against N = {N_large}: " + "; ".join(diffs) + "."
                  if diffs else ""))
    if paper_sign:
        sense = "negative (upwards)" if paper_sign < 0 else "positive (downwards)"
        agree = ("all curves agree with the paper" if all(verdicts) else
                 "no curve agrees with the paper" if not any(verdicts) else
                 f"{sum(verdicts)} of {len(verdicts)} curves agree with the paper")
        caption += (f" The paper reports a {sense} permanent u_z for this particle (Section 4.4, Fig. 11b): "
                    f"{agree} (final value and last-10 % mean of that sign).")
    return Plot(fig, caption)


# --- Fig. 13: the deformed lattices -----------------------------------------------------------------

def nice_magnification(max_displacement: float, target: float = 0.25) -> float:
    """A 1–2–5 magnification that draws the largest displacement at about ``target`` ℓ.

    >>> nice_magnification(0.0123)
    20.0
    """
    if not max_displacement > 0:
        return 1.0
    raw = target / max_displacement
    exp = np.floor(np.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10 ** exp <= raw:
            return float(m * 10 ** exp)
    return float(10 ** exp)


def fig13_deformed(panels: list, magnification: float | None = None, spacing=None) -> Plot:
    """Fig. 13: final deformed lattices, elements with events coloured by kind.

    Each panel is a mapping with ``label``, ``position`` (P, 2) reference positions in ℓ, ``displacement``
    (P, 2) final displacements in ℓ, ``bonds`` (E, 2) particle indices and ``event_kind`` (E,) ints:
    0 none, 1 slip events only, 2 lock events only, 3 both (see :func:`hexbem.report.event_kinds`).
    Optional: ``mn`` (P, 2) the particles' lattice indices, with ``load`` = (m, n) the loaded particle
    (marked, and its final displacement stated in the caption against the paper's "upwards") and ``N`` the
    near-field dimension (the caption counts event elements touching Γ); with ``mn`` in every panel the
    caption says whether the same elements had events in all of them. ``spacing`` (m) gives mm.
    One magnification (default :func:`nice_magnification` of the largest displacement) serves all panels.

    >>> panel = {"label": "A", "position": np.array([[0.0, 0.0], [1.0, 0.0]]), "mn": [[0, 0], [2, 0]],
    ...          "displacement": np.array([[0.0, 0.1], [0.0, 0.0]]), "bonds": [[0, 1]], "event_kind": [2],
    ...          "load": (0, 0)}
    >>> cap = fig13_deformed([panel], spacing=0.2).caption
    >>> "u_z = +0.1 ℓ (+20 mm), downwards" in cap, "does **not** agree" in cap, "no panel agrees" in cap
    (True, True, True)
    """
    from matplotlib.collections import LineCollection

    if magnification is None:
        umax = max(float(np.abs(np.asarray(p["displacement"])).max()) for p in panels)
        magnification = nice_magnification(umax)
    fig, axes = _new(len(panels), 1, size=(10.0, 4.4))
    facts, verdicts, event_sets = [], [], []
    for ax, p in zip(axes[:, 0], panels):
        X = np.asarray(p["position"], float)
        U = np.asarray(p["displacement"], float)
        Y = X + magnification * U
        bonds = np.asarray(p["bonds"], int).reshape(-1, 2)
        kind = np.asarray(p["event_kind"], int)
        ax.add_collection(LineCollection(X[bonds], colors="0.8", linewidths=0.6, label="at rest"))
        ax.add_collection(LineCollection(Y[bonds][kind == 0], colors="0.25", linewidths=0.8,
                                         label=f"final, deformation × {magnification:g}"))
        for code, (colour, label) in EVENT_COLOURS.items():
            sel = kind == code
            if sel.any():
                ax.add_collection(LineCollection(Y[bonds][sel], colors=colour, linewidths=2.4,
                                                 label=f"{label} ({int(sel.sum())} elements)"))
        ax.plot(Y[:, 0], Y[:, 1], "o", ms=1.6, color="k")
        counts = {code: int((kind == code).sum()) for code in EVENT_COLOURS}
        n_ev = int((kind > 0).sum())
        fact = (f"*{p['label']}*: {n_ev} element{'' if n_ev == 1 else 's'} with events ({counts[1]} slip only, "
                f"{counts[2]} lock only, {counts[3]} both)")
        mn = None if p.get("mn") is None else np.asarray(p["mn"], int).reshape(-1, 2)
        if mn is not None:
            event_sets.append(frozenset(tuple(sorted((tuple(mn[i]), tuple(mn[j]))))
                                        for i, j in bonds[kind > 0].tolist()))
            if p.get("N"):
                from .geometry import interface

                gamma = {tuple(q) for q in interface(int(p["N"]))}
                on_gamma = np.array([tuple(q) in gamma for q in mn.tolist()], bool)
                touching = int((on_gamma[bonds].any(axis=1) & (kind > 0)).sum()) if len(bonds) else 0
                fact += f", {touching} of them touching Γ of N = {int(p['N'])}"
        if mn is not None and p.get("load") is not None:
            m, n = p["load"]
            hit = np.flatnonzero((mn[:, 0] == m) & (mn[:, 1] == n))
            if len(hit) == 1:
                k = int(hit[0])
                ux, uz = U[k]
                sense = direction(uz)
                ax.plot([Y[k, 0]], [Y[k, 1]], "*", ms=11, color="tab:orange", mec="k", zorder=5,
                        label=f"loaded particle ({m}, {n}), u_z = {uz:+.3g} ℓ, {sense}")
                verdicts.append(uz < 0)
                fact += (f"; the loaded particle ({m}, {n}) ends at u_x = {_length(ux, spacing)}, "
                         f"u_z = {_length(uz, spacing)}, {sense} — "
                         + ("agrees with" if uz < 0 else "does **not** agree with") + " the paper (upwards)")
        facts.append(fact + ".")
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.invert_yaxis()
        ax.set_xlabel("x / ℓ")
        ax.set_ylabel("z / ℓ (into the medium)")
        ax.set_title(f"{p['label']}: final positions, deformation magnified × {magnification:g}")
        ax.legend(fontsize=7, loc="lower left")
        if spacing:
            ax.secondary_xaxis("top", functions=(lambda v: v * spacing, lambda v: v / spacing)).set_xlabel("x (m)")
    same = ""
    if len(event_sets) == len(panels) > 1:
        common = frozenset.intersection(*event_sets)
        union = frozenset.union(*event_sets)
        same = (" No element had events in any panel." if not union else
                f" The same {len(common)} element{'' if len(common) == 1 else 's'} (by their particles' (m, n)) "
                f"had events in every panel." if common == union else
                f" The panels differ in which elements had events: {len(common)} in all, {len(union - common)} "
                f"in only some.")
    paper = ""
    if verdicts:
        paper = (" The paper (Section 4.4) has the loaded particle's permanent deformation directed upwards "
                 "(negative u_z, z pointing into the medium): "
                 + ("every panel agrees." if all(verdicts) else "no panel agrees." if not any(verdicts) else
                    f"{sum(verdicts)} of {len(verdicts)} panels agree."))
    caption = (f"**Fig. 13.** The near fields at the end of the runs, deformation magnified × {magnification:g} "
               f"(rest positions in light grey; the loaded particle marked with a star). Elements that had state "
               f"events are coloured: blue slip only, red lock only, purple both. Look for: whether the events are "
               f"confined to the elements at the loaded particle and in the weak cluster, away from Γ, and are "
               f"the same elements in both lattices, and which way the loaded particle ends. Here: "
               + " ".join(facts) + same + paper)
    return Plot(fig, caption)


# --- Fig. 14: energies ------------------------------------------------------------------------------

def fig14_energy(groups: dict, medium=None, agree: float = 1e-3) -> Plot:
    """Fig. 14: total near-field energy (kinetic + stored) against time, and the energy-balance terms.

    ``groups`` maps an amplitude label to a list of ``(label, dataset)`` pairs (results Datasets with the
    energy variables of :mod:`hexbem.results`); the first of each list is drawn solid, the others dashed.
    The caption states, from the data, each run's peak total energy (and when), its final value as a share
    of the peak, its energy-balance residual (against the run's ``energy_tolerance`` attribute when present)
    and until when the other runs' totals stay within ``agree`` × the peak of the first run's.
    """
    sc = _scales(medium)
    cols = len(groups)
    fig, axes = _new(2, cols, size=(5.2 * cols, 3.6))
    facts = []
    for j, (amp, runs) in enumerate(groups.items()):
        top, bottom = axes[0, j], axes[1, j]
        first = None
        run_facts = []
        for i, (label, ds) in enumerate(runs):
            t = ds.time.values
            ls = "-" if i == 0 else "--"
            total = ds.energy_kinetic.values + ds.energy_stored.values
            top.plot(t, total, ls=ls, color=["tab:blue", "tab:orange", "tab:green"][i % 3], lw=1.6, label=label)
            w = ds.work_input.values
            balance = w - (total + ds.energy_dissipated.values + ds.energy_radiated.values)
            scale = np.abs(w).max() or 1.0
            for name, values, colour in (("work input W", w, "k"), ("kinetic + stored", total, "tab:blue"),
                                         ("dissipated", ds.energy_dissipated.values, "tab:red"),
                                         ("radiated through Γ", ds.energy_radiated.values, "tab:green")):
                bottom.plot(t, values, ls=ls, color=colour, lw=1.3,
                            label=f"{name}, {label}" if i == 0 or name == "work input W" else None)
            residual = float(np.abs(balance).max() / scale)
            bottom.plot([], [], ls=ls, color="none", label=f"{label}: max|W − Σ| / max W = {residual:.1e}")
            k = int(np.argmax(total))
            peak = float(total[k])
            fact = (f"{label}: peak {peak:.3g} at t = {float(t[k]):.3g}, final {float(total[-1]):.3g} "
                    f"({100 * float(total[-1]) / peak if peak else float('nan'):.1f} % of the peak) at "
                    f"t = {float(t[-1]):g}, balance residual {residual:.1e}")
            tol = ds.attrs.get("energy_tolerance")
            if tol is not None:
                fact += f" ({'within' if residual <= float(tol) else '**above**'} its tolerance {float(tol):g})"
            if first is None:
                first = (t, total, peak)
            else:
                t0, e0, p0 = first
                tc, ia, ib = np.intersect1d(np.round(t0, 9), np.round(t, 9), return_indices=True)
                off = np.abs(total[ib] - e0[ia]) > agree * (p0 or 1.0)
                if len(tc) == 0:
                    fact += "; no common times with the first run"
                elif off.any():
                    fact += (f"; equal to the first run's within {agree:g} of its peak until t = "
                             f"{float(tc[np.argmax(off)]):.3g}")
                else:
                    fact += f"; equal to the first run's within {agree:g} of its peak over t ≤ {float(tc[-1]):g}"
            run_facts.append(fact)
        facts.append(f"{amp}: " + "; ".join(run_facts))
        top.set_title(f"({'ab'[j] if j < 2 else j}) total energy in the near field, {amp}")
        top.set_ylabel("(E_kin + E_stored) / (3 K_e ℓ²)")
        bottom.set_title(f"energy balance, {amp}")
        bottom.set_ylabel("energy / (3 K_e ℓ²)")
        for ax in (top, bottom):
            ax.set_xlabel("t (units of 1/ω0)")
            ax.legend(fontsize=7, loc="best")
            ax.grid(alpha=0.3)
            _secondary_y(ax, sc and sc["energy"] / 1e3, "energy (kJ)")
        _secondary_time(top, sc)
    caption = ("**Fig. 14.** Top: the total energy (kinetic + stored) inside the near fields against time, the "
               "smaller near field solid, the larger dashed, per load amplitude. Look for: equal curves until the "
               "wave front reaches the smaller lattice's Γ (t ≈ 16 in the paper for N = 8), the maximum at the end "
               "of the pulse, and the decay to zero (or to the energy locked in permanent deformation) as energy "
               "is dissipated or radiated. Bottom: the energy balance W = E_kin + E_stored + dissipated + "
               "radiated, with its residual max|W − Σ| / max W in the legend; it should be at the solver "
               "tolerance level. Here (energies in units of 3 K_e ℓ²): " + ". ".join(facts) + ".")
    return Plot(fig, caption)


# --- convergence study --------------------------------------------------------------------------------

def fig_convergence(sweeps: list, target: float = 1e-4) -> Plot:
    """Error against each swept parameter (log-log), one panel per sweep.

    Each sweep is a mapping with ``name`` (axis label), ``values``, ``errors`` (relative L2), optional
    ``default`` (the current default value, marked), ``wall`` (seconds, printed beside points), ``label`` (of
    the error curve) and ``estimates`` (a method's own error estimates, drawn dashed).
    """
    fig, axes = _new(1, max(len(sweeps), 1), size=(4.4 * max(len(sweeps), 1), 3.8))
    for ax, sw in zip(axes[0], sweeps):
        v = np.asarray(sw["values"], float)
        e = np.maximum(np.asarray(sw["errors"], float), FLOOR)
        ax.loglog(v, e, "o-", color="tab:blue", label=sw.get("label", "relative L2 error"))
        if sw.get("estimates") is not None:
            ax.loglog(v, np.maximum(np.asarray(sw["estimates"], float), FLOOR), "s--", color="tab:gray",
                      label="its own error estimate")
        if sw.get("default") is not None and sw["default"] in list(v):
            k = list(v).index(sw["default"])
            ax.loglog([v[k]], [e[k]], "s", ms=11, mfc="none", mec="tab:red", mew=2, label="current default")
        for x, y, w in zip(v, e, sw.get("wall") or [None] * len(v)):
            if w is not None:
                ax.annotate(f"{w:.0f} s", (x, y), xytext=(3, 5), textcoords="offset points", fontsize=7)
        ax.axhline(target, color="tab:red", ls=":", label=f"target {target:g}")
        ax.axhline(target / 10, color="tab:orange", ls=":", label=f"margin {target / 10:g}")
        ax.set_xticks(v, [f"{x:g}" for x in v])
        ax.minorticks_off()
        ax.set_xlabel(sw["name"])
        ax.set_ylabel("relative L2 error")
        ax.set_title(sw.get("title", sw["name"]))
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    defaults = []
    for sw in sweeps:
        if sw.get("default") is not None and sw["default"] in list(sw["values"]):
            e = float(sw["errors"][list(sw["values"]).index(sw["default"])])
            defaults.append(f"{sw['name']} = {sw['default']:g}: {e:.1e} ("
                            + ("below the margin" if e <= target / 10 else "below the target only" if e <= target
                               else "**above the target**") + ")")
    caption = ("**Convergence.** Linear time-domain relative L2 error (both receivers, x and z together) against "
               "each numerical parameter, the others held at their reference values; the current default is "
               "boxed and the wall time of each run is printed beside its point. Look for: the error falls with "
               "the parameter until it meets the floor set by the other parameters, and the default sits below "
               f"the margin line ({target / 10:g}, a factor 10 under the target)."
               + (" Here, at the defaults: " + "; ".join(defaults) + "." if defaults else ""))
    return Plot(fig, caption)
