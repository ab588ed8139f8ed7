"""Machine families: generated motion stages for testing every law on machines that are not
the wire bonder.

A member (:class:`Stage`) is a multi-axis stage under per-axis feedback, built from physics a
motion engineer recognises:

- rigid axes, linear (force N → position m) or rotary (torque N·m → angle rad), so inputs and
  outputs of one machine differ in units and gains by decades (a 20 kg carriage beside a
  0.05 kg·m² rotary axis);
- input coupling between axes (a force applied off the centre of mass is also a torque, a
  racking force from one axis on another), in the units of the axes it couples;
- lightly damped structural modes (0.5–2 % damping) seen by several axes, collocated on each
  axis's own actuator and sensor (an anti-resonance below each resonance) and coupling axes
  with the signs of their mode shapes;
- viscous friction in the linear model and Coulomb friction as a force law of the loop;
- a measurement delay of whole samples;
- PID + lead feedback per axis, tuned on the axis's rigid mass or inertia, with a notch at each
  mode in each loop.

The plant is discretised with a zero-order hold, the controller with the bilinear transform
(notches prewarped to their frequency); both are SciPy state-space models, so a member needs
neither python-control nor a realisation of a transfer-function matrix. :meth:`Stage.plant`
is a :class:`milc.plants.ClosedLoop` (a :class:`milc.Plant`); :meth:`Stage.process_sensitivity`
is its exact lifted J0 = (I + GC)⁻¹G (II.1) of the linear loop.

:func:`planar_stage` is a fixed member (a 3-DoF planar stage x, y, rz at 5 kHz with a 180 Hz
mode); :func:`draw` draws one member at random and :func:`family` several, each from its own
seed (:meth:`numpy.random.SeedSequence.spawn`), so a test or a benchmark names its machines by
seed.

:func:`selection_problem` poses a basis-selection problem with a known answer on a member: a
feedforward of a few terms of :func:`milc.candidate_library`, noisy feedback-only trials and
noise-free held-out setpoints, for testing :func:`milc.select_basis` against the oracle.

Examples
--------
>>> from milc import families
>>> st = families.planar_stage()
>>> st.names, st.input_units, st.output_units
(('x', 'y', 'rz'), ('N', 'N', 'N·m'), ('m', 'm', 'rad'))
>>> J = st.process_sensitivity(500)
>>> J.markov.shape, float(abs(J.markov[:, :, :2]).max())  # strictly proper, one sample delay
((3, 3, 500), 0.0)
>>> [s.names for s in families.family(3, seed=7)]
[('x', 'y'), ('x', 'y', 'z', 'rz'), ('x', 'y', 'z')]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._builder import BasisSpec
from ._operators import BlockToeplitz
from ._select import candidate_library
from ._theta import Theta

if TYPE_CHECKING:  # SciPy's signal module costs a second to import: loaded when used
    import scipy.signal

from ._validate import (
    as_float_array,
    as_int,
    as_positive,
    as_positive_int,
    as_real,
    as_seed,
    check_finite,
    check_nonnegative,
)
from .plants import ClosedLoop, _loop_radius
from .reference import Reference, point_to_point

__all__ = [
    "Axis",
    "Mode",
    "SelectionProblem",
    "Stage",
    "draw",
    "family",
    "planar_stage",
    "selection_problem",
]

#: Inclusive ranges :func:`draw` samples from, one place for every generated member.
RANGES: dict[str, tuple[float, float]] = {
    "axes": (2, 4),  # number of axes
    "modes": (1, 2),  # lightly damped modes
    "delay": (0, 2),  # measurement delay, samples
    "mass": (2.0, 40.0),  # kg, linear axes (log-uniform)
    "inertia": (0.005, 0.5),  # kg·m², rotary axes (log-uniform)
    "mode_freq": (100.0, 400.0),  # Hz (log-uniform)
    "mode_damping": (0.005, 0.02),
    "participation": (0.05, 0.6),  # |α|: the mode's share of an axis's compliance
    "bandwidth": (0.1, 0.2),  # crossover as a fraction of the lowest mode's frequency
    "coupling": (0.0, 0.05),  # force → force between linear axes (N/N)
    "lever": (0.0, 0.05),  # force → torque on a rotary axis, relative (see draw)
    "viscous": (0.5, 5.0),  # c/m, 1/s
    "coulomb": (0.05, 0.5),  # Coulomb force / mass (or inertia), m/s² (rad/s²)
    "stroke_linear": (0.005, 0.02),  # m
    "stroke_rotary": (0.005, 0.02),  # rad
}

_LINEAR_NAMES = ("x", "y", "z")
_ROTARY_NAMES = ("rz", "rx", "ry")


@dataclass(frozen=True)
class Axis:
    """One rigid axis of a :class:`Stage`.

    Parameters
    ----------
    name : str
        The axis's channel name (``"x"``, ``"rz"``, …).
    rotary : bool
        A rotary axis (torque N·m → angle rad); else linear (force N → position m).
    mass : float
        Mass (kg) or inertia (kg·m²) the axis's actuator drives, > 0.
    viscous : float
        Viscous friction (N·s/m or N·m·s/rad), >= 0.
    coulomb : float
        Coulomb friction (N or N·m), >= 0, smoothed as ``−coulomb·tanh(v / v_c)`` with
        ``v_c`` = 1 mm/s (1 mrad/s).
    stroke : float
        The distance (m or rad) of the axis's move in :meth:`Stage.reference`.

    Raises
    ------
    TypeError
        An empty or non-str name, a ``rotary`` that is not a bool.
    ValueError
        A mass or stroke that is not positive, a negative friction.

    Examples
    --------
    >>> from milc.families import Axis
    >>> rz = Axis("rz", rotary=True, mass=0.08, viscous=0.05)
    >>> rz.input_unit, rz.output_unit
    ('N·m', 'rad')
    """

    name: str
    rotary: bool
    mass: float
    viscous: float = 0.0
    coulomb: float = 0.0
    stroke: float = 0.01

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"name: expected a non-empty str, got {self.name!r}")
        if not isinstance(self.rotary, bool):
            raise TypeError(f"rotary: expected a bool, got {type(self.rotary).__name__}")
        as_positive(f"axis {self.name!r}: mass", self.mass)
        as_positive(f"axis {self.name!r}: stroke", self.stroke)
        for what in ("viscous", "coulomb"):
            if as_real(f"axis {self.name!r}: {what}", getattr(self, what)) < 0:
                raise ValueError(f"axis {self.name!r}: {what}: expected >= 0")

    @property
    def input_unit(self) -> str:
        """``"N·m"`` for a rotary axis, ``"N"`` for a linear one.

        Examples
        --------
        >>> from milc.families import Axis
        >>> Axis("x", rotary=False, mass=25.0).input_unit
        'N'
        """
        return "N·m" if self.rotary else "N"

    @property
    def output_unit(self) -> str:
        """``"rad"`` for a rotary axis, ``"m"`` for a linear one.

        Examples
        --------
        >>> from milc.families import Axis
        >>> Axis("x", rotary=False, mass=25.0).output_unit
        'm'
        """
        return "rad" if self.rotary else "m"


@dataclass(frozen=True)
class Mode:
    """A lightly damped structural mode of a :class:`Stage`.

    Parameters
    ----------
    freq : float
        Natural frequency (Hz), > 0.
    damping : float
        Damping ratio ζ, in (0, 1).
    participation : sequence of float
        One signed α per axis: the mode adds ``α_i α_j``-weighted compliance
        ``sign(α_i α_j)·sqrt(|α_i α_j| / (m_i m_j)) / (s² + 2ζωs + ω²)`` from input j to output
        i, so ``|α_i|`` is the mode's share of axis i's high-frequency compliance (an
        anti-resonance below the resonance on each axis) and the signs of two axes' α give
        the sign of the coupling the mode adds between them.

    Raises
    ------
    ValueError
        A frequency that is not positive, a damping outside (0, 1), participations that are
        not finite.

    Examples
    --------
    >>> from milc.families import Mode
    >>> Mode(180.0, 0.01, [0.3, -0.2])
    Mode(freq=180.0, damping=0.01, participation=(0.3, -0.2))
    """

    freq: float
    damping: float
    participation: tuple[float, ...]

    def __post_init__(self) -> None:
        as_positive("mode: freq", self.freq)
        z = as_real("mode: damping", self.damping)
        if not 0 < z < 1:
            raise ValueError(f"mode: damping: expected a ratio in (0, 1), got {z}")
        p = as_float_array("mode: participation", self.participation)
        if p.ndim != 1:
            raise ValueError("mode: participation: expected one finite value per axis")
        check_finite("mode: participation", p)
        object.__setattr__(self, "participation", tuple(float(v) for v in p))


@dataclass(frozen=True)
class Stage:
    """A generated motion stage under per-axis PID + lead feedback: a member of the family.

    Parameters
    ----------
    axes : sequence of Axis
        The rigid axes; their names are the channel names of inputs and outputs.
    modes : sequence of Mode
        Structural modes (each with one participation per axis).
    coupling : array (nu, nu), optional
        The input matrix (kept as a tuple of rows; :attr:`coupling_matrix` as an array):
        axis i's generalised force is ``Σ_j coupling[i, j]·u_j``, with ones
        on the diagonal (default: the identity). Off-diagonal entries are in the units of the
        axes they couple (N/N between linear axes, m from a force to a torque).
    delay : int
        Measurement delay in samples, >= 0.
    bandwidth : float or sequence of float
        Crossover frequency (Hz) of each axis's loop.
    notch : bool
        A notch at each mode (below half the Nyquist frequency) in each loop.
    fs : float
        Sample rate (Hz).
    noise_std : float or sequence of float
        Standard deviation of white measurement noise per output (m or rad).

    Notes
    -----
    Continuous model per axis i: ``m_i p̈_i + c_i ṗ_i = g_i`` with ``g = coupling·u``; per mode
    k: ``q̈_k + 2ζ_kω_k q̇_k + ω_k² q_k = φ_kᵀ g`` with ``φ_{k,i} = sign(α_i)·sqrt(|α_i| / m_i)``;
    outputs ``y_i = p_i + Σ_k φ_{k,i} q_k``, measured ``delay`` samples late. Controller per
    axis: ``C_i(s) = m_i ω_c²/3 · (s/(ω_c/3) + 1)/(s/(3ω_c) + 1) · (1 + ω_c/(10 s)) /
    (s/(10 ω_c) + 1)`` times a notch ``(s² + 2·0.02·ω s + ω²)/(s² + 2·0.5·ω s + ω²)`` at each
    mode, ω_c = 2π·bandwidth.

    Examples
    --------
    A two-axis gantry: a linear axis and a rotary one, one mode seen by both:

    >>> from milc.families import Axis, Mode, Stage
    >>> st = Stage((Axis("x", False, 20.0), Axis("rz", True, 0.05)),
    ...            (Mode(150.0, 0.01, (0.3, 0.2)),), bandwidth=20.0)
    >>> st
    Stage(axes=['x', 'rz'], units=['m', 'rad'], modes=[150 Hz/1 %], delay=0, notch=True, fs=5000)
    >>> st.closed_loop_radius() < 1
    True
    """

    axes: tuple[Axis, ...]
    modes: tuple[Mode, ...] = ()
    coupling: Any = None
    delay: int = 0
    bandwidth: tuple[float, ...] | float = 20.0
    notch: bool = True
    fs: float = 5000.0
    noise_std: tuple[float, ...] | float = 0.0

    def __post_init__(self) -> None:
        axes = tuple(self.axes)
        if not axes or not all(isinstance(a, Axis) for a in axes):
            raise TypeError("axes: expected a non-empty sequence of milc.families.Axis")
        names = [a.name for a in axes]
        if len(set(names)) != len(names):
            raise ValueError(f"axes: expected distinct names, got {names}")
        nu = len(axes)
        modes = tuple(self.modes)
        for k, m in enumerate(modes):
            if not isinstance(m, Mode):
                raise TypeError(f"modes[{k}]: expected a milc.families.Mode")
            if len(m.participation) != nu:
                raise ValueError(
                    f"modes[{k}]: expected {nu} participations (one per axis), got "
                    f"{len(m.participation)}"
                )
        cpl = np.eye(nu) if self.coupling is None else as_float_array("coupling", self.coupling)
        if cpl.shape != (nu, nu):
            raise ValueError(f"coupling: expected a finite ({nu}, {nu}) matrix, got {cpl.shape}")
        check_finite("coupling", cpl)
        fs = as_positive("fs", self.fs)
        bw = np.broadcast_to(as_float_array("bandwidth", self.bandwidth), (nu,))
        if not np.all(np.isfinite(bw)) or np.any(bw <= 0) or np.any(bw >= fs / 4):
            raise ValueError(f"bandwidth: expected values in (0, fs/4), got {bw.tolist()}")
        noise = np.broadcast_to(as_float_array("noise_std", self.noise_std), (nu,))
        check_nonnegative("noise_std", noise)
        if not isinstance(self.notch, bool):
            raise TypeError(f"notch: expected a bool, got {type(self.notch).__name__}")
        set_ = object.__setattr__
        set_(self, "axes", axes)
        set_(self, "modes", modes)
        set_(self, "coupling", tuple(tuple(float(v) for v in row) for row in cpl))
        set_(self, "delay", as_int("delay", self.delay, 0, 1000))
        set_(self, "bandwidth", tuple(float(b) for b in bw))
        set_(self, "fs", fs)
        set_(self, "noise_std", tuple(float(s) for s in noise))

    # -- what it is ----------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """The axes' names: the channel names of inputs and outputs.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.names
        ('x', 'y', 'rz')
        """
        return tuple(a.name for a in self.axes)

    @property
    def coupling_matrix(self) -> NDArray[np.float64]:
        """The input matrix as an (nu, nu) array.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.coupling_matrix[1]  # 2 % racking from x onto y
        array([0.02, 1.  , 0.  ])
        """
        return np.array(self.coupling, dtype=np.float64)

    @property
    def crossover(self) -> tuple[float, ...]:
        """Each axis's crossover frequency (Hz).

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> [float(f) for f in st.crossover]
        [25.0, 25.0, 25.0]
        """
        return tuple(np.broadcast_to(np.asarray(self.bandwidth, dtype=np.float64), (self.nu,)))

    @property
    def nu(self) -> int:
        """Inputs (one per axis).

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.nu
        3
        """
        return len(self.axes)

    @property
    def ny(self) -> int:
        """Outputs (one per axis).

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.ny
        3
        """
        return len(self.axes)

    @property
    def input_units(self) -> tuple[str, ...]:
        """Each input's unit (``"N"`` or ``"N·m"``).

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.input_units
        ('N', 'N', 'N·m')
        """
        return tuple(a.input_unit for a in self.axes)

    @property
    def output_units(self) -> tuple[str, ...]:
        """Each output's unit (``"m"`` or ``"rad"``).

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.output_units
        ('m', 'm', 'rad')
        """
        return tuple(a.output_unit for a in self.axes)

    # -- models ----------------------------------------------------------------------------
    def continuous_model(self) -> tuple[NDArray[np.float64], ...]:
        """(A, B, C, D) of the continuous plant u → y without the delay (see Notes of
        :class:`Stage`): states ``[p, ṗ]`` per axis, then ``[q, q̇]`` per mode.

        Returns
        -------
        tuple of ndarray
            ``(A, B, C, D)``: A (nx, nx), B (nx, nu), C (ny, nx), D (ny, nu) = 0, with
            nx = 2·nu + 2·(number of modes); SI units of the axes.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> A, B, C, D = st.continuous_model()
        >>> A.shape, B.shape, C.shape  # 3 axes and 1 mode: 8 states
        ((8, 8), (8, 3), (3, 8))
        """
        nu, nm = self.nu, len(self.modes)
        nx = 2 * nu + 2 * nm
        A = np.zeros((nx, nx))
        B = np.zeros((nx, nu))
        C = np.zeros((nu, nx))
        g = self.coupling_matrix
        for i, ax in enumerate(self.axes):
            A[2 * i, 2 * i + 1] = 1.0
            A[2 * i + 1, 2 * i + 1] = -ax.viscous / ax.mass
            B[2 * i + 1] = g[i] / ax.mass
            C[i, 2 * i] = 1.0
        for k, md in enumerate(self.modes):
            w = 2 * np.pi * md.freq
            s = 2 * nu + 2 * k
            alpha = np.array(md.participation)
            phi = np.sign(alpha) * np.sqrt(np.abs(alpha) / np.array([a.mass for a in self.axes]))
            A[s, s + 1] = 1.0
            A[s + 1, s] = -(w**2)
            A[s + 1, s + 1] = -2 * md.damping * w
            B[s + 1] = phi @ g
            C[:, s] = phi
        return A, B, C, np.zeros((nu, nu))

    def plant_model(self) -> scipy.signal.StateSpace:
        """The discrete plant G (zero-order hold, then ``delay`` samples of measurement delay)
        as a SciPy state-space model.

        Returns
        -------
        scipy.signal.StateSpace
            Discrete, ``dt = 1/fs``, nu inputs (N or N·m) → ny outputs (m or rad), no
            feedthrough.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> G = st.plant_model()
        >>> G.A.shape, G.dt  # 8 states and 3 of the one-sample delay
        ((11, 11), 0.0002)
        """
        import scipy.signal

        A, B, C, D = self.continuous_model()
        dt = 1.0 / self.fs
        Ad, Bd, Cd, _, _ = scipy.signal.cont2discrete((A, B, C, D), dt, method="zoh")
        d, ny, nx = self.delay, self.ny, A.shape[0]
        if d:
            # a shift register of d·ny states: w1[k+1] = C x[k], w_{l+1}[k+1] = w_l[k]
            n = nx + d * ny
            Aa = np.zeros((n, n))
            Aa[:nx, :nx] = Ad
            Aa[nx : nx + ny, :nx] = Cd
            for lag in range(1, d):
                r0 = nx + lag * ny
                Aa[r0 : r0 + ny, r0 - ny : r0] = np.eye(ny)
            Ba = np.vstack([Bd, np.zeros((d * ny, self.nu))])
            Ca = np.zeros((ny, n))
            Ca[:, n - ny :] = np.eye(ny)
            Ad, Bd, Cd = Aa, Ba, Ca
        return scipy.signal.StateSpace(Ad, Bd, Cd, np.zeros((ny, self.nu)), dt=dt)

    def _notched_modes(self) -> list[Mode]:
        return [m for m in self.modes if m.freq < self.fs / 4] if self.notch else []

    def _sections(self, axis: int) -> list[tuple[list[float], list[float]]]:
        """Axis ``axis``'s continuous controller as (num, den) sections of degree <= 2 in s:
        the gain with the lead, the integral action, the roll-off, one notch per mode
        (prewarped for the bilinear transform, so each notch lands at its mode)."""
        ax = self.axes[as_int("axis", axis, 0, self.nu - 1)]
        wc = 2 * np.pi * self.crossover[axis]
        out = [
            ([ax.mass * wc**2 / 3 / (wc / 3), ax.mass * wc**2 / 3], [1 / (3 * wc), 1.0]),
            ([1.0, wc / 10], [1.0, 0.0]),
            ([1.0], [1 / (10 * wc), 1.0]),
        ]
        T = 1.0 / self.fs
        for m in self._notched_modes():
            w = 2 / T * np.tan(np.pi * m.freq * T)
            out.append(([1.0, 2 * 0.02 * w, w**2], [1.0, 2 * 0.5 * w, w**2]))
        return out

    def controller_tf(self, axis: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(num, den) of axis ``axis``'s continuous controller (PID + lead, notches
        prewarped for the bilinear transform), polynomials in s.

        Parameters
        ----------
        axis : int
            The axis index in [0, nu).

        Returns
        -------
        num, den : ndarray
            Coefficients in s, highest power first.

        Raises
        ------
        ValueError
            An axis index out of range.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> num, den = st.controller_tf(0)
        >>> len(num), len(den)  # lead, integrator, roll-off, one notch
        (5, 6)
        """
        num, den = np.array([1.0]), np.array([1.0])
        for b, a in self._sections(axis):
            num, den = np.polymul(num, b), np.polymul(den, a)
        return num, den

    def controller(self) -> scipy.signal.StateSpace:
        """The discrete controller C (errors → commands, one loop per axis) as a SciPy
        state-space model: each section of degree <= 2 is discretised by the bilinear
        transform on its own and the sections are connected in series (well conditioned,
        unlike a transform of the whole polynomial).

        Returns
        -------
        scipy.signal.StateSpace
            Discrete, ``dt = 1/fs``, ny errors (m or rad) → nu commands (N or N·m),
            block-diagonal over the axes.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> C = st.controller()
        >>> C.B.shape[1], C.C.shape[0]
        (3, 3)
        """
        import scipy.linalg
        import scipy.signal

        T = 1.0 / self.fs
        blocks = []
        for i in range(self.nu):
            sys: tuple[NDArray[np.float64], ...] = (
                np.zeros((0, 0)),
                np.zeros((0, 1)),
                np.zeros((1, 0)),
                np.ones((1, 1)),
            )
            for b, a in self._sections(i):
                sys = _series(sys, scipy.signal.tf2ss(*_bilinear(b, a, T)))
            blocks.append(sys)
        A, B, C, D = (scipy.linalg.block_diag(*[blk[k] for blk in blocks]) for k in range(4))
        return scipy.signal.StateSpace(A, B, C, D, dt=T)

    def friction(self, t: float, y: NDArray[np.float64], v: NDArray[np.float64]) -> Any:
        """The Coulomb friction force law ``−coulomb·tanh(v / v_c)`` per axis (a
        ``milc.plants.ForceLaw``).

        Parameters
        ----------
        t : float
            Time in s (unused: the law does not depend on it).
        y : ndarray, shape (nu,)
            The outputs (unused).
        v : ndarray, shape (nu,)
            The velocities in m/s or rad/s.

        Returns
        -------
        ndarray, shape (nu,)
            The friction force per axis in N or N·m.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.friction(0.0, np.zeros(3), np.array([1.0, -1.0, 0.0]))
        array([-4. ,  2.5, -0. ])
        """
        fc = np.array([a.coulomb for a in self.axes])
        return -fc * np.tanh(np.asarray(v) / 1e-3)

    def plant(self, *, friction: bool = True, seed: int = 0) -> ClosedLoop:
        """The stage under its feedback as a :class:`milc.plants.ClosedLoop` (a
        :class:`milc.Plant`): with the Coulomb friction force law unless ``friction`` is
        False or no axis has Coulomb friction, measurement noise seeded by ``seed``.

        Parameters
        ----------
        friction : bool
            Include the Coulomb friction force law.
        seed : int
            Seed of the measurement noise.

        Returns
        -------
        milc.plants.ClosedLoop
            The plant to run trials on.

        Raises
        ------
        TypeError
            ``friction`` that is not a bool.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> plant = st.plant()
        >>> trial = plant.run(st.reference(100))
        >>> trial.e.shape
        (100, 3)
        """
        if not isinstance(friction, bool):
            raise TypeError(f"friction: expected a bool, got {type(friction).__name__}")
        coulomb = friction and any(a.coulomb > 0 for a in self.axes)
        return ClosedLoop(
            self.plant_model(),
            self.controller(),
            force=self.friction if coulomb else None,
            noise_std=self.noise_std,
            seed=seed,
        )

    def process_sensitivity(self, n: int) -> BlockToeplitz:
        """J0 = (I + GC)⁻¹G of the linear loop over ``n`` samples (II.1, IV.1), exact.

        Parameters
        ----------
        n : int
            Trial length in samples.

        Returns
        -------
        milc.BlockToeplitz
            J0, (ny·n, nu·n) lifted, with the loop's state space as its realisation.

        Raises
        ------
        ValueError
            ``n`` not positive.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.process_sensitivity(40).shape
        (120, 120)
        """
        return self.plant(friction=False).process_sensitivity(as_positive_int("n", n))

    def closed_loop_radius(self) -> float:
        """The spectral radius of the linear closed loop (< 1: stable).

        Returns
        -------
        float
            The largest magnitude of the closed loop's eigenvalues.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> st.closed_loop_radius() < 1
        True
        """
        return _loop_radius(self.plant_model(), self.controller())

    def reference(
        self, n: int, *, start: float = 0.1, duration: float = 0.5, scale: ArrayLike = 1.0
    ) -> Reference:
        """A rest-to-rest move of every axis at once over ``n`` samples: each axis moves by
        ``scale·stroke`` from ``start·T`` for ``duration·T`` (T = n/fs, fractions of the
        trial), 7th-order profile (:func:`milc.reference.point_to_point`).

        Parameters
        ----------
        n : int
            Trial length in samples.
        start : float
            Start of the moves as a fraction of the trial, >= 0.
        duration : float
            Duration of the moves as a fraction of the trial, > 0, start + duration <= 1.
        scale : float or array_like, shape (nu,)
            Factor on each axis's stroke (sign: direction).

        Returns
        -------
        milc.reference.Reference
            nu channels named as the axes.

        Raises
        ------
        ValueError
            ``n`` not positive, or fractions outside the trial.

        Examples
        --------
        >>> from milc import families
        >>> st = families.planar_stage()
        >>> r = st.reference(500, scale=[1.0, -1.0, 0.5])
        >>> r.names, r.final
        (('x', 'y', 'rz'), array([ 0.02 , -0.015,  0.005]))
        """
        n = as_positive_int("n", n)
        a, d = as_real("start", start), as_real("duration", duration)
        if not (0 <= a and 0 < d and a + d <= 1):
            raise ValueError(
                f"start, duration: expected fractions of the trial with 0 <= start and "
                f"start + duration <= 1, got {a}, {d}"
            )
        T = n / self.fs
        dist = np.array([ax.stroke for ax in self.axes]) * np.broadcast_to(
            as_float_array("scale", scale), (self.nu,)
        )
        return point_to_point(dist, d * T, a * T, n, self.fs, names=self.names)

    def __repr__(self) -> str:
        modes = ", ".join(f"{m.freq:.0f} Hz/{100 * m.damping:.2g} %" for m in self.modes)
        return (
            f"Stage(axes={list(self.names)}, units={list(self.output_units)}, modes=[{modes}], "
            f"delay={self.delay}, notch={self.notch}, fs={self.fs:g})"
        )


def _bilinear(
    b: list[float], a: list[float], T: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(num, den) in z of b(s)/a(s) under s = (2/T)(z − 1)/(z + 1), degree <= 2, normalised
    to a monic denominator."""
    deg = max(len(b), len(a)) - 1
    k = 2.0 / T

    def poly(c: list[float]) -> NDArray[np.float64]:
        out = np.zeros(deg + 1)
        for i, ci in enumerate(reversed(c)):  # ci multiplies s**i
            term = np.array([1.0])
            for _ in range(i):
                term = np.polymul(term, [k, -k])
            for _ in range(deg - i):
                term = np.polymul(term, [1.0, 1.0])
            out += ci * term
        return out

    num, den = poly(b), poly(a)
    return num / den[0], den / den[0]


def _series(
    first: tuple[NDArray[np.float64], ...], second: tuple[NDArray[np.float64], ...]
) -> tuple[NDArray[np.float64], ...]:
    """The SISO state-space model of ``second ∘ first`` (first's output into second)."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = (np.atleast_2d(m) for m in second)
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def planar_stage(**overrides: Any) -> Stage:
    """A 3-DoF planar stage: x, y (linear, N → m) and rz (rotary, N·m → rad) at 5 kHz.

    A 25 kg carriage (x), a 12 kg cross slide (y) and a 0.08 kg·m² rotary table (rz); x's
    force applied 0.16 mm off the rotation axis (a torque on rz: 1 m/s² on x is 0.05 rad/s²
    on rz), 2 % racking from x onto y; one
    180 Hz mode at 1 % damping seen by all three axes, a notch at it in each loop; one sample
    of measurement delay; 25 Hz crossovers; viscous and Coulomb friction.

    Parameters
    ----------
    **overrides
        Fields of :class:`Stage` to replace (e.g. ``delay=2``).

    Returns
    -------
    Stage
        The stage (checked as any :class:`Stage`).

    Raises
    ------
    TypeError
        An override that is not a field of :class:`Stage`.
    ValueError
        An override out of its range (as for :class:`Stage`).

    Examples
    --------
    >>> from milc import families
    >>> st = families.planar_stage(delay=2)
    >>> st.delay, [m.freq for m in st.modes], st.output_units
    (2, [180.0], ('m', 'm', 'rad'))
    """
    axes = (
        Axis("x", False, 25.0, viscous=40.0, coulomb=4.0, stroke=0.02),
        Axis("y", False, 12.0, viscous=25.0, coulomb=2.5, stroke=0.015),
        Axis("rz", True, 0.08, viscous=0.05, coulomb=0.02, stroke=0.01),
    )
    coupling = np.array([[1.0, 0.0, 0.0], [0.02, 1.0, 0.0], [1.6e-4, 0.0, 1.0]])
    stage = Stage(
        axes,
        (Mode(180.0, 0.01, (0.3, -0.2, 0.4)),),
        coupling,
        delay=1,
        bandwidth=25.0,
        notch=True,
        fs=5000.0,
    )
    return replace(stage, **overrides) if overrides else stage


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def draw(
    seed: int | np.random.SeedSequence | None = None,
    *,
    axes: int | None = None,
    modes: int | None = None,
    delay: int | None = None,
    rotary: bool | None = None,
    notch: bool = True,
    friction: bool = True,
    fs: float = 5000.0,
) -> Stage:
    """One member of the family, drawn from :data:`RANGES` (every draw a stable loop).

    Parameters
    ----------
    seed : int or SeedSequence, optional
        The member's seed; the same seed gives the same stage.
    axes, modes, delay : int, optional
        Fix the number of axes (2–4), of modes (0–3) or the delay (samples); drawn when None.
    rotary : bool, optional
        Whether the last axis is rotary (mixed units); drawn (probability 1/2, always for
        4 axes) when None.
    notch : bool
        Notches at the modes in the loops.
    friction : bool
        Viscous and Coulomb friction (else none).
    fs : float
        Sample rate (Hz).

    Returns
    -------
    Stage
        A member whose loop is stable: the crossover is drawn as a fraction of the lowest
        mode's frequency and lowered (×0.8, up to 10 times) until the loop is stable.

    Raises
    ------
    ValueError
        A count out of range, or no stable loop found.

    Examples
    --------
    >>> from milc import families
    >>> st = families.draw(3, axes=3, rotary=True)
    >>> st.names, st.closed_loop_radius() < 1
    (('x', 'y', 'rz'), True)
    """
    if isinstance(seed, np.random.SeedSequence):
        rng = np.random.default_rng(seed)
    else:
        rng = np.random.default_rng(as_seed("seed", seed))
    lo, hi = (int(v) for v in RANGES["axes"])
    na = as_int("axes", axes, lo, hi) if axes is not None else int(rng.integers(lo, hi + 1))
    nm = as_int("modes", modes, 0, 3) if modes is not None else int(rng.integers(1, 3))
    lo, hi = (int(v) for v in RANGES["delay"])
    d = as_int("delay", delay, 0, 1000) if delay is not None else int(rng.integers(lo, hi + 1))
    if rotary is None:
        rot = na == 4 or bool(rng.integers(0, 2))
    elif isinstance(rotary, bool):
        rot = rotary
    else:
        raise TypeError(f"rotary: expected a bool or None, got {type(rotary).__name__}")
    for what, flag in (("notch", notch), ("friction", friction)):
        if not isinstance(flag, bool):
            raise TypeError(f"{what}: expected a bool, got {type(flag).__name__}")
    nlin = na - 1 if rot else na
    if nlin > len(_LINEAR_NAMES):
        raise ValueError(f"axes: at most {len(_LINEAR_NAMES)} linear axes, got {nlin}")
    rows = []
    for i in range(na):
        is_rot = rot and i == na - 1
        m = _log_uniform(rng, *RANGES["inertia" if is_rot else "mass"])
        c = m * rng.uniform(*RANGES["viscous"]) if friction else 0.0
        fc = m * rng.uniform(*RANGES["coulomb"]) if friction else 0.0
        stroke = rng.uniform(*RANGES["stroke_rotary" if is_rot else "stroke_linear"])
        name = _ROTARY_NAMES[0] if is_rot else _LINEAR_NAMES[i]
        rows.append(Axis(name, is_rot, m, viscous=c, coulomb=fc, stroke=stroke))
    cpl = np.eye(na)
    for i in range(na):
        for j in range(na):
            if i == j:
                continue
            if rows[i].rotary:
                # a force applied off the rotation axis: a lever arm ℓ (m) that turns axis j's
                # acceleration a into rz's ℓ·m_j·a / I_i, a fraction c of it per rad/m
                c = rng.choice([-1, 1]) * rng.uniform(*RANGES["lever"])
                cpl[i, j] = c * rows[i].mass / rows[j].mass
            elif not rows[j].rotary:  # racking between linear axes (N/N)
                cpl[i, j] = rng.choice([-1, 1]) * rng.uniform(*RANGES["coupling"])
    mlist = []
    for _ in range(nm):
        alpha = rng.uniform(*RANGES["participation"], size=na) * rng.choice([-1, 1], size=na)
        mlist.append(
            Mode(
                _log_uniform(rng, *RANGES["mode_freq"]),
                rng.uniform(*RANGES["mode_damping"]),
                tuple(alpha.tolist()),
            )
        )
    lowest = min((md.freq for md in mlist), default=200.0)
    bw = lowest * rng.uniform(*RANGES["bandwidth"], size=na)
    stage = Stage(tuple(rows), tuple(mlist), cpl, delay=d, bandwidth=tuple(bw), notch=notch, fs=fs)
    for _ in range(10):
        if stage.closed_loop_radius() < 1.0:
            return stage
        stage = replace(stage, bandwidth=tuple(0.8 * b for b in stage.crossover))
    raise ValueError(f"no stable loop found for {stage!r} (seed {seed!r})")


def family(count: int, seed: int = 0, **kwargs: Any) -> list[Stage]:
    """``count`` members of the family, member k drawn from the k-th child of
    ``SeedSequence(seed)`` (so member k is the same whatever ``count``).

    Parameters
    ----------
    count : int
        Number of members, in [0, 100000].
    seed : int
        The family's seed, >= 0.
    **kwargs
        As for :func:`draw` (``axes``, ``modes``, ``delay``, ``rotary``, ``notch``,
        ``friction``, ``fs``).

    Returns
    -------
    list of Stage
        The members, each a stable loop.

    Raises
    ------
    ValueError
        A count or seed out of range, or ``kwargs`` out of their ranges (as for
        :func:`draw`).

    Examples
    --------
    >>> from milc import families
    >>> a, b = families.family(2, seed=1, axes=2)
    >>> a == families.family(1, seed=1, axes=2)[0], a == b
    (True, False)
    """
    count = as_int("count", count, 0, 100_000)
    children = np.random.SeedSequence(as_int("seed", seed, 0)).spawn(count)
    return [draw(child, **kwargs) for child in children]


# ---------------------------------------------------------------------------------------------
# Basis-selection problems on a member

#: Inclusive ranges :func:`selection_problem` samples from.
SELECTION_RANGES: dict[str, tuple[float, float]] = {
    "axes": (2, 3),  # axes of the stage
    "terms": (3, 6),  # terms of the true feedforward
    "candidates": (20, 60),  # candidates offered (at most the library's size)
    "noise": (1e-4, 1e-2),  # relative measurement noise (log-uniform; zero with probability 1/4)
    "contribution": (0.3, 1.0),  # |θ_k|·‖JΨ_k‖ of each true term, relative to the others
    "distance": (0.3, 1.0),  # |move| as a fraction of the axis's stroke
    "initial": (-0.5, 0.5),  # start position as a fraction of the stroke
}
#: A draw of true terms is redrawn unless their column-scaled Gram matrix on the training
#: trials has a condition number at most this.
TRUTH_MAX_COND = 1e6

Trial3 = tuple[Reference, NDArray[np.float64], NDArray[np.float64]]


@dataclass(frozen=True)
class SelectionProblem:
    """A basis-selection problem with a known answer (see :func:`selection_problem`).

    Parameters
    ----------
    stage : Stage
        The machine; J is its exact process sensitivity J0.
    J : BlockToeplitz
        J0 over the trial (IV.1–IV.2).
    candidates : BasisSpec
        The candidates offered (a subset of :func:`milc.candidate_library`, in its order),
        holding every true term.
    truth : Theta
        The true feedforward f = Ψθ: its terms (names of ``candidates``) and θ.
    train, validate : tuple of (reference, f, e)
        Feedback-only trials (f = 0) with measurement noise: e = J0 f_true + noise.
    test : tuple of (reference, f, e)
        Held-out setpoints without noise: e = J0 f_true exactly.
    We : ndarray (ny,)
        Per-channel weights ``1/rms(e)²`` of the noise-free training errors.
    noise : float
        Relative noise: white, per channel ``noise·rms`` of that channel's noise-free error.

    Examples
    --------
    >>> from milc import families
    >>> prob = families.selection_problem(3, axes=2, terms=3, candidates=20, n=200)
    >>> len(prob.truth.names), prob.candidates.ntheta, len(prob.train)
    (3, 20, 2)
    """

    stage: Stage
    J: BlockToeplitz
    candidates: BasisSpec
    truth: Theta
    train: tuple[Trial3, ...]
    validate: tuple[Trial3, ...]
    test: tuple[Trial3, ...]
    We: NDArray[np.float64]
    noise: float

    def _stack(
        self, trials: tuple[Trial3, ...], names: tuple[str, ...]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Whitened ``[We^½ J Ψ_S]`` (rows, |S|) and ``We^½ (e + J f)`` over ``trials``."""
        w = np.sqrt(self.We)
        cols, target = [], []
        for r, f, e in trials:
            target.append(((e + self.J.apply(f)) * w).T.ravel())
            if not names:
                cols.append(np.zeros((e.size, 0)))
                continue
            psi = self.candidates.evaluate(r).select(list(names)).columns
            jpsi = self.J._op.apply_stack(np.ascontiguousarray(psi)) * np.asarray(w)[..., None]
            cols.append(jpsi.transpose(1, 0, 2).reshape(-1, len(names)))
        return np.concatenate(cols), np.concatenate(target)

    def fit(self, names: Sequence[str]) -> Theta:
        """θ of the named candidates fitted by weighted least squares on the training
        trials: argmin ‖We^½(e + J f − JΨ_S θ)‖² (II.13–II.14 with Wf = 0).

        Parameters
        ----------
        names : sequence of str
            Names of columns of :attr:`candidates` (may be empty).

        Returns
        -------
        milc.Theta
            θ of those columns, named.

        Raises
        ------
        ValueError
            A name that is not a candidate.

        Examples
        --------
        >>> from milc import families
        >>> prob = families.selection_problem(3, axes=2, terms=3, candidates=20, n=200)
        >>> th = prob.fit(prob.truth.names)
        >>> th.names == prob.truth.names
        True
        """
        names = tuple(names)
        G, y = self._stack(self.train, names)
        return Theta(np.linalg.lstsq(G, y, rcond=None)[0], names)

    def oracle(self) -> Theta:
        """The true terms fitted on the training trials (:meth:`fit`).

        Returns
        -------
        milc.Theta
            θ of the true terms, the best a selector that finds them can do.

        Examples
        --------
        >>> from milc import families
        >>> prob = families.selection_problem(3, axes=2, terms=3, candidates=20, n=200)
        >>> prob.held_out_error(prob.oracle()) < prob.held_out_error(None)
        True
        """
        return self.fit(self.truth.names)

    def held_out_error(self, theta: Theta | None) -> float:
        """‖We^½(e − JΨθ)‖ over the held-out setpoints :attr:`test` (noise-free e), θ's
        names among :attr:`candidates`; None for no feedforward.

        Parameters
        ----------
        theta : milc.Theta or None
            A feedforward's θ, named by columns of :attr:`candidates`.

        Returns
        -------
        float
            The weighted residual norm (dimensionless).

        Raises
        ------
        ValueError
            A name that is not a candidate.

        Examples
        --------
        >>> from milc import families
        >>> prob = families.selection_problem(3, axes=2, terms=3, candidates=20, n=200)
        >>> prob.held_out_error(None) > 0
        True
        """
        names = () if theta is None else theta.names
        G, y = self._stack(self.test, names)
        v = np.zeros(0) if theta is None else np.asarray(theta.values)
        return float(np.linalg.norm(y - G @ v))


def _problem_move(
    rng: np.random.Generator, stage: Stage, n: int, lo: float, hi: float
) -> Reference:
    """A rest-to-rest move of every axis from a drawn start position, within the trial."""
    stroke = np.array([ax.stroke for ax in stage.axes])
    T = n / stage.fs
    dist = rng.choice([-1.0, 1.0], stage.nu) * rng.uniform(lo, hi, stage.nu) * stroke
    start = rng.uniform(0.05, 0.3, stage.nu) * T
    dur = rng.uniform(0.25, 0.45, stage.nu) * T
    x0 = rng.uniform(*SELECTION_RANGES["initial"], stage.nu) * stroke
    return point_to_point(dist, dur, start, n, stage.fs, initial=x0, names=stage.names)


def selection_problem(
    seed: int,
    *,
    axes: int | None = None,
    terms: int | None = None,
    candidates: int | None = None,
    noise: float | None = None,
    realisation: int = 0,
    n: int = 400,
    trials: tuple[int, int, int] = (2, 1, 2),
) -> SelectionProblem:
    """A basis-selection problem with a known answer, drawn from :data:`SELECTION_RANGES`.

    A member of the stage family (:func:`draw`) with ``axes`` axes; its feedforward is
    ``terms`` terms of :func:`milc.candidate_library` of its axes (without ``snap``), and the
    selector is offered ``candidates`` of the library's columns, the true ones among them.
    Each true term's weighted contribution is drawn in :data:`SELECTION_RANGES`
    ``["contribution"]`` relative to the others, with a random sign; a draw is redrawn until
    the true columns are well conditioned on the training trials (:data:`TRUTH_MAX_COND`).
    The trials are feedback-only moves of every axis from drawn start positions.

    Parameters
    ----------
    seed : int
        The problem's seed (the stage, the terms, the setpoints).
    axes, terms, candidates : int, optional
        Fixed instead of drawn (2–3 axes, 3–6 terms, 20–60 candidates; ``candidates`` is at
        most the library's size, 38 for two axes).
    noise : float, optional
        Relative measurement noise in [0, 1) (drawn when None).
    realisation : int
        The noise realisation: the same ``seed`` with another ``realisation`` is the same
        machine, terms and setpoints with independent noise.
    n : int
        Samples per trial (at the stage's 5 kHz).
    trials : (int, int, int)
        Numbers of training, validation and held-out test trials.

    Returns
    -------
    SelectionProblem

    Raises
    ------
    ValueError
        A count or the noise out of range.

    Examples
    --------
    >>> import milc
    >>> from milc import families
    >>> p = families.selection_problem(3, axes=2, terms=4, candidates=38, noise=1e-3)
    >>> p.candidates.ntheta, len(p.truth.names), p.stage.names
    (38, 4, ('x', 'rz'))
    >>> sel = milc.select_basis(p.J, p.candidates, p.train, p.validate, We=p.We)
    >>> set(p.truth.names) <= set(sel.names)
    True
    >>> bool(p.held_out_error(sel.theta) < 2 * p.held_out_error(p.oracle()))
    True
    """
    seed_i = as_int("seed", seed, 0)
    rng = np.random.default_rng([seed_i, 0])

    def pick(what: str, given: int | None, hi_cap: int | None = None) -> int:
        lo, hi = (int(v) for v in SELECTION_RANGES[what])
        if hi_cap is not None:
            hi = min(hi, hi_cap)
        return as_int(what, given, lo, hi) if given is not None else int(rng.integers(lo, hi + 1))

    na = pick("axes", axes)
    s = pick("terms", terms)
    if noise is None:
        lo, hi = SELECTION_RANGES["noise"]
        nz = 0.0 if rng.random() < 0.25 else _log_uniform(rng, lo, hi)
    else:
        nz = as_real("noise", noise)
        if not 0 <= nz < 1:
            raise ValueError(f"noise: expected a value in [0, 1), got {nz!r}")
    q = as_int("realisation", realisation, 0)
    n = as_positive_int("n", n)
    if (
        not isinstance(trials, tuple)
        or len(trials) != 3
        or not all(isinstance(t, int) and not isinstance(t, bool) and t >= 1 for t in trials)
    ):
        raise ValueError(
            f"trials: expected three counts >= 1 (train, validate, test), got {trials!r}"
        )
    stage = draw(np.random.SeedSequence([seed_i, 1]), axes=na)
    J = stage.process_sensitivity(n)
    lib = candidate_library(stage.names, snap=False)
    k = pick("candidates", candidates, lib.ntheta)
    if s > k:
        raise ValueError(f"terms: expected at most candidates = {k}, got {s}")
    refs = [_problem_move(rng, stage, n, *SELECTION_RANGES["distance"]) for _ in range(sum(trials))]
    ntr = trials[0]
    # every candidate's J Ψ_k on every trial (nθ products per trial)
    jpsi = []
    for r in refs:
        psi = lib.evaluate(r).columns
        jpsi.append(J._op.apply_stack(np.ascontiguousarray(psi)).transpose(2, 0, 1))  # (K, n, ny)
    for _ in range(1000):
        offered = np.sort(rng.choice(lib.ntheta, size=k, replace=False))
        true = np.sort(rng.choice(offered, size=s, replace=False))
        g = np.concatenate([j[true] for j in jpsi[:ntr]], axis=1).reshape(s, -1)
        gn = np.linalg.norm(g, axis=1)
        if np.any(gn == 0):
            continue
        size = rng.uniform(*SELECTION_RANGES["contribution"], s) * rng.choice([-1.0, 1.0], s)
        theta = size / gn
        e0 = [np.tensordot(theta, j[true], axes=1) for j in jpsi]  # (n, ny) per trial
        rms = np.sqrt(np.mean(np.concatenate(e0[:ntr]) ** 2, axis=0))
        if np.any(rms == 0):
            continue
        w = 1 / rms  # We^½
        c = np.concatenate([j[true] * w for j in jpsi[:ntr]], 1).reshape(s, -1)
        sv = np.linalg.svd(c / np.linalg.norm(c, axis=1, keepdims=True), compute_uv=False)
        if sv[0] <= TRUTH_MAX_COND**0.5 * sv[-1]:
            break
    else:  # pragma: no cover - every member so far finds a draw within a few tries
        raise ValueError(f"seed {seed_i}: no well-posed set of true terms found")
    names = lib.names
    sub = BasisSpec(
        rows=lib.rows,
        columns=tuple(lib.columns[i] for i in offered),
        constants=lib.constants,
        channels=lib.channels,
    )
    truth = Theta(theta, [names[i] for i in true])
    nrng = np.random.default_rng([seed_i, 2, q])
    zero = np.zeros((n, stage.nu))
    measured = [
        (r, zero, e + nz * rms * nrng.standard_normal(e.shape))
        for r, e in zip(refs, e0, strict=True)
    ]
    nv = ntr + trials[1]
    return SelectionProblem(
        stage=stage,
        J=J,
        candidates=sub,
        truth=truth,
        train=tuple(measured[:ntr]),
        validate=tuple(measured[ntr:nv]),
        test=tuple((r, zero, e) for r, e in zip(refs[nv:], e0[nv:], strict=True)),
        We=w**2,
        noise=nz,
    )
