"""Plots of FRFs and impulse responses (Figures C.1–C.3 style)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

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


def plot_frf(
    frf: FRF, *, true: FRF | None = None, labels: Sequence[str] = _AXES, path: str | None = None
) -> Any:
    """The ny×nu Bode magnitude matrix with coherence underneath each panel (Fig. C.1–C.2)."""
    import matplotlib.pyplot as plt

    ny, nu, _ = frf.H.shape
    fig, axs = plt.subplots(ny, nu, figsize=(3.2 * nu, 2.6 * ny), sharex=True, squeeze=False)
    ref = np.max(np.abs(frf.H))
    pos = frf.freqs > 0  # a log axis
    for i in range(ny):
        for j in range(nu):
            ax = axs[i, j]
            ax.semilogx(
                frf.freqs[pos],
                20 * np.log10(np.abs(frf.H[i, j, pos]) / ref + 1e-300),
                lw=1,
                label="estimate",
            )
            if true is not None:
                ax.semilogx(
                    true.freqs[true.freqs > 0],
                    20 * np.log10(np.abs(true.H[i, j, true.freqs > 0]) / ref + 1e-300),
                    "k--",
                    lw=0.8,
                    label="true",
                )
            ax2 = ax.twinx()
            ax2.semilogx(
                frf.freqs[pos], frf.coherence[i, j, pos], color="tab:orange", lw=0.6, alpha=0.7
            )
            ax2.set_ylim(0, 1.05)
            if j == nu - 1:
                ax2.set_ylabel("coherence", color="tab:orange", fontsize=7)
            ax2.tick_params(labelsize=6)
            ax.set_title(f"{labels[i % len(labels)]} ← f{labels[j % len(labels)]}", fontsize=8)
            ax.grid(True, which="both", lw=0.3)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel("|J0| [dB, normalised]", fontsize=7)
            if i == ny - 1:
                ax.set_xlabel("frequency [Hz]", fontsize=7)
    title = f"FRF of the process sensitivity (0 dB = {ref:.3g} m/N)"
    return _finish(fig, axs, true is not None, title, path)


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
    """The ny×nu impulse responses, normalised, time in ms (Fig. C.3 style)."""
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
