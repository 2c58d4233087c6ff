"""The figures of a sweep, from its summary (:mod:`hexbem.sweepsummary`), written as PNG.

- ``envelope-<receiver>.png``: u_z of each receiver against time for every group (the combinations of the
  keys other than ``statistics_over``): the 5–95 % band over the realisations and the median;
- ``events.png``: histograms of the number of events of each kind, per group;
- ``final-displacement.png``: histogram of the final u_z of the first receiver, per group;
- ``element-frequency.png``: the lattice (regular positions) with each element coloured by the share of the
  group's realisations in which it locked (left) and slipped (right).

Every figure is over the variants that enter the summary's statistics (:func:`hexbem.sweepsummary.in_statistics`:
complete, no inverted triangle); a figure's title says how many were left out.

All quantities dimensionless (ℓ, 1/ω0), with SI on secondary axes where the summary carries the scale.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from .plots import save_figure
from .sweepsummary import in_statistics, inverted_left_out

__all__ = ["sweep_figures"]


def _group_keys(summary) -> list:
    """The summary's group coordinates ("group:<key>"), one per varied key other than ``statistics_over``."""
    return [c for c in summary.coords if str(c).startswith("group:")]


def _group_label(summary, g: int) -> str:
    keys = _group_keys(summary)
    return ", ".join(f"{k[6:]} = {summary[k].values[g]:g}" if isinstance(summary[k].values[g], (int, float, np.number))
                     else f"{k[6:]} = {summary[k].values[g]}" for k in keys) or "all variants"


def _members(summary, g: int, ok: np.ndarray) -> np.ndarray:
    """(variant,) bool: the variants of ``ok`` in group ``g`` (equal in every key of the group's coordinates)."""
    keys = _group_keys(summary)
    if not keys:
        return ok
    return ok & np.all([summary[key[6:]].values == summary[key].values[g] for key in keys], axis=0)


def _left_out(summary) -> str:
    """A title's note on the complete variants left out of the statistics (an inverted triangle), or ""."""
    n = int(inverted_left_out(summary).sum())
    return f"\n({n} complete variant{'s' if n != 1 else ''} with an inverted triangle left out)" if n else ""


def envelope_figure(summary, receiver: str) -> Figure:
    """u_z(t) of ``receiver``: 5–95 % band and median over the realisations, one colour per group."""
    fig = Figure(figsize=(9.0, 4.0), layout="constrained")
    ax = fig.subplots()
    t = summary.time.values
    stats = summary.receiver_displacement_stats.sel(receiver=receiver, component="z")
    for g in range(summary.sizes["group"]):
        s = stats.isel(group=g)
        line, = ax.plot(t, s.sel(statistic="q50"), lw=1.5,
                        label=f"{_group_label(summary, g)}: median of {int(summary.group_size[g])}")
        ax.fill_between(t, s.sel(statistic="q05"), s.sel(statistic="q95"), color=line.get_color(), alpha=0.25,
                        lw=0, label="5–95 %")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xlabel("t (units of 1/ω0)")
    ax.set_ylabel(f"u_z {receiver} / ℓ (+: into the medium)")
    ax.set_title(f"{summary.attrs.get('sweep', 'sweep')}: u_z at {receiver} over {summary.attrs['statistics_over']}"
                 + _left_out(summary))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def events_figure(summary) -> Figure:
    """Histograms of the event counts by kind over the variants in the statistics, per group."""
    ok = in_statistics(summary)
    kinds = [k for k in range(summary.sizes["transition"]) if int(summary.event_count[:, k].sum()) > 0] or [0]
    cols = min(3, len(kinds))
    rows = math.ceil(len(kinds) / cols)
    fig = Figure(figsize=(3.4 * cols, 2.8 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, k in zip(axes, kinds):
        counts = summary.event_count[:, k].values
        for g in range(summary.sizes["group"]):
            member = _members(summary, g, ok)
            if member.any():
                ax.hist(counts[member], bins=np.arange(counts.max() + 2) - 0.5, alpha=0.6,
                        label=_group_label(summary, g))
        ax.set_title(str(summary.transition.values[k]))
        ax.set_xlabel("events per realisation")
        ax.set_ylabel("realisations")
    for ax in axes[len(kinds):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{summary.attrs.get('sweep', 'sweep')}: state events by kind" + _left_out(summary))
    return fig


def final_displacement_figure(summary) -> Figure:
    """Histogram of the final u_z of the first receiver over the variants in the statistics, per group."""
    fig = Figure(figsize=(7.0, 3.6), layout="constrained")
    ax = fig.subplots()
    receiver = str(summary.receiver.values[0])
    u = summary.final_displacement.sel(receiver=receiver, component="z").values
    ok = in_statistics(summary)
    for g in range(summary.sizes["group"]):
        member = _members(summary, g, ok)
        if member.any():
            ax.hist(u[member], bins=12, alpha=0.6, label=_group_label(summary, g))
    ax.set_xlabel(f"final u_z {receiver} / ℓ (+: into the medium)")
    ax.set_ylabel("realisations")
    ax.set_title(f"{summary.attrs.get('sweep', 'sweep')}: final displacement at {receiver}" + _left_out(summary))
    ax.legend(fontsize=8)
    return fig


def element_frequency_figure(summary, run) -> Figure:
    """Each element of the lattice (regular positions of ``run``'s particles) coloured by how often it locked
    (left) and slipped (right) in the last group's realisations."""
    mn = np.stack([run.m.values, run.n.values], axis=1)
    x = np.stack([mn[:, 0] / 2.0, mn[:, 1] * math.sqrt(3.0) / 2.0], axis=1)
    seg = np.stack([x[summary.element_i.values], x[summary.element_j.values]], axis=1)
    g = summary.sizes["group"] - 1
    fig = Figure(figsize=(11.0, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, name, title in zip(axes, ("lock_probability", "slip_probability"), ("locked", "slipped")):
        p = summary[name].isel(group=g).values
        lines = LineCollection(seg, array=p, cmap="viridis", linewidths=0.8 + 2.5 * np.nan_to_num(p))
        lines.set_clim(0.0, 1.0)
        ax.add_collection(lines)
        ax.set_xlim(x[:, 0].min() - 0.5, x[:, 0].max() + 0.5)
        ax.set_ylim(x[:, 1].max() + 0.5, x[:, 1].min() - 0.5)
        ax.set_aspect("equal")
        ax.set_xlabel("x / ℓ")
        ax.set_ylabel("z / ℓ (into the medium)")
        ax.set_title(f"share of realisations in which the element {title}")
        fig.colorbar(lines, ax=ax, shrink=0.8)
    fig.suptitle(f"{summary.attrs.get('sweep', 'sweep')}: {_group_label(summary, g)} "
                 f"({int(summary.group_size[g])} realisations)" + _left_out(summary))
    return fig


def sweep_figures(summary, out_dir, run=None) -> list[Path]:
    """Write the sweep's figures to ``out_dir``; ``run`` is one variant's results (for the lattice's elements)."""
    out_dir = Path(out_dir)
    written = []
    if "receiver_displacement_stats" not in summary or not int(summary.group_size.sum()):
        return written
    for r in summary.receiver.values:
        name = "envelope-" + str(r).strip("()").replace(", ", "_").replace("-", "m") + ".png"
        written.append(save_figure(envelope_figure(summary, str(r)), out_dir / name))
    written.append(save_figure(events_figure(summary), out_dir / "events.png"))
    written.append(save_figure(final_displacement_figure(summary), out_dir / "final-displacement.png"))
    if run is not None and "element_i" in summary.coords:
        written.append(save_figure(element_frequency_figure(summary, run), out_dir / "element-frequency.png"))
    return written
