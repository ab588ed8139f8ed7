"""A collocated two-mass axis under feedback: a plant whose exact inverse is rational."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._basis import Basis
from ._builder import BasisBuilder
from ._rational import Denominator
from ._theta import Theta
from .plants import ClosedLoop
from .reference import Reference

__all__ = ["TwoMassAxis", "two_mass_axis"]

#: θ of the rational inverse: B(s) = b1 s + b2 s² + b3 s³ + b4 s⁴, A(s) = 1 + a1 s + a2 s².
NUMERATOR = (("b1", "vel_x"), ("b2", "acc_x"), ("b3", "jerk_x"), ("b4", "snap_x"))
DENOMINATOR = {"a1": {"x": "vel"}, "a2": {"x": "acc"}}


class TwoMassAxis(ClosedLoop):
    """A two-mass axis (motor, spring-damper, load) with the encoder on the motor, under
    PID + lead feedback: a :class:`ClosedLoop` whose exact inverse is rational.

    Made by :func:`two_mass_axis`. Motor mass m1 with viscous friction kv, load m2 coupled
    by stiffness k and damping c; input the motor force, output the motor position x1::

        G(s) = (m2 s² + c s + k) / (s [m1 m2 s³ + (m1 c + m2 c + kv m2) s² + ((m1 + m2) k
               + kv c) s + kv k])

    The zeros of G are the load's anti-resonance (√(k/m2)); the resonance is
    √(k(m1+m2)/(m1 m2)). The ideal feedforward of (II.1) makes e = S r − J f vanish:
    f = J⁻¹S r = G⁻¹ r, rational (no feedback in it)::

        G⁻¹(s) = B(s) / A(s),   A(s) = 1 + a1 s + a2 s²,   B(s) = b1 s + b2 s² + b3 s³ + b4 s⁴
        a1 = c/k, a2 = m2/k, b1 = kv, b2 = m1 + m2 + kv c/k,
        b3 = ((m1 + m2) c + kv m2)/k, b4 = m1 m2/k

    :attr:`rational_theta` holds these values, named as the columns of
    :meth:`numerator_basis` and :meth:`denominator`; :meth:`polynomial_basis` is the same
    numerator without a denominator (the paper's kind of basis, FIR-like in r).

    Attributes
    ----------
    params : dict
        m1, m2, k, c, kv (SI) and the frequencies f_antiresonance, f_resonance (Hz).
    rational_theta : Theta
        The exact inverse's θ = [b1, b2, b3, b4, a1, a2].
    """

    params: dict[str, float]
    rational_theta: Theta

    def __init__(self, G: Any, C: Any, params: dict[str, float], **kw: Any) -> None:
        super().__init__(G, C, **kw)
        self.params = dict(params)
        m1, m2, k, c, kv = (params[n] for n in ("m1", "m2", "k", "c", "kv"))
        theta = [kv, m1 + m2 + kv * c / k, ((m1 + m2) * c + kv * m2) / k, m1 * m2 / k, c / k, m2 / k]
        self.rational_theta = Theta(theta, [n for n, _ in NUMERATOR] + list(DENOMINATOR))

    def numerator_basis(self, reference: Reference, shift: float = 0.5) -> Basis:
        """B's columns b1 … b4 on ``reference`` (channel ``x``): velocity … snap, shifted by
        ``shift`` samples (half a sample compensates the zero-order hold)."""
        b = BasisBuilder(reference.renamed(["x"]), shift=shift)
        for name, term in NUMERATOR:
            b.add(name, x=term)
        return b.build()

    polynomial_basis = numerator_basis

    def denominator(self) -> Denominator:
        """A(θ_a) = 1 + a1·d/dt + a2·d²/dt² on the feedforward (row ``x``)."""
        return Denominator(DENOMINATOR, rows=["x"], fs=self.fs)

    def inverse_response(self, freqs: ArrayLike) -> NDArray[np.complex128]:
        """G⁻¹(j2πf) = B/A at ``freqs`` (Hz): the exact inverse's frequency response."""
        s = 2j * np.pi * np.asarray(freqs, dtype=np.float64)
        th = self.rational_theta
        num = th["b1"] * s + th["b2"] * s**2 + th["b3"] * s**3 + th["b4"] * s**4
        return np.asarray(num / (1 + th["a1"] * s + th["a2"] * s**2), dtype=np.complex128)

    def __repr__(self) -> str:
        p = self.params
        return (
            f"TwoMassAxis(fs={self.fs:g}, anti-resonance {p['f_antiresonance']:g} Hz, "
            f"resonance {p['f_resonance']:.4g} Hz)"
        )


def two_mass_axis(
    fs: float = 2000.0,
    *,
    m_motor: float = 1.0,
    m_load: float = 2.0,
    f_antiresonance: float = 30.0,
    damping: float = 0.02,
    kv: float = 5.0,
    bandwidth: float = 12.0,
    coulomb: float = 0.0,
    noise_std: float = 0.0,
    seed: int = 0,
) -> TwoMassAxis:
    """A collocated two-mass axis under feedback, sampled at ``fs`` (see :class:`TwoMassAxis`).

    Parameters
    ----------
    fs : float
        Sample rate in Hz.
    m_motor, m_load : float
        Motor and load mass in kg.
    f_antiresonance : float
        The load's anti-resonance √(k/m2)/2π in Hz (sets k); inside a fast task's band.
    damping : float
        Damping ratio ζ of the anti-resonance (sets c = 2ζ√(k m2)).
    kv : float
        Viscous friction of the motor in N·s/m.
    bandwidth : float
        Crossover of the PID + lead feedback on the motor position in Hz (tuned on the total
        mass; below the anti-resonance).
    coulomb : float
        Coulomb friction of the motor in N (smoothed over 1 mm/s): a force law of the loop,
        outside the rational inverse (0: none, the inverse is exact).
    noise_std : float
        White measurement noise on the encoder in m.
    seed : int
        Seed of the noise.

    Returns
    -------
    TwoMassAxis
        The closed loop (a :class:`Plant`), with its exact inverse (of the linear loop).

    Raises
    ------
    ValueError
        A non-positive mass, frequency or bandwidth, or a damping outside (0, 1).

    Notes
    -----
    The plant is discretised with a zero-order hold, the controller (PID + lead,
    C(s) = m ω_c²/3 · (s/(ω_c/3) + 1)/(s/(3ω_c) + 1) · (1 + ω_c/(10 s)) / (s/(10ω_c) + 1),
    m = m1 + m2) with Tustin's method.

    Examples
    --------
    >>> import milc
    >>> axis = milc.plants.two_mass_axis()
    >>> axis
    TwoMassAxis(fs=2000, anti-resonance 30 Hz, resonance 51.96 Hz)
    >>> {k: round(v, 8) for k, v in axis.rational_theta.as_dict().items()}  # G⁻¹ = B/A
    {'b1': 5.0, 'b2': 3.00106103, 'b3': 0.00077734, 'b4': 2.814e-05, 'a1': 0.00021221, 'a2': 2.814e-05}
    """
    from scipy.signal import cont2discrete, dlti

    vals = {"fs": fs, "m_motor": m_motor, "m_load": m_load, "f_antiresonance": f_antiresonance,
            "bandwidth": bandwidth}  # fmt: skip
    for name, v in vals.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TypeError(f"{name}: expected a float, got {type(v).__name__}")
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a finite value > 0, got {v!r}")
    if isinstance(damping, bool) or not isinstance(damping, (int, float)):
        raise TypeError(f"damping: expected a float, got {type(damping).__name__}")
    if not 0 < damping < 1:
        raise ValueError(f"damping: expected a value in (0, 1), got {damping!r}")
    for name, v in (("kv", kv), ("coulomb", coulomb)):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TypeError(f"{name}: expected a float, got {type(v).__name__}")
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: expected a finite value >= 0, got {v!r}")
    m1, m2 = float(m_motor), float(m_load)
    k = m2 * (2 * np.pi * f_antiresonance) ** 2
    c = 2 * damping * np.sqrt(k * m2)
    # states x1, v1, x2, v2
    A = np.array([
        [0, 1, 0, 0],
        [-k / m1, -(c + kv) / m1, k / m1, c / m1],
        [0, 0, 0, 1],
        [k / m2, c / m2, -k / m2, -c / m2],
    ])  # fmt: skip
    B = np.array([[0.0], [1 / m1], [0.0], [0.0]])
    Cm = np.array([[1.0, 0, 0, 0]])
    dt = 1.0 / fs
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, Cm, np.zeros((1, 1))), dt, "zoh")
    G = dlti(Ad, Bd, Cd, Dd, dt=dt)
    wc = 2 * np.pi * bandwidth
    m = m1 + m2
    # C(s) = gain (s/z + 1)/(s/p + 1) · (s + wi)/s · 1/(s/wr + 1)
    z, p, wi, wr = wc / 3, 3 * wc, wc / 10, 10 * wc
    gain = m * wc**2 / 3
    num = gain * np.polymul([1 / z, 1], [1, wi])
    den = np.polymul(np.polymul([1 / p, 1], [1, 0]), [1 / wr, 1])
    Cn, Cdn, _ = cont2discrete((num, den), dt, "bilinear")
    C = dlti(np.ravel(Cn), Cdn, dt=dt)
    params = {"m1": m1, "m2": m2, "k": float(k), "c": float(c), "kv": float(kv),
              "f_antiresonance": float(f_antiresonance),
              "f_resonance": float(np.sqrt(k * (m1 + m2) / (m1 * m2)) / (2 * np.pi))}  # fmt: skip
    fc = float(coulomb)

    def friction(t: float, y: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return -fc * np.tanh(v / 1e-3)

    return TwoMassAxis(G, C, params, force=friction if fc else None, noise_std=noise_std,
                       seed=seed)  # fmt: skip
