"""Figures: the lattice with Γ, weak clusters, the load and receivers.

Uses matplotlib's non-interactive Agg backend; every figure is written
atomically (temporary file, then rename) by :func:`save_figure`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .geometry import CELL_CONFIGURATIONS


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> Path:
    """Write ``fig`` to ``path`` (PNG) through a temporary file in the same directory, then close it."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=150, bbox_inches="tight")
    finally:
        fig.clf()
        _pyplot().close(fig)
    return path


def plot_lattice(lattice, load_particle=None, load_direction=(0.0, 1.0), receivers=(), spacing=None,
                 title=None):
    """Figure of a lattice: elements (weak ones red, Γ elements thin), Γ particles by cell configuration,
    the load arrow and receivers. Axes in ℓ (and metres when ``spacing`` in m is given); z points down.
    """
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(10, 5.2))
    X = lattice.position
    seg = X[lattice.bonds]
    weak = lattice.factor < 1
    ax.add_collection(LineCollection(seg[~weak], colors="0.55", linewidths=0.8, label="BKV element"))
    if weak.any():
        ax.add_collection(LineCollection(seg[weak], colors="tab:red", linewidths=2.0, label="weak element"))
    free = ~lattice.on_gamma
    ax.plot(X[free, 0], X[free, 1], "o", ms=3, color="k", label="free particle")
    cmap = plt.get_cmap("tab10")
    for code, name in CELL_CONFIGURATIONS.items():
        sel = lattice.gamma[lattice.configuration == code]
        if len(sel):
            ax.plot(X[sel, 0], X[sel, 1], "s", ms=6, color=cmap(code - 1), label=f"Γ {code}: {name}")
    if load_particle is not None:
        i = lattice.index(*load_particle)
        d = np.asarray(load_direction, dtype=float)
        ax.annotate("", xy=X[i], xytext=X[i] - 1.6 * d,
                    arrowprops=dict(arrowstyle="-|>", color="tab:blue", lw=2.5))
        ax.plot([], [], color="tab:blue", lw=2.5, label=f"load at {tuple(load_particle)}")
    for r in receivers:
        i = lattice.index(*r)
        ax.plot(*X[i], "o", ms=11, mfc="none", mec="tab:green", mew=2)
        ax.annotate(f"{tuple(r)}", X[i], xytext=(6, 6), textcoords="offset points", color="tab:green")
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xlabel("x / ℓ")
    ax.set_ylabel("z / ℓ (into the medium)")
    if spacing:
        sec = ax.secondary_xaxis("top", functions=(lambda v: v * spacing, lambda v: v / spacing))
        sec.set_xlabel("x (m)")
    ax.set_title(title or f"near field N = {lattice.N}: {lattice.n_particles} particles, "
                 f"{lattice.n_bonds} elements, {len(lattice.gamma)} on Γ")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.autoscale_view()
    return fig
