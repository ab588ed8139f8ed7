"""The virtual wire bonder under feedback (see :mod:`milc.wirebonder`): trials, J0, true θ."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _milc
from .._operators import BlockToeplitz
from .._validate import as_float_array, as_signal
from . import _bases
from ._params import AB383_LIKE, Params

__all__ = ["Trial", "WireBonder"]


@dataclass(frozen=True)
class Trial:
    """The signals of one closed-loop trial, each of shape (n, 3).

    ``y`` measured outputs [x, y, z] (quantised and noisy in the realistic fidelity),
    ``e = r − y`` the tracking error, ``u = sat(C·e + f)`` the plant input commanded at each
    sample (before delay, ripple and motor-constant mismatch), ``f`` the feedforward,
    ``r`` the reference; ``trial`` the noise-stream index, ``fs`` the sample rate. The
    parameters are also the attributes.

    Parameters
    ----------
    y, e, u, f, r : numpy.ndarray, shape (n, 3)
        Outputs (m), error (m), plant input and feedforward (input units), reference (m).
    trial : int
        The noise-stream index.
    fs : float
        Sample rate in Hz.

    Examples
    --------
    >>> import numpy as np
    >>> from milc.wirebonder import WireBonder
    >>> wb = WireBonder()
    >>> trial = wb.run(np.tile([0.0, 0.0, wb.equilibrium_z()], (10, 1)))  # at rest
    >>> trial.trial, trial.y.shape, float(abs(trial.e).max())
    (0, (10, 3), 0.0)
    """

    y: NDArray[np.float64]
    e: NDArray[np.float64]
    u: NDArray[np.float64]
    f: NDArray[np.float64]
    r: NDArray[np.float64]
    trial: int
    fs: float

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times k/fs in s.

        Examples
        --------
        >>> import numpy as np
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> wb.run(np.tile([0.0, 0.0, wb.equilibrium_z()], (10, 1))).t[:3]
        array([0.    , 0.0001, 0.0002])
        """
        return np.arange(self.y.shape[0]) / self.fs


def _positions(reference: Any) -> NDArray[np.float64]:
    """Reference positions (n, 3) from a :class:`milc.reference.Reference` or an array."""
    return as_float_array("reference", getattr(reference, "pos", reference))


class WireBonder:
    """The virtual wire bonder under per-axis feedback (A.1), ready to run trials.

    Parameters
    ----------
    params : Params
        Physical, control and simulation parameters (default :data:`AB383_LIKE`).
    fidelity : {"rigid", "realistic"}
        ``"rigid"``: exactly (A.1) under feedback. ``"realistic"``: plus every switched-on
        effect of ``params``.
    input : {"force", "current"}
        Meaning of ``u`` and ``f``: ``[Fx, Fy, a·Fz]`` (N, N, N·m) or ``[Ix, Iy, Iz]`` (A),
        forces through the motor constants (V.2).
    seed : int
        Seed of the measurement noise, 0 <= seed < 2**64; trial ``k`` uses noise stream
        ``k``, so the same seed gives the same sequence of trials.

    Notes
    -----
    The feedback per axis is a PID with lead and low-pass designed for the bandwidths
    ``bw_x, bw_y, bw_z`` on the nominal rigid axis (the Z gain is negative as z = −l·γ),
    discretised by Tustin. :class:`milc.SimulationError` is raised if the linearised loop is
    unstable (at rest or sliding). Objects pickle; the trial counter travels with them.

    Examples
    --------
    >>> import numpy as np
    >>> from milc.wirebonder import WireBonder
    >>> wb = WireBonder()
    >>> wb
    WireBonder(fidelity='rigid', input='force', seed=0, fs=10000, params=AB383_LIKE)
    >>> r = np.tile([0.0, 0.0, wb.equilibrium_z()], (10, 1))  # at rest: no error
    >>> float(abs(wb.run(r).e).max())
    0.0
    """

    #: Number of outputs and inputs (the plant protocol's ``ny``, ``nu``).
    ny = 3
    nu = 3

    def __init__(
        self,
        params: Params = AB383_LIKE,
        fidelity: str = "rigid",
        input: str = "force",  # noqa: A002 - the name is the public API
        seed: int = 0,
    ) -> None:
        if not isinstance(params, Params):
            raise TypeError(f"params: expected milc.wirebonder.Params, got {type(params).__name__}")
        self._core = _milc.WireBonderCore(params, fidelity, input, seed)
        self._params = params
        self._fidelity = fidelity
        self._input = input
        self._seed = int(seed)
        self._next_trial = 0

    # -- properties --------------------------------------------------------------------
    @property
    def fs(self) -> float:
        """Sample rate in Hz.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> wb.fs
        10000.0
        """
        return self._core.fs

    @property
    def params(self) -> Params:
        """The parameters.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> wb.params.m1 > 0
        True
        """
        return self._params

    @property
    def fidelity(self) -> str:
        """``"rigid"`` or ``"realistic"``.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> wb.fidelity
        'rigid'
        """
        return self._fidelity

    @property
    def input(self) -> str:
        """``"force"`` or ``"current"``.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> WireBonder(input="current").input
        'current'
        """
        return self._input

    @property
    def seed(self) -> int:
        """Seed of the measurement noise.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> WireBonder(seed=7).seed
        7
        """
        return self._seed

    @property
    def delay(self) -> float:
        """Input delay in samples actually simulated (0 in the rigid fidelity).

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> WireBonder().delay, WireBonder(fidelity="realistic").delay
        (0.0, 0.7)
        """
        return self._core.delay

    @property
    def saturation(self) -> NDArray[np.float64]:
        """Saturation limits of ``u`` per axis, in input units.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> wb.saturation  # N, N, N·m
        array([300. , 300. ,   4.8])
        """
        return np.array(self._core.saturation)

    def equilibrium_z(self) -> float:
        """Z of the bond tip at rest (m), where pivot spring and gravity balance in (A.1).

        References should start (and end) here for the Z axis to be at rest.

        Returns
        -------
        float
            z in m (negative: the tip sags).

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> round(wb.equilibrium_z() * 1e3, 4)  # mm
        -2.4193
        """
        return self._core.equilibrium_z()

    def physical_parameters(self) -> dict[str, float]:
        """The plant's physical parameters as they act in this fidelity (effects switched
        off, or absent in the rigid fidelity, are 0): ``mx = m1+m2+m3``, ``my = m2+m3``,
        ``m3``, ``b32y``, ``b32z``, ``inertia = I3xx + m3(b32y² + b32z²)``, ``k_gamma0`` …
        ``k_gamma3``, ``kvx, kvy, kvz``, ``fcx, fcy, fcz``, ``g``, ``l``, the input gains
        ``gain_x, gain_y, gain_z`` (plant motor constants) and ``nominal_x, …`` (nominal
        ones; 1 in force mode), ``flexible`` (1 when the flexible modes are on).

        Returns
        -------
        dict of str to float
            SI units.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> p = wb.physical_parameters()
        >>> p["mx"], p["my"], p["fcx"]  # kg, kg, N (no friction in the rigid fidelity)
        (2.25, 1.05, 0.0)
        """
        return dict(self._core.physical_parameters())

    # -- simulation --------------------------------------------------------------------
    def run(self, reference: Any, f: ArrayLike | None = None, *, trial: int | None = None) -> Trial:
        """Run one closed-loop trial.

        Parameters
        ----------
        reference : milc.reference.Reference or array (n, 3)
            Reference positions ``[rx, ry, rz]`` in m.
        f : array (n, 3), optional
            Feedforward added to the controller output at the plant input (input units);
            default zeros. The error is ``e = S·r − J0·f`` (II.1).
        trial : int, optional
            Noise-stream index; default: the next one of this object (0, 1, 2, …).

        Notes
        -----
        The trial starts at rest at ``r(0)`` with the loop in steady state given ``f(0)``
        (the integrators hold the input that keeps the stage there). Raises ``ValueError``
        for bad shapes or non-finite values and :class:`milc.SimulationError` if the
        simulation diverges (naming the axis and the sample).

        Returns
        -------
        Trial
            The trial's signals.

        Raises
        ------
        ValueError
            Bad shapes or values that are not finite.
        milc.SimulationError
            The simulation diverged.

        Examples
        --------
        >>> import milc
        >>> from milc import wirebonder as W
        >>> wb = W.WireBonder()
        >>> r = W.paper_task(wb, 1000)
        >>> trial = wb.run(r)
        >>> trial.trial, wb.run(r).trial, trial.e.shape  # the noise stream advances
        (0, 1, (1000, 3))
        """
        r = _positions(reference)
        ff = np.zeros((r.shape[0] if r.ndim else 0, 3)) if f is None else as_float_array("f", f)
        k = self._next_trial if trial is None else trial
        y, e, u = self._core.run(r, ff, k)
        if trial is None:
            self._next_trial += 1
        n = y.shape[0]
        r = np.ascontiguousarray(r, dtype=np.float64).reshape(n, 3).copy()
        ff = np.ascontiguousarray(ff, dtype=np.float64).reshape(n, 3).copy()
        return Trial(y=y, e=e, u=u, f=ff, r=r, trial=int(k), fs=self.fs)

    def simulate_open_loop(self, u: ArrayLike, x0: ArrayLike | None = None) -> NDArray[np.float64]:
        """Open-loop plant response to the input ``u`` (n, 3) held over each sample.

        ``x0 = [x, y, γ, ẋ, ẏ, γ̇]`` (default: at rest at x = y = 0, z = equilibrium). Returns
        In the rigid fidelity this integrates (A.1) with fixed-step RK4.

        Parameters
        ----------
        u : array_like, shape (n, 3)
            The plant input (input units), held over each sample.
        x0 : array_like, shape (6,), optional
            The initial state ``[x, y, γ, ẋ, ẏ, γ̇]`` (m, m, rad, m/s, m/s, rad/s).

        Returns
        -------
        numpy.ndarray, shape (n + 1, 3)
            The noise-free outputs ``[x, y, z]`` (m) at t = k/fs for k = 0 … n.

        Raises
        ------
        ValueError
            Bad shapes or values that are not finite.

        Examples
        --------
        >>> import numpy as np
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> y = wb.simulate_open_loop(np.zeros((5, 3)))  # at rest at the equilibrium
        >>> y.shape, bool(np.allclose(y[-1], [0.0, 0.0, wb.equilibrium_z()]))
        ((6, 3), True)
        """
        a = as_float_array("u", u)
        if x0 is None:
            x = np.array([0.0, 0.0, -self.equilibrium_z() / self._params.l, 0.0, 0.0, 0.0])
        else:
            x = as_signal("x0", as_float_array("x0", x0).reshape(1, -1), 1, 6)[0]
        return self._core.simulate_open_loop(a, [float(v) for v in x])

    def _position(self, position: ArrayLike | None) -> list[float]:
        if position is None:
            return [0.0, 0.0, self.equilibrium_z()]
        p = as_signal("position", as_float_array("position", position).reshape(1, -1), 1, 3)
        return [float(v) for v in p[0]]

    def process_sensitivity(
        self, n: int, position: ArrayLike | None = None, coulomb: str = "sliding"
    ) -> BlockToeplitz:
        """The process sensitivity ``J0 = S·G`` from ``f`` to ``y`` (II.1) as a lifted
        :class:`milc.BlockToeplitz` of ``n`` samples, with all coupling blocks.

        Linearised at ``position = [x, y, z]`` (default: x = y = 0, z at equilibrium): the
        continuous plant is linearised exactly (central differences of the vector field),
        discretised with ZOH and the fractional input delay by the matrix exponential, and
        closed with the same discrete controllers as :meth:`run`. ``markov[i, j, k]`` is
        output i at sample k after a unit f_j at sample 0 (zero at k = 0: no feedthrough).
        Quantisation and noise are not part of J0.

        ``coulomb`` says how the (smoothed) Coulomb friction of the realistic model enters:

        - ``"sliding"`` (default): the stage slides, ``|v| ≫ coulomb_v``, as along an ILC
          task; the friction force is locally constant and drops out of J0 (the bases learn
          it as a sign(v) column). This is the J0 of small excitations on a moving stage.
        - ``"rest"``: the stage stands still and the excitation stays below ``coulomb_v``;
          the friction then acts as a viscous damping ``fc / coulomb_v`` (about 200 N·s/m on
          X with the defaults, against kvx = 8).

        Without Coulomb friction (rigid fidelity, or switched off) both are the same.

        Parameters
        ----------
        n : int
            Trial length in samples.
        position : array_like, shape (3,), optional
            The operating point ``[x, y, z]`` in m.
        coulomb : {"sliding", "rest"}
            How Coulomb friction enters (above).

        Returns
        -------
        milc.BlockToeplitz
            J0 of shape (3n, 3n), n Markov parameters.

        Raises
        ------
        ValueError
            ``n`` < 1, a bad position or an unknown ``coulomb``.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> J0 = wb.process_sensitivity(20)
        >>> J0.shape, float(abs(J0.markov[:, :, 0]).max())  # no feedthrough
        ((60, 60), 0.0)
        """
        markov = self._core.process_sensitivity(n, self._position(position), coulomb)
        return BlockToeplitz(markov, markov.shape[2])

    def true_theta(self, name: str) -> NDArray[np.float64]:
        """θ of basis ``name`` from this plant's own parameters, in the basis' column order.

        Each column of the basis table (:data:`milc.wirebonder.PRESETS`) names the physical
        parameter it estimates; its value comes from :meth:`physical_parameters`. Force
        bases ("siso", "psi1" … "psi4") get the rigid-body parameters of (A.1) plus the
        modelled viscous friction (kv*) and stiffness polynomial (kgamma0, kgamma2, kgamma3);
        effects switched off, or absent in the rigid fidelity, are exactly 0. Force-mode gain
        errors (``*_mismatch``) are actuator errors, not parameters of (A.1), and are not
        folded in. Current bases go through the plant's motor constants K·(1 + mismatch)
        (V.2)–(V.8): "psi_l" is parameter / K_plant; "psi_m" (rows already divided by the
        nominal K) is parameter · K_nominal / K_plant.

        Parameters
        ----------
        name : str
            A basis preset (:data:`milc.wirebonder.PRESETS`).

        Returns
        -------
        numpy.ndarray, shape (nθ,)
            θ in the basis' column order (:func:`milc.wirebonder.basis_names`), SI units.

        Raises
        ------
        ValueError
            Naming what the model lacks where a column has no physical counterpart: snap
            terms (III.13) of a realistic plant with flexible modes, a current basis on a
            force-mode plant (or vice versa), or a "psi_m" column shared between rows whose
            motor constants are mismatched differently.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> wb.true_theta("psi1")  # m1+m2+m3, m2+m3, m3·b32y, m3·b32z, I, kγ
        array([2.2500e+00, 1.0500e+00, 3.7500e-03, 2.0000e-03, 2.7225e-04, 1.5000e+00])
        """
        return np.asarray(
            _bases.true_theta(name, self.physical_parameters(), self._input), dtype=float
        )

    def spectral_radius(self, position: ArrayLike | None = None, coulomb: str = "sliding") -> float:
        """Spectral radius of the linearised sampled closed loop (< 1: stable).

        Parameters
        ----------
        position : array_like, shape (3,), optional
            The operating point ``[x, y, z]`` in m (default: x = y = 0, z at equilibrium).
        coulomb : {"sliding", "rest"}
            Coulomb friction as in :meth:`process_sensitivity`.

        Returns
        -------
        float

        Raises
        ------
        ValueError
            A bad position or an unknown ``coulomb``.

        Examples
        --------
        >>> from milc.wirebonder import WireBonder
        >>> wb = WireBonder()
        >>> round(wb.spectral_radius(), 4)
        0.9871
        """
        return self._core.spectral_radius(self._position(position), coulomb)

    # -- pickling, repr ----------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        return {
            "params": self._params,
            "fidelity": self._fidelity,
            "input": self._input,
            "seed": self._seed,
            "next_trial": self._next_trial,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["params"], state["fidelity"], state["input"], state["seed"])  # type: ignore[misc]
        self._next_trial = state["next_trial"]

    def __repr__(self) -> str:
        custom = AB383_LIKE != self._params
        return (
            f"WireBonder(fidelity={self._fidelity!r}, input={self._input!r}, seed={self._seed}, "
            f"fs={self.fs:g}, params={'custom' if custom else 'AB383_LIKE'})"
        )
