"""From measurement to model: multisine experiments, MIMO FRFs, impulse responses, J (App. C).

The paper measures the FRF of the process sensitivity J0 = S0·G with random-phase multisines
and Welch averaging, and takes J from the inverse Fourier transform of FRF data up to half
the Nyquist frequency (Appendix C). This module chains the whole way (``plant`` any
:class:`milc.Plant`, ``reference`` the setpoint it follows meanwhile)::

    ms = multisine(fs=10e3, n_period=2000, f_min=5, f_max=2500, nu=3, periods=6)
    data = run_experiment(plant, ms, reference)
    frf = estimate_frf(data)                                # periodic averaging
    J = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), n, fs)

Conventions: ``freqs`` in Hz; ``H`` complex of shape (ny, nu, nf) as python-control's
frequency responses; an FRF is the DTFT of the Markov parameters,
``H(f) = Σ_k h(k) exp(-2πi f k / fs)``.
"""

from __future__ import annotations

from ._design import Design, Multisine, multisine
from ._estimate import FRF, estimate_frf, frf_welch
from ._experiment import ExperimentData, run_experiment, scan
from ._impulse import TimeLimitWarning, impulse_response
from ._plots import plot_frf, plot_impulse

__all__ = [
    "FRF",
    "Design",
    "ExperimentData",
    "Multisine",
    "TimeLimitWarning",
    "estimate_frf",
    "frf_welch",
    "impulse_response",
    "multisine",
    "plot_frf",
    "plot_impulse",
    "run_experiment",
    "scan",
]
