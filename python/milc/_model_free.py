"""A step size for model-free gradient ILC: σ̄(We^½J0)² estimated by power iteration through
the plant (one trial for J0·v, the time-reversed experiments of
:func:`milc.model_free_gradient` for J0ᵀ·w), without a model."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._laws import _error_weight, _extended, _pattern, _plant_error, _probe_setup, _transposed
from ._validate import as_iterations, as_positive

__all__ = ["model_free_step"]


def model_free_step(
    plant: Any,
    reference: Any,
    f: ArrayLike,
    We: Any = 1.0,
    *,
    iterations: int | None = None,
    safety: float = 1.0,
    pattern: ArrayLike | None = None,
    amplitude: float | None = None,
    seed: int = 0,
) -> tuple[float, float]:
    """The step β of model-free gradient ILC, ``f_{j+1} = f_j + β·J0ᵀWe e_j``, measured.

    Power iteration on ``J0ᵀWeJ0`` through the plant: from a random unit feedforward change
    v, one trial gives ``J0·v`` (the change of the error, sign reversed), the time-reversed
    experiments of :func:`milc.model_free_gradient` give ``z = J0ᵀWe(J0·v)``, and
    ``‖z‖/‖v‖ <= σ̄(We^½J0)²`` is the estimate s²; v ← z/‖z‖.

    Parameters
    ----------
    plant : Plant
        The machine: ``run(reference, f)`` (:class:`milc.Plant`).
    reference : milc.reference.Reference
        The trial's reference (n samples).
    f : (n, nu)
        The feedforward around which the plant is probed (the current one).
    We : float, (ny,) or (n, ny)
        Diagonal error weight, as in :class:`milc.GradientILC`.
    iterations : int, optional
        Power steps k, 1 to 10 000 (milc's bound on every iteration count). Default:
        ``ceil(log2(√(n·nu)/1e-3))``, for which the chance that s² < σ̄²/2 is about 1e-3 or
        less (see Notes).
    safety : float
        ``β = safety/s²``, 0 < safety <= 1.
    pattern : bool array (ny, nu), optional
        Which blocks of J0 can be non-zero, as in :func:`milc.model_free_gradient`.
    amplitude : float, optional
        Peak, in input units, of each injected signal (default: max|f|, or 1 when f = 0);
        the products are scaled back, so it matters only for noise and saturation.
    seed : int
        Seed of the random start vector.

    Returns
    -------
    beta : float
        ``safety/s²``.
    sigma_max : float
        The estimate s of σ̄(We^½J0) (a lower bound for a noise-free LTI plant).

    Raises
    ------
    TypeError, ValueError
        Bad signals, weights, pattern, iterations (< 1), safety (not in (0, 1]) or
        amplitude; nothing is run on the plant then.

    Notes
    -----
    With J0 the true process sensitivity, ``We^½e_{j+1} = (I − βWe^½J0J0ᵀWe^½)We^½e_j``
    converges monotonically in ‖·‖_We for every trial exactly when ``0 < β <= 2/σ̄²``
    (:class:`milc.GradientILC`). The estimate never exceeds σ̄² on a noise-free LTI plant,
    so ``β = safety/s²`` is safe as long as ``s² >= (safety/2)·σ̄²``: with safety = 1 the
    estimate may be wrong by a factor of up to 2. For a start vector uniformly distributed on
    the sphere, the chance that k power steps leave s² below ``(1 − ε)σ̄²`` decays about as
    ``√d·(1 − ε)^k`` (d = n·nu; Kuczyński & Woźniakowski, SIAM J. Matrix Anal. Appl. 13,
    1992), the default k makes it about 1e-3 for ε = 1/2; a smaller safety widens the margin.
    Measurement noise adds its own energy to ``J0·v`` and so tends to raise s², which lowers
    β (safe, slower); nonlinearities make it the σ̄ of the linearisation along the trial.

    Cost in trials: 1 (the trial at f) + k·(1 + g), g the experiments per transposed product
    (ny·nu for a full MIMO J0, 1 for SISO or a decoupled square J0): 1 + 2k for SISO. Like
    :func:`milc.model_free_gradient`, it assumes the plant starts every trial at rest at
    r(0), f(0) and repeats.

    Examples
    --------
    >>> import numpy as np, scipy.signal as sig, milc
    >>> from milc.plants import ClosedLoop
    >>> from milc.reference import Reference
    >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
    >>> r = Reference.from_samples(np.sin(np.linspace(0, 3, 40))[:, None], 1000.0)
    >>> beta, s = milc.model_free_step(plant, r, np.zeros((40, 1)), iterations=30)
    >>> J0 = plant.process_sensitivity(40).to_dense()
    >>> bool(abs(s - np.linalg.norm(J0, 2)) < 1e-3 * s), bool(beta * s**2 == 1.0)
    (True, True)
    """
    ny, nu, n, ff = _probe_setup(plant, reference, f)
    w = _error_weight(We, n, ny)
    pat = _pattern(pattern, ny, nu)
    k = (
        math.ceil(math.log2(math.sqrt(n * nu) / 1e-3))
        if iterations is None
        else as_iterations("iterations", iterations)
    )
    sf = as_positive("safety", safety)
    if sf > 1.0:
        raise ValueError(f"safety: expected a value in (0, 1], got {safety}")
    if amplitude is not None:
        amp = as_positive("amplitude", amplitude)
    else:
        peak = float(np.max(np.abs(ff))) if ff.size else 0.0
        amp = peak if peak > 0 else 1.0
    e0 = _plant_error(plant, reference, ff, ny)
    # J0·v on the reference extended by one sample at rest, as the transposed experiments
    # do: v(0) then does not move the trial's initial state; [e(0), e] is the baseline
    ext = _extended(reference)
    f_ext = np.vstack([ff[:1], ff])
    v = np.random.default_rng(seed).standard_normal((n, nu))
    v /= np.linalg.norm(v)
    s2 = 0.0
    for _ in range(k):
        c = amp / float(np.max(np.abs(v)))
        f_ext[1:] = ff + c * v
        ev = _plant_error(plant, ext, f_ext, ny)[1:]
        y = (e0 - ev) / c  # J0 v
        z = _transposed(plant, reference, ff, e0, w * y, pat, amp)  # J0ᵀ We J0 v
        nz = float(np.linalg.norm(z))
        if not nz > 0:
            break
        s2 = max(s2, nz)
        v = z / nz
    if not s2 > 0:
        raise ValueError("plant: the feedforward does not change the error (J0 = 0 here)")
    return sf / s2, math.sqrt(s2)
