"""The status figure and the FRF plot are readable: channel names and units, one panel per
unit, decisions marked on the machine-trial axis, no zero block drawn at −6000 dB; every text
inside the canvas and no two texts overlapping (matplotlib's renderer boxes)."""

from __future__ import annotations

import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.text import Text  # noqa: E402

import milc  # noqa: E402
from milc import ident  # noqa: E402
from milc import reference as R  # noqa: E402

N, FS = 200, 1000.0


def texts(fig) -> list[tuple[str, object]]:
    """Every text the figure draws, with its box in display pixels: titles, axis labels,
    the tick labels of the ticks drawn, legends, free texts."""
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)
    found: list[Text] = [*fig.texts]
    if fig._suptitle is not None:
        found.append(fig._suptitle)
    for leg in fig.legends:
        found += leg.get_texts()
    for ax in fig.axes:
        found += [ax.title, ax._left_title, ax._right_title, *ax.texts]
        for axis in (ax.xaxis, ax.yaxis):
            if not (ax.get_visible() and axis.get_visible()):
                continue
            found += [axis.label, axis.offsetText]
            for tick in axis._update_ticks():  # the ticks drawn, not those out of view
                found += [lab for lab in (tick.label1, tick.label2) if lab.get_visible()]
        if ax.get_legend() is not None:
            found += ax.get_legend().get_texts()
    unique = list({id(t): t for t in found}.values())
    return [(t.get_text(), t.get_window_extent(renderer)) for t in unique
            if t.get_visible() and t.get_text().strip()]  # fmt: skip


def assert_readable(fig) -> list[str]:
    """Every text inside the canvas, no two overlapping; returns the texts."""
    boxes = texts(fig)
    canvas = fig.bbox
    for s, b in boxes:
        assert canvas.x0 - 0.5 <= b.x0 and b.x1 <= canvas.x1 + 0.5, f"{s!r} leaves the canvas"
        assert canvas.y0 - 0.5 <= b.y0 and b.y1 <= canvas.y1 + 0.5, f"{s!r} leaves the canvas"
    for (s1, b1), (s2, b2) in itertools.combinations(boxes, 2):
        inter = min(b1.x1, b2.x1) - max(b1.x0, b2.x0), min(b1.y1, b2.y1) - max(b1.y0, b2.y0)
        assert not (inter[0] > 0.5 and inter[1] > 0.5), f"{s1!r} overlaps {s2!r}"
    return [s for s, _ in boxes]


def _stage_campaign(tmp_path):
    """A 3-axis stage (x, y in m; rz in rad) with rollbacks, a refusal, a restore, a setting
    and a task change among its decisions."""
    h = np.zeros((3, 3, 30))
    for k, a in enumerate((0.5, 0.6, 0.4)):
        h[k, k] = a ** np.arange(1, 31) * (1e-3 if k == 2 else 1.0)
    J = milc.BlockToeplitz(h, N)
    basis = {"columns": {"mx": {"fx": "acc_x"}, "my": {"fy": "acc_y"}, "I": {"fz": "acc_rz"}},
             "rows": ["fx", "fy", "fz"]}  # fmt: skip
    units = {"x": "m", "y": "m", "rz": "rad", "fx": "N", "fy": "N", "fz": "N*m"}
    c = milc.Campaign.create(tmp_path / "stage.milc", J, basis, fs=FS, We=[1e8, 1e8, 1e6],
                             Wf=1e-12, units=units)  # fmt: skip
    true = np.array([2.0, 1.5, 0.01])

    def ref(scale=1.0):
        return R.point_to_point([0.01 * scale, 0.02, 0.003], 0.05, 0.02, N, FS,
                                names=["x", "y", "rz"])  # fmt: skip

    def error(r):
        psi = c.spec.evaluate(r)
        return J.apply(psi.feedforward(true) - psi.feedforward(c.theta))

    r = ref()
    for k in range(9):
        if k == 6:
            c.rollback(0)
            c.set(step=1.0)
        if k == 7:
            r = ref(1.2)
        e = error(r) + (1.0 if k == 3 else 0.0) + 1e-7 * np.cos(np.arange(N))[:, None]
        if k == 5:
            e[4, 1] = np.nan
        c.learn(e, r)
    return c


def test_the_status_figure_names_channels_units_and_marks_decisions(tmp_path):
    c = _stage_campaign(tmp_path)
    actions = {d.action for d in c.history}
    assert {"rollback", "refuse", "restore", "set", "learn"} <= actions
    fig = c.plot(tmp_path / "status.png")
    assert (tmp_path / "status.png").stat().st_size > 1000
    shown = assert_readable(fig)
    panels = [ax for ax in fig.axes if ax.get_ylabel()]
    assert [ax.get_ylabel() for ax in panels] == ["max |e| [m]", "max |e| [rad]"]
    legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in panels]
    assert legends == [["x", "y"], ["rz"]]
    assert {"refused", "rolled back", "θ restored", "setting changed", "new task"} <= set(shown)
    trials = [d.trial for d in c.history if d.trial is not None and d.max_error]
    np.testing.assert_array_equal(panels[0].get_lines()[0].get_xdata(), trials)
    assert panels[-1].get_xlabel() == "machine trial"
    plt.close(fig)


def test_the_cli_status_plot_is_the_campaigns_figure(tmp_path):
    from click.testing import CliRunner

    from milc.cli import main

    c = _stage_campaign(tmp_path)
    res = CliRunner().invoke(main, ["campaign", "status", str(c.path), "--plot",
                                    str(tmp_path / "s.png")])  # fmt: skip
    assert res.exit_code == 0 and (tmp_path / "s.png").stat().st_size > 1000, res.output
    assert res.output.splitlines()[2].split()[:2] == ["dec", "trial"]


@pytest.mark.parametrize("coupled", [False, True])
def test_the_frf_plot_skips_zero_blocks_and_normalises_per_unit(coupled):
    freqs = np.linspace(0, 500, 101)
    s = 2j * np.pi * freqs
    H = np.zeros((3, 3, freqs.size), dtype=complex)
    H[0, 0] = H[1, 1] = 1e-5 / (1 + s / 300)  # m/N
    H[2, 2] = 3e-2 / (1 + s / 200)  # rad/(N·m)
    if coupled:
        H[0, 1] = 1e-7 / (1 + s / 300)
    frf = ident.FRF(freqs, H, np.ones(H.shape), np.zeros(H.shape), 1000.0, 5.0)
    units = {"x": "m", "y": "m", "rz": "rad", "fx": "N", "fy": "N", "fz": "N*m"}
    fig = ident.plot_frf(frf, labels=["x", "y", "rz"], inputs=["fx", "fy", "fz"], units=units)
    shown = assert_readable(fig)
    axs = np.array([ax for ax in fig.axes if ax.get_title()]).reshape(3, 3)
    assert axs[0, 0].get_title() == "x ← fx, 0 dB = 1e-05 m/N"
    assert axs[2, 2].get_title() == "rz ← fz, 0 dB = 0.03 rad/(N*m)"
    assert shown.count("H = 0: no coupling") == (5 if coupled else 6)
    for ax in axs.ravel():
        lo, hi = ax.get_ylim()
        assert lo > -400, (ax.get_title(), lo)  # never the −6000 dB of a zero block
    plt.close(fig)
