"""Robust monotonic convergence from a measured FRF: per frequency line, the largest singular
value of the trial-to-trial map with an uncertainty band from the FRF's σ."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._ilc import NormOptimalILC
from ._laws import Filter, FilterILC
from ._operators import BlockToeplitz

__all__ = ["RobustConvergence", "robust_convergence"]


@dataclass(frozen=True)
class RobustConvergence:
    """Per-line verdicts of :func:`robust_convergence`.

    ``freqs`` (nf,) Hz; ``nominal`` (nf,) σ̄(T(e^{jω})) with the measured Ĵ0; ``upper``
    (nf,) its bound over the uncertainty band; ``verdict`` (nf,) ``"guaranteed"`` (upper <
    1), ``"uncertain"`` (nominal < 1 <= upper) or ``"violated"`` (nominal >= 1). ``converges``
    is True when every line is guaranteed.
    """

    freqs: NDArray[np.float64]
    nominal: NDArray[np.float64]
    upper: NDArray[np.float64]
    verdict: NDArray[np.str_]

    @property
    def max_nominal(self) -> float:
        """max over ω of the nominal σ̄(T)."""
        return float(np.max(self.nominal))

    @property
    def max_upper(self) -> float:
        """max over ω of the bound."""
        return float(np.max(self.upper))

    @property
    def converges(self) -> bool:
        """Monotonic convergence guaranteed on every measured line."""
        return bool(np.all(self.verdict == "guaranteed"))


def operator_response(op: BlockToeplitz, freqs: NDArray[np.float64], fs: float) -> Any:
    """The DTFT Σ_k h(start + k) e^{−jω(start + k)} of an operator's Markov parameters,
    (nf, ny, nu) at ``freqs`` Hz."""
    m = np.asarray(op.markov)
    lags = op.start + np.arange(m.shape[2])
    phase = np.exp(-2j * np.pi * np.outer(freqs, lags) / fs)  # (nf, L)
    return np.einsum("fk,ijk->fij", phase, m)


def _filter_response(F: Filter | BlockToeplitz, freqs: Any, fs: float, c: int) -> Any:
    """(nf, c, c) diagonal for a Filter, the operator's DTFT for a BlockToeplitz."""
    if isinstance(F, BlockToeplitz):
        return operator_response(F, freqs, fs)
    h = F.frequency_response(freqs, fs)  # (rows, nf)
    h = np.broadcast_to(h, (c, freqs.size)) if h.shape[0] == 1 else h
    out = np.zeros((freqs.size, c, c), dtype=complex)
    idx = np.arange(c)
    out[:, idx, idx] = h.T
    return out


def _diag_weight(name: str, w: NDArray[np.float64], c: int) -> NDArray[np.float64]:
    if w.ndim == 2:
        raise ValueError(
            f"{name}: a per-sample weight has no frequency-domain equivalent; use a scalar "
            "or one value per channel"
        )
    return np.asarray(np.broadcast_to(w, (c,)), dtype=np.float64)


def robust_convergence(frf: Any, learner: Any, *, k: float = 3.0) -> RobustConvergence:
    """Monotonic convergence of a learning law on a measured FRF, line by line, with an
    uncertainty band of ``k``·σ per FRF entry.

    Parameters
    ----------
    frf : milc.ident.FRF
        The measured process sensitivity Ĵ0 (ny × nu) with σ per line.
    learner : FilterILC or NormOptimalILC
        ``FilterILC(Q, L)``: ``T(ω) = Q(ω)(I − L(ω)Ĵ0(ω))``. ``NormOptimalILC``: its
        frequency-domain equivalent (long trials, scalar or per-channel weights, the model Ĵ
        of its J): ``M = ĴᴴWeĴ + Wf + WΔf``, ``T(ω) = M⁻¹(ĴᴴWeĴ + WΔf) − M⁻¹ĴᴴWe Ĵ0(ω)``.
    k : float
        Width of the band in standard deviations (default 3).

    Returns
    -------
    RobustConvergence

    Raises
    ------
    TypeError
        Another learner or FRF type.
    ValueError
        Channel counts that do not match, per-sample weights (norm-optimal), ``k`` < 0.

    Notes
    -----
    ``T = T_nom − BΔ`` with ``B = QL`` (filter) or ``M⁻¹ĴᴴWe`` (norm-optimal) and
    ``|Δ_ij| <= k σ_ij``, so ``σ̄(T) <= σ̄(T_nom) + σ̄(B)·k·||σ||_F`` (exact for SISO disks):
    the bound ``upper``. ``max_ω σ̄(T) < 1`` is the frequency-domain condition for monotonic
    convergence in the ℓ2 norm of long trials (Bristow, Tharayil & Alleyne 2006; for the
    finite-time lifted law, (IV.9) is the exact test).

    Examples
    --------
    >>> import numpy as np, milc
    >>> from milc.ident import FRF
    >>> f = np.linspace(1, 400, 50)
    >>> H = (0.1 / (1 - 0.9 * np.exp(-2j * np.pi * f / 1000)))[None, None]
    >>> frf = FRF(f, H, np.ones(H.shape), 0.01 * np.abs(H), 1000.0, f[1] - f[0])
    >>> ilc = milc.FilterILC(milc.design_lowpass(100.0, 1000.0), milc.design_pd(0.5, 0.0, 1000.0))
    >>> milc.robust_convergence(frf, ilc).converges
    True
    """
    from .ident import FRF

    if not isinstance(frf, FRF):
        raise TypeError(f"frf: expected a milc.ident.FRF, got {type(frf).__name__}")
    if isinstance(k, bool) or not isinstance(k, int | float) or not k >= 0:
        raise ValueError(f"k: expected a number >= 0, got {k!r}")
    freqs = np.asarray(frf.freqs, dtype=np.float64)
    H0 = np.moveaxis(np.asarray(frf.H), 2, 0)  # (nf, ny, nu)
    ny, nu = H0.shape[1:]
    band = float(k) * np.sqrt(np.sum(np.asarray(frf.sigma) ** 2, axis=(0, 1)))  # (nf,)
    fs = float(frf.fs)
    if isinstance(learner, FilterILC):
        if ny != nu and not isinstance(learner.L, BlockToeplitz):
            raise ValueError(f"frf: a per-channel L needs ny == nu, got {ny} × {nu}")
        L = _filter_response(learner.L, freqs, fs, nu)
        Q = np.broadcast_to(np.eye(nu), (freqs.size, nu, nu))
        if learner.Q is not None:
            Q = _filter_response(learner.Q, freqs, fs, nu)
        if L.shape[1:] != (nu, ny):
            raise ValueError(
                f"frf: expected {L.shape[2]} outputs and {L.shape[1]} inputs, got {ny} × {nu}"
            )
        B = Q @ L
        T = Q - B @ H0
    elif isinstance(learner, NormOptimalILC):
        J = learner.J
        if (J.ny, J.nu) != (ny, nu):
            raise ValueError(f"frf: expected {J.ny} × {J.nu} to match J, got {ny} × {nu}")
        we, wf, wdf = (
            _diag_weight(nm, w, c)
            for nm, w, c in zip(("We", "Wf", "Wdf"), learner._weights, (ny, nu, nu), strict=True)
        )
        Hm = operator_response(J, freqs, fs)
        Hh = np.conj(np.swapaxes(Hm, 1, 2))
        G = Hh @ (we[:, None] * Hm)
        M = G + np.diag(wf + wdf)
        B = np.linalg.solve(M, Hh * we[None, None, :])
        T = np.linalg.solve(M, G + np.diag(wdf)) - B @ H0
    else:
        raise TypeError(
            "learner: expected a milc.FilterILC or a milc.NormOptimalILC, got "
            f"{type(learner).__name__}"
        )
    nominal = np.linalg.norm(T, ord=2, axis=(1, 2))
    upper = nominal + np.linalg.norm(B, ord=2, axis=(1, 2)) * band
    verdict = np.where(upper < 1, "guaranteed", np.where(nominal < 1, "uncertain", "violated"))
    return RobustConvergence(freqs, nominal, upper, verdict)
