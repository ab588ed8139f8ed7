"""The campaign's status figure: max |e| per output channel against the machine trial, one
panel per output unit, decisions marked."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["channel_unit", "status_figure"]

#: How each decision is marked: (marker, colour, legend label).
_MARKS = {
    "refuse": ("x", "tab:red", "refused"),
    "rollback": ("v", "tab:orange", "rolled back"),
    "freeze": ("s", "tab:green", "frozen"),
}
#: Decisions between trials, drawn as vertical lines: (line style, colour, legend label).
_LINES = {
    "restore": ("--", "tab:purple", "θ restored"),
    "set": (":", "tab:gray", "setting changed"),
    "task": ("-.", "tab:brown", "new task"),
}


def channel_unit(units: dict[str, Any], name: str, kind: str) -> str:
    """The unit of channel ``name`` from a campaign's units mapping: its own entry, else
    the entry for every channel of its kind (``"y"`` or ``"e"`` for outputs, ``"f"`` for
    inputs), else ``""``."""
    keys = [name] + (["y", "e"] if kind == "output" else ["f"])
    return next((str(units[k]) for k in keys if k in units), "")


def status_figure(c: Any, path: str | os.PathLike[str] | None = None) -> Any:
    """The figure of :meth:`milc.Campaign.plot` for the campaign ``c``."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator, NullFormatter

    names = c.channels
    units = c.units
    groups: dict[str, list[int]] = {}
    for k, nm in enumerate(names):
        groups.setdefault(channel_unit(units, nm, "output"), []).append(k)
    measured = [d for d in c.history if d.max_error and d.trial is not None]
    fig, axs = plt.subplots(len(groups), 1, figsize=(7.0, 1.2 + 2.0 * len(groups)),
                            sharex=True, squeeze=False, layout="constrained")  # fmt: skip
    trials = np.array([d.trial for d in measured], dtype=float)
    mx = np.array([d.max_error for d in measured]) if measured else np.zeros((0, len(names)))
    # decisions between trials (restores, settings, a task change) sit between them, spread
    # evenly when several fall into one gap
    gaps: dict[float, list[str]] = {}
    last = -1.0
    task = None
    for d in c.history:
        if d.trial is not None:
            if task is not None and d.task and d.task != task:
                gaps.setdefault(last, []).append("task")
            task = d.task or task
            last = float(d.trial)
        elif d.action in _LINES:
            gaps.setdefault(last, []).append(d.action)
    between = []
    for a, whats in gaps.items():
        after = [d.trial for d in c.history if d.trial is not None and d.trial > a]
        b = float(min(after)) if after else a + 1.0
        between += [(a + (b - a) * (j + 1) / (len(whats) + 1), w) for j, w in enumerate(whats)]
    unmeasured = [d for d in c.history if d.trial is not None and not d.max_error]
    used: set[str] = set()
    for ax, (unit, chans) in zip(axs[:, 0], groups.items(), strict=True):
        for k in chans:
            if len(trials):
                ax.semilogy(trials, mx[:, k], marker="o", ms=3, lw=1, label=names[k])
        for action, (marker, colour, _) in _MARKS.items():
            pick = [j for j, d in enumerate(measured) if d.action == action]
            if pick:
                used.add(action)
                for k in chans:
                    ax.scatter(trials[pick], mx[pick, k], marker=marker, s=40, color=colour,
                               zorder=3)  # fmt: skip
        if unmeasured:  # a trial refused before its error was measured: at the panel's top
            used.add("refuse")
            ax.scatter(
                [d.trial for d in unmeasured],
                [0.95] * len(unmeasured),
                marker="x",
                s=40,
                color=_MARKS["refuse"][1],
                transform=ax.get_xaxis_transform(),
                zorder=3,
            )
        for x, what in between:
            style, colour, _ = _LINES[what]
            used.add(what)
            ax.axvline(x, ls=style, color=colour, lw=1)
        ax.set_ylabel(f"max |e| [{unit}]" if unit else "max |e|", fontsize=8)
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", lw=0.3)
        if len(trials):
            ax.legend(fontsize=7, loc="upper right")
    axs[-1, 0].set_xlabel("machine trial", fontsize=8)
    axs[-1, 0].xaxis.set_major_locator(MaxNLocator(integer=True))
    handles = [Line2D([], [], marker=m, ls="none", color=col, label=lab)
               for a, (m, col, lab) in _MARKS.items() if a in used]  # fmt: skip
    handles += [Line2D([], [], ls=st, color=col, label=lab)
                for a, (st, col, lab) in _LINES.items() if a in used]  # fmt: skip
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7,
                   frameon=False)  # fmt: skip
    count = sum(d.trial is not None for d in c.history)
    fig.suptitle(f"{c.path.name}: {count} trials, {len(c.history)} decisions, step {c.step:g}"
                 + (", frozen" if c.frozen else ""), fontsize=9)  # fmt: skip
    if path is not None:
        fig.savefig(path, dpi=100)
    return fig
