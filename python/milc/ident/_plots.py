"""Plots of FRFs and impulse responses (Figures C.1–C.3 style)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._estimate import FRF

__all__ = ["plot_frf", "plot_impulse"]

_AXES = ("x", "y", "z")


def _finish(fig: Any, axs: Any, legend: bool, title: str, path: str | None) -> Any:
    """Shared tail of the plots: legend in the first panel, title, layout, optional PNG."""
    if legend:
        axs[0, 0].legend(fontsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120)
    return fig


def _db(h: NDArray[np.complex128], ref: float) -> NDArray[np.float64]:
    """|h| in dB relative to ``ref``; exactly zero values are not drawn (NaN)."""
    mag = np.abs(h)
    out = np.full(mag.shape, np.nan)
    np.log10(mag / ref, out=out, where=mag > 0)
    return 20 * np.where(mag > 0, out, np.nan)


def plot_frf(
    frf: FRF,
    *,
    true: FRF | None = None,
    labels: Sequence[str] = _AXES,
    inputs: Sequence[str] | None = None,
    units: Mapping[str, str] | None = None,
    path: str | None = None,
) -> Any:
    """The ny×nu Bode magnitude matrix with coherence underneath each panel (Fig. C.1–C.2).

    Parameters
    ----------
    frf : FRF
        The estimate.
    true : FRF, optional
        A reference drawn dashed (e.g. the exact response).
    labels : sequence of str
        The output channels' names (default x, y, z).
    inputs : sequence of str, optional
        The input channels' names (default ``f`` + the output names).
    units : mapping, optional
        The unit of each channel by name (outputs and inputs, e.g. ``{"x": "m", "rz": "rad",
        "fx": "N", "fz": "N*m"}``). Blocks of one output and input unit share one 0 dB,
        written in each panel's title; without units all blocks share one.
    path : str, optional
        Save the figure as PNG.

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    A block that is exactly zero (no coupling) is not drawn: its panel says so.

    Examples
    --------
    >>> import numpy as np
    >>> import matplotlib.pyplot as plt
    >>> from milc import ident
    >>> one = np.ones((1, 1, 3))
    >>> frf = ident.FRF(np.array([10.0, 20.0, 30.0]), one + 0j, one, 0 * one, 100.0, 10.0)
    >>> fig = ident.plot_frf(frf, labels=["x"])
    >>> len(fig.axes)  # magnitude and coherence
    2
    >>> plt.close(fig)
    """
    import matplotlib.pyplot as plt

    ny, nu, _ = frf.H.shape
    outs = [labels[i % len(labels)] for i in range(ny)]
    ins = [f"f{x}" for x in outs] if inputs is None else list(inputs)
    if len(ins) < nu:
        raise ValueError(f"inputs: expected {nu} names, got {len(ins)}")
    u = dict(units or {})

    def pair(i: int, j: int) -> tuple[str, str]:
        return u.get(outs[i], ""), u.get(ins[j], "")

    refs: dict[tuple[str, str], float] = {}
    for i in range(ny):
        for j in range(nu):
            key = pair(i, j)
            refs[key] = max(refs.get(key, 0.0), float(np.max(np.abs(frf.H[i, j]))))
    fig, axs = plt.subplots(ny, nu, figsize=(3.4 * nu, 2.5 * ny + 0.4), sharex=True,
                            squeeze=False, layout="constrained")  # fmt: skip
    pos = frf.freqs > 0  # a log axis
    for i in range(ny):
        for j in range(nu):
            ax = axs[i, j]
            key = pair(i, j)
            ref = refs[key] or 1.0
            den = key[1] or "?"
            den = f"({den})" if any(c in den for c in "*·/ ") else den
            unit = f" {key[0] or '?'}/{den}" if u else ""
            ax.set_title(f"{outs[i]} ← {ins[j]}, 0 dB = {ref:.3g}{unit}", fontsize=7)
            ax.grid(True, which="both", lw=0.3)
            ax.tick_params(labelsize=6)
            if i == ny - 1:
                ax.set_xlabel("frequency [Hz]", fontsize=7)
            if j == 0:
                ax.set_ylabel("|J0| [dB]", fontsize=7)
            if not np.any(frf.H[i, j]):
                ax.set_xscale("log")
                ax.set_xlim(frf.freqs[pos][0], frf.freqs[pos][-1])
                ax.text(0.5, 0.5, "H = 0: no coupling", transform=ax.transAxes, ha="center",
                        va="center", fontsize=7, color="0.4")  # fmt: skip
                ax.set_yticks([])
                continue
            ax.semilogx(frf.freqs[pos], _db(frf.H[i, j, pos], ref), lw=1, label="estimate")
            if true is not None:
                tp = true.freqs > 0
                ax.semilogx(true.freqs[tp], _db(true.H[i, j, tp], ref), "k--", lw=0.8,
                            label="true")  # fmt: skip
            ax2 = ax.twinx()
            ax2.semilogx(
                frf.freqs[pos], frf.coherence[i, j, pos], color="tab:orange", lw=0.6, alpha=0.7
            )
            ax2.set_ylim(0, 1.05)
            ax2.set_yticks([0, 0.5, 1])
            ax2.tick_params(labelsize=6)
            if j == nu - 1:
                ax2.set_ylabel("coherence", color="tab:orange", fontsize=7)
    if true is not None:
        axs[0, 0].legend(fontsize=6)
    fig.suptitle("FRF of the process sensitivity", fontsize=9)
    if path:
        fig.savefig(path, dpi=120)
    return fig


def plot_impulse(
    markov: ArrayLike,
    start: int,
    fs: float,
    *,
    true: ArrayLike | None = None,
    true_start: int = 0,
    labels: Sequence[str] = _AXES,
    path: str | None = None,
) -> Any:
    """The ny×nu impulse responses, normalised, time in ms (Fig. C.3 style).

    Parameters
    ----------
    markov : array_like, shape (ny, nu, L)
        The impulse responses (e.g. of :func:`impulse_response`).
    start : int
        The lag of ``markov[..., 0]`` in samples.
    fs : float
        Sample rate in Hz.
    true : array_like, shape (ny, nu, L'), optional
        A reference drawn dashed.
    true_start : int
        The lag of ``true[..., 0]``.
    labels : sequence of str
        Channel names (default x, y, z).
    path : str, optional
        Save the figure as PNG.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per block, normalised by the largest magnitude of ``markov``.

    Examples
    --------
    >>> import numpy as np
    >>> import matplotlib.pyplot as plt
    >>> from milc import ident
    >>> fig = ident.plot_impulse(np.eye(8)[None, None, 2], 0, 1000.0, labels=["x"])
    >>> len(fig.axes)
    1
    >>> plt.close(fig)
    """
    import matplotlib.pyplot as plt

    m = np.asarray(markov)
    ny, nu, L = m.shape
    t = (start + np.arange(L)) / fs * 1e3
    ref = np.max(np.abs(m))
    fig, axs = plt.subplots(ny, nu, figsize=(3.2 * nu, 2.4 * ny), sharex=True, squeeze=False)
    for i in range(ny):
        for j in range(nu):
            ax = axs[i, j]
            ax.plot(t, m[i, j] / ref, lw=0.9, label="from FRF")
            if true is not None:
                tt = np.asarray(true)
                ax.plot(
                    (true_start + np.arange(tt.shape[2])) / fs * 1e3,
                    tt[i, j] / ref,
                    "k--",
                    lw=0.7,
                    label="true",
                )
            ax.set_title(f"{labels[i % len(labels)]} ← f{labels[j % len(labels)]}", fontsize=8)
            ax.grid(True, lw=0.3)
            ax.tick_params(labelsize=7)
            if i == ny - 1:
                ax.set_xlabel("time [ms]", fontsize=7)
    title = f"impulse responses (normalised by {ref:.3g} m/N)"
    return _finish(fig, axs, true is not None, title, path)
