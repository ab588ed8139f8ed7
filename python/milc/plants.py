"""Plants: the protocol every trial loop, identification experiment and campaign drives, a
discrete closed loop built from one's own models for rehearsing on a model of one's machine,
and a collocated two-mass axis whose exact inverse is rational (:func:`two_mass_axis`).

A plant is anything with ``fs``, ``ny``, ``nu`` and ``run(reference, f)`` returning an object
with ``.y`` and ``.e`` (n, ny) (and, if it can, ``.u``): :class:`Plant`. The reference is
always a :class:`milc.reference.Reference` (``Reference.from_samples`` for logged or external
setpoints). The virtual wire bonder (:class:`milc.wirebonder.WireBonder`) and
:class:`ClosedLoop` are plants; a minimal one of your own::

    class MyStage:
        fs, ny, nu = 4000.0, 2, 2

        def run(self, reference, f):
            y = ...  # apply reference.pos and the feedforward f (n, 2) on the machine, measure
            return types.SimpleNamespace(y=y, e=reference.pos - y)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._builder import BasisBuilder
from ._operators import BlockToeplitz, state_space
from ._rational import Denominator
from ._theta import Theta
from ._validate import (
    as_float_array,
    as_int,
    as_positive,
    as_positive_int,
    as_real,
    check_nonnegative,
)
from .reference import Reference

__all__ = ["ClosedLoop", "Plant", "PlantTrial", "Trial", "TwoMassAxis", "two_mass_axis"]


@runtime_checkable
class PlantTrial(Protocol):
    """What a plant's ``run`` returns: the measured outputs ``y`` and the error ``e = r − y``,
    each (n, ny); plants that can also give the input ``u`` they applied.

    Parameters
    ----------
    *args, **kwargs
        A protocol is not instantiated: any object with ``y`` and ``e`` is a PlantTrial.

    Examples
    --------
    >>> import types
    >>> import numpy as np
    >>> from milc.plants import PlantTrial
    >>> isinstance(types.SimpleNamespace(y=np.zeros((3, 1)), e=np.zeros((3, 1))), PlantTrial)
    True
    """

    @property
    def y(self) -> NDArray[np.float64]:
        """The measured outputs, (n, ny)."""
        ...

    @property
    def e(self) -> NDArray[np.float64]:
        """The error ``r − y``, (n, ny)."""
        ...


@runtime_checkable
class Plant(Protocol):
    """A machine (real or simulated) under feedback that milc can run trials on.

    ``fs`` the sample rate (Hz), ``ny`` outputs, ``nu`` inputs; ``run(reference, f)`` runs one
    trial following ``reference`` (a :class:`milc.reference.Reference` of ``ny`` channels) with
    the feedforward ``f`` (n, nu) added at the plant input, and returns a :class:`PlantTrial`.

    Parameters
    ----------
    *args, **kwargs
        A protocol is not instantiated: any object with these members is a Plant
        (``isinstance`` checks that they are present).

    Examples
    --------
    A plant of one's own, here a pure gain of 0.5 on the feedforward:

    >>> import types
    >>> import numpy as np
    >>> import milc
    >>> class Gain:
    ...     fs, ny, nu = 1000.0, 1, 1
    ...     def run(self, reference, f):
    ...         y = 0.5 * np.asarray(f)
    ...         return types.SimpleNamespace(y=y, e=reference.pos - y)
    >>> isinstance(Gain(), milc.Plant)
    True
    >>> r = milc.reference.Reference.constant([1.0], 3, 1000.0)
    >>> Gain().run(r, np.full((3, 1), 2.0)).e[:, 0]
    array([0., 0., 0.])
    """

    @property
    def fs(self) -> float:
        """The sample rate in Hz."""
        ...

    @property
    def ny(self) -> int:
        """The number of outputs."""
        ...

    @property
    def nu(self) -> int:
        """The number of inputs."""
        ...

    def run(self, reference: Reference, f: NDArray[np.float64]) -> PlantTrial:
        """Run one trial following ``reference`` with the feedforward ``f``.

        Parameters
        ----------
        reference : milc.reference.Reference
            The setpoint, ``ny`` channels.
        f : ndarray, shape (n, nu)
            The feedforward added at the plant input (input units).

        Returns
        -------
        PlantTrial
            ``y`` and ``e`` (n, ny).

        Examples
        --------
        >>> import numpy as np, scipy.signal as sig
        >>> from milc.plants import ClosedLoop
        >>> from milc.reference import Reference
        >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
        >>> trial = plant.run(Reference.constant([0.0], 3, plant.fs), np.zeros((3, 1)))
        >>> trial.y.shape, trial.e.shape
        ((3, 1), (3, 1))
        """
        ...


@dataclass(frozen=True)
class Trial:
    """One trial of a :class:`ClosedLoop`: outputs ``y`` (n, ny), error ``e = r − y``, the
    plant input ``u`` (n, nu) (controller + feedforward + the force law's force), the
    feedforward ``f`` and the reference positions ``r``.

    Parameters
    ----------
    y : ndarray, shape (n, ny)
        Measured outputs (with the noise).
    e : ndarray, shape (n, ny)
        Error r − y.
    u : ndarray, shape (n, nu)
        Plant input.
    f : ndarray, shape (n, nu)
        The feedforward.
    r : ndarray, shape (n, ny)
        The reference positions.

    Examples
    --------
    >>> import numpy as np, scipy.signal as sig
    >>> from milc.plants import ClosedLoop
    >>> from milc.reference import Reference
    >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
    >>> trial = plant.run(Reference.constant([1.0], 4, plant.fs), np.ones((4, 1)))
    >>> trial.e[:, 0], trial.u[:, 0]  # this f holds y at r: u = C e + f = f
    (array([0., 0., 0., 0.]), array([1., 1., 1., 1.]))
    """

    y: NDArray[np.float64]
    e: NDArray[np.float64]
    u: NDArray[np.float64]
    f: NDArray[np.float64]
    r: NDArray[np.float64]


#: ``force(t, y, v) -> (nu,)``: a force the plant adds to its input at time t, from the
#: outputs y and their velocities v (backward differences), e.g. Coulomb friction.
ForceLaw = Callable[[float, NDArray[np.float64], NDArray[np.float64]], ArrayLike]


class ClosedLoop:
    """A discrete closed loop from one's own plant and controller models: a :class:`Plant`.

    Parameters
    ----------
    G : discrete LTI model (python-control ``StateSpace``/``TransferFunction`` or SciPy
        ``dlti``), ``nu`` inputs → ``ny`` outputs, strictly proper (no direct feedthrough:
        the measurement at sample k does not depend on the input at k). MIMO models as state
        space.
    C : discrete LTI controller, ``ny`` errors → ``nu`` commands, same sample time.
    force : callable ``force(t, y, v) -> (nu,)``, optional
        A force added to the plant input at every sample (the loop's nonlinearity, e.g.
        Coulomb friction ``-fc * np.tanh(v / v_c)`` on an axis); ``y`` are the measured
        outputs, ``v`` their velocities by backward differences (0 at the first sample).
    noise_std : float or (ny,)
        Standard deviation of white measurement noise added to ``y`` (seeded).
    seed : int
        Seed of the noise; trial k of this object uses noise stream k.

    Raises
    ------
    ValueError
        G not strictly proper, C not from G's outputs to its inputs, different sample times,
        an unstable loop (the message gives the spectral radius), a negative or non-finite
        ``noise_std``.
    TypeError
        A model milc does not read, or a ``force`` that is not callable.

    Notes
    -----
    Per sample k, with x_G, x_C the plant's and the controller's states::

        y_k = C_G x_G,k + n_k                     (measured, n_k the noise)
        e_k = r_k − C_G x_G,k                     (the controller acts without the noise)
        u_k = C_C x_C,k + D_C e_k + f_k + force(t_k, y_k, v_k)
        x_G,k+1 = A_G x_G,k + B_G u_k,   x_C,k+1 = A_C x_C,k + B_C e_k

    A trial starts in the loop's steady state at r(0) and f(0) (plus the force law's force
    there). :meth:`process_sensitivity` gives J0 = (I + GC)⁻¹G from f to y of the linear loop
    (without the force law) (II.1). The loop runs in the plant crate; a force law is called
    back at every sample.

    Examples
    --------
    >>> import numpy as np, scipy.signal as sig
    >>> from milc.plants import ClosedLoop
    >>> from milc.reference import Reference
    >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
    >>> trial = plant.run(Reference.constant([1.0], 5, plant.fs))
    >>> np.round(trial.y[:, 0], 6)  # the steady state of r = 1: y = 2/3
    array([0.666667, 0.666667, 0.666667, 0.666667, 0.666667])
    """

    def __init__(
        self,
        G: Any,
        C: Any,
        *,
        force: ForceLaw | None = None,
        noise_std: ArrayLike = 0.0,
        seed: int = 0,
    ) -> None:
        self._models = (state_space(G, "G"), state_space(C, "C"))
        self._core = _milc.ClosedLoopCore(*self._models)
        if force is not None and not callable(force):
            raise TypeError(
                f"force: expected a callable force(t, y, v), got {type(force).__name__}"
            )
        self._force = force
        ny = self._core.ny
        noise = np.broadcast_to(as_float_array("noise_std", noise_std), (ny,)).astype(np.float64)
        check_nonnegative("noise_std", noise)
        self._noise = noise
        self._seed = as_int("seed", seed, 0, 2**63 - 1)
        self._next_trial = 0

    @property
    def fs(self) -> float:
        """Sample rate in Hz (1/dt of the models).

        Examples
        --------
        >>> import scipy.signal as sig
        >>> from milc.plants import ClosedLoop
        >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
        >>> plant.fs
        1000.0
        """
        return float(self._core.fs)

    @property
    def ny(self) -> int:
        """Number of outputs.

        Examples
        --------
        >>> import scipy.signal as sig
        >>> from milc.plants import ClosedLoop
        >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
        >>> plant.ny
        1
        """
        return int(self._core.ny)

    @property
    def nu(self) -> int:
        """Number of inputs.

        Examples
        --------
        >>> import scipy.signal as sig
        >>> from milc.plants import ClosedLoop
        >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
        >>> plant.nu
        1
        """
        return int(self._core.nu)

    def process_sensitivity(self, n: int) -> BlockToeplitz:
        """J0 = (I + GC)⁻¹G from the feedforward to the outputs (II.1), n samples, as a
        :class:`milc.BlockToeplitz` (the linear loop: the force law is not part of it)
        carrying the loop's state space as its realisation, so that
        :class:`milc.NormOptimalILC` solves exactly (``method="riccati"``).

        Parameters
        ----------
        n : int
            Trial length in samples.

        Returns
        -------
        milc.BlockToeplitz
            J0, (ny·n, nu·n) lifted, with a realisation.

        Raises
        ------
        ValueError
            ``n`` not positive.

        Examples
        --------
        >>> import scipy.signal as sig
        >>> from milc.plants import ClosedLoop
        >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
        >>> J0 = plant.process_sensitivity(4)
        >>> J0.markov[0, 0]  # 0.1 z⁻¹ / (1 − 0.7 z⁻¹)
        array([0.   , 0.1  , 0.07 , 0.049])
        """
        n = as_positive_int("n", n)
        A, B, C, D = self._core.sensitivity_state_space()
        return BlockToeplitz._from_state_space(A, B, C, D, n)

    def run(self, reference: Reference, f: ArrayLike | None = None) -> Trial:
        """One trial following ``reference`` with the feedforward ``f`` (n, nu) (default 0).

        Parameters
        ----------
        reference : milc.reference.Reference
            The setpoint, ``ny`` channels.
        f : array_like, shape (n, nu), optional
            The feedforward added at the plant input.

        Returns
        -------
        Trial
            The trial's signals.

        Raises
        ------
        TypeError
            ``reference`` is not a :class:`milc.reference.Reference`.
        ValueError
            A reference of the wrong number of channels, ``f`` of the wrong shape or not
            finite, a force law whose value is not ``nu`` finite numbers (the message gives
            the time).
        milc.SimulationError
            The loop's signals left the floating-point range (the message names the sample).

        Examples
        --------
        >>> import numpy as np
        >>> from milc.reference import Reference
        >>> import scipy.signal as sig
        >>> from milc.plants import ClosedLoop
        >>> plant = ClosedLoop(sig.dlti([0.1], [1, -0.9], dt=1e-3), sig.dlti([2.0], [1], dt=1e-3))
        >>> f = np.zeros((4, 1)); f[1:] = 1.0
        >>> trial = plant.run(Reference.constant([0.0], 4, plant.fs), f)
        >>> np.round(trial.y[:, 0], 4)  # J0 f: the step response, one sample late
        array([0.  , 0.  , 0.1 , 0.17])
        """
        if not isinstance(reference, Reference):
            raise TypeError(
                f"reference: expected a milc.reference.Reference, got {type(reference).__name__}"
                " (Reference.from_samples makes one from sampled positions)"
            )
        if reference.channels != self.ny:
            raise ValueError(f"reference: expected {self.ny} channels, got {reference.channels}")
        r = np.asarray(reference.pos)
        n = r.shape[0]
        ff = np.zeros((n, self.nu)) if f is None else as_float_array("f", f)
        rng = np.random.default_rng([self._seed, self._next_trial])
        noise = rng.standard_normal((n, self.ny)) * self._noise if np.any(self._noise) else None
        y, u = self._core.run(r, ff, noise, float(reference.t0), self._force)
        self._next_trial += 1  # a trial that raised did not use its noise stream
        return Trial(y=y, e=r - y, u=u, f=np.array(ff), r=np.array(r))

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        del state["_core"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._core = _milc.ClosedLoopCore(*self._models)

    def __repr__(self) -> str:
        return f"ClosedLoop(ny={self.ny}, nu={self.nu}, fs={self.fs:g})"


def _loop_radius(G: Any, C: Any) -> float:
    """The spectral radius of the discrete loop of the plant G and the controller C (as for
    :class:`ClosedLoop`), stable or not: < 1 means stable."""
    return float(_milc.closed_loop_radius(state_space(G, "G"), state_space(C, "C")))


# -- a collocated two-mass axis: a closed loop whose exact inverse is rational -------------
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

    Parameters
    ----------
    G, C : discrete LTI models
        The plant and the controller (as for :class:`ClosedLoop`).
    params : dict
        m1, m2, k, c, kv (SI) and the frequencies f_antiresonance, f_resonance (Hz).
    **kw
        ``force``, ``noise_std``, ``seed`` of :class:`ClosedLoop`.

    Examples
    --------
    >>> from milc.plants import two_mass_axis
    >>> axis = two_mass_axis()
    >>> round(axis.params["f_resonance"], 2)
    51.96
    """

    params: dict[str, float]
    rational_theta: Theta

    def __init__(self, G: Any, C: Any, params: dict[str, float], **kw: Any) -> None:
        super().__init__(G, C, **kw)
        self.params = dict(params)
        m1, m2, k, c, kv = (params[n] for n in ("m1", "m2", "k", "c", "kv"))
        theta = [
            kv,
            m1 + m2 + kv * c / k,
            ((m1 + m2) * c + kv * m2) / k,
            m1 * m2 / k,
            c / k,
            m2 / k,
        ]
        self.rational_theta = Theta(theta, [n for n, _ in NUMERATOR] + list(DENOMINATOR))

    def numerator_basis(self, reference: Reference, shift: float = 0.5) -> Basis:
        """B's columns b1 … b4 on ``reference`` (channel ``x``): velocity … snap, shifted by
        ``shift`` samples (half a sample compensates the zero-order hold).

        Parameters
        ----------
        reference : milc.reference.Reference
            The task, one channel (renamed ``x``).
        shift : float
            Time-delay compensation in samples.

        Returns
        -------
        milc.Basis
            Columns b1 … b4 on row ``x``.

        Examples
        --------
        >>> from milc.plants import two_mass_axis
        >>> from milc.reference import point_to_point
        >>> axis = two_mass_axis()
        >>> psi = axis.numerator_basis(point_to_point([0.01], 0.1, 0.02, 400, axis.fs))
        >>> psi.names
        ('b1', 'b2', 'b3', 'b4')
        """
        b = BasisBuilder(reference.renamed(["x"]), shift=shift)
        for name, term in NUMERATOR:
            b.add(name, x=term)
        return b.build()

    polynomial_basis = numerator_basis

    def denominator(self) -> Denominator:
        """A(θ_a) = 1 + a1·d/dt + a2·d²/dt² on the feedforward (row ``x``).

        Returns
        -------
        milc.Denominator
            The denominator of the exact inverse, parameters a1, a2.

        Examples
        --------
        >>> from milc.plants import two_mass_axis
        >>> two_mass_axis().denominator().names
        ('a1', 'a2')
        """
        return Denominator(DENOMINATOR, rows=["x"], fs=self.fs)

    def inverse_response(self, freqs: ArrayLike) -> NDArray[np.complex128]:
        """G⁻¹(j2πf) = B/A at ``freqs`` (Hz): the exact inverse's frequency response.

        Parameters
        ----------
        freqs : array_like of float
            Frequencies in Hz.

        Returns
        -------
        ndarray of complex
            B/A at ``freqs`` (N/m), the shape of ``freqs``.

        Examples
        --------
        >>> from milc.plants import two_mass_axis
        >>> axis = two_mass_axis()
        >>> bool(abs(axis.inverse_response(30.0)) > abs(axis.inverse_response(20.0)))
        True
        """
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
    >>> th = axis.rational_theta  # G⁻¹ = B/A
    >>> th.names
    ('b1', 'b2', 'b3', 'b4', 'a1', 'a2')
    >>> float(th["a2"]) == axis.params["m2"] / axis.params["k"]  # a2 = m2/k
    True
    """
    from scipy.signal import cont2discrete, dlti

    for name, v in (
        ("fs", fs),
        ("m_motor", m_motor),
        ("m_load", m_load),
        ("f_antiresonance", f_antiresonance),
        ("bandwidth", bandwidth),
    ):
        as_positive(name, v)
    if not 0 < as_real("damping", damping) < 1:
        raise ValueError(f"damping: expected a value in (0, 1), got {damping!r}")
    for name, v in (("kv", kv), ("coulomb", coulomb)):
        if as_real(name, v) < 0:
            raise ValueError(f"{name}: expected a number >= 0, got {v!r}")
    m1, m2 = float(m_motor), float(m_load)
    k = m2 * (2 * np.pi * f_antiresonance) ** 2
    c = 2 * damping * np.sqrt(k * m2)
    # states x1, v1, x2, v2
    A = np.array(
        [
            [0, 1, 0, 0],
            [-k / m1, -(c + kv) / m1, k / m1, c / m1],
            [0, 0, 0, 1],
            [k / m2, c / m2, -k / m2, -c / m2],
        ]
    )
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
    params = {
        "m1": m1,
        "m2": m2,
        "k": float(k),
        "c": float(c),
        "kv": float(kv),
        "f_antiresonance": float(f_antiresonance),
        "f_resonance": float(np.sqrt(k * (m1 + m2) / (m1 * m2)) / (2 * np.pi)),
    }
    fc = float(coulomb)

    def friction(t: float, y: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return -fc * np.tanh(v / 1e-3)

    return TwoMassAxis(G, C, params, force=friction if fc else None, noise_std=noise_std, seed=seed)
