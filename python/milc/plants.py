"""Plants: the protocol every trial loop, identification experiment and campaign drives, and a
discrete closed loop built from one's own models for rehearsing on a model of one's machine.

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

from ._milc import SimulationError
from ._operators import BlockToeplitz, _ss_markov, state_space
from ._validate import as_float_array, as_int, as_signal
from .reference import Reference

__all__ = ["ClosedLoop", "Plant", "PlantTrial", "Trial"]


@runtime_checkable
class PlantTrial(Protocol):
    """What a plant's ``run`` returns: the measured outputs ``y`` and the error ``e = r − y``,
    each (n, ny); plants that can also give the input ``u`` they applied."""

    @property
    def y(self) -> NDArray[np.float64]: ...

    @property
    def e(self) -> NDArray[np.float64]: ...


@runtime_checkable
class Plant(Protocol):
    """A machine (real or simulated) under feedback that milc can run trials on.

    ``fs`` the sample rate (Hz), ``ny`` outputs, ``nu`` inputs; ``run(reference, f)`` runs one
    trial following ``reference`` (a :class:`milc.reference.Reference` of ``ny`` channels) with
    the feedforward ``f`` (n, nu) added at the plant input, and returns a :class:`PlantTrial`.
    """

    @property
    def fs(self) -> float: ...

    @property
    def ny(self) -> int: ...

    @property
    def nu(self) -> int: ...

    def run(self, reference: Reference, f: NDArray[np.float64]) -> PlantTrial: ...


@dataclass(frozen=True)
class Trial:
    """One trial of a :class:`ClosedLoop`: outputs ``y`` (n, ny), error ``e = r − y``, the
    plant input ``u`` (n, nu) (controller + feedforward + the force law's force), the
    feedforward ``f`` and the reference positions ``r``."""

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
        Coulomb friction ``-fc * np.tanh(v / v_c)`` on an axis); ``v`` are the outputs'
        velocities by backward differences (0 at the first sample).
    noise_std : float or (ny,)
        Standard deviation of white measurement noise added to ``y`` (seeded).
    seed : int
        Seed of the noise; trial k of this object uses noise stream k.

    Notes
    -----
    Per sample k: ``y_k = C_G x_k + noise``, ``e_k = r_k − y_k``, ``u_k = C(e)_k + f_k +
    force(t_k, y_k, v_k)``, then the states advance. A trial starts in the loop's steady
    state at ``r(0)`` and ``f(0)``. :meth:`process_sensitivity` gives J0 = (I + GC)⁻¹G from
    f to y of the linear loop (without the force law).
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
        Ag, Bg, Cg, Dg, dt = state_space(G, "G")
        Ac, Bc, Cc, Dc, dtc = state_space(C, "C")
        ny, nu = int(Cg.shape[0]), int(Bg.shape[1])
        if np.any(Dg != 0):
            raise ValueError(
                "G: expected a strictly proper plant (D = 0): an output that depends on the "
                "input of the same sample makes an algebraic loop"
            )
        if Bc.shape[1] != ny or Cc.shape[0] != nu:
            raise ValueError(
                f"C: expected a controller from {ny} errors to {nu} commands (G has {nu} inputs, "
                f"{ny} outputs), got {Bc.shape[1]} inputs and {Cc.shape[0]} outputs"
            )
        if abs(float(dt) - float(dtc)) > 1e-12 * abs(float(dt)):
            raise ValueError(f"C: sample time {float(dtc)} differs from G's {float(dt)}")
        if force is not None and not callable(force):
            raise TypeError(
                f"force: expected a callable force(t, y, v), got {type(force).__name__}"
            )
        ng = Ag.shape[0]
        # closed loop in z = [x_G, x_C], inputs r, f + w (w the force law's force)
        self._acl = np.block([[Ag - Bg @ Dc @ Cg, Bg @ Cc], [-Bc @ Cg, Ac]])
        self._br = np.vstack([Bg @ Dc, Bc])
        self._bf = np.vstack([Bg, np.zeros((Ac.shape[0], nu))])
        self._cy = np.hstack([Cg, np.zeros((ny, Ac.shape[0]))])
        self._cu = np.hstack([-Dc @ Cg, Cc])  # u = cu z + Dc r + f + w
        self._dc = Dc
        radius = float(np.max(np.abs(np.linalg.eigvals(self._acl)))) if self._acl.size else 0.0
        if not radius < 1.0:
            raise ValueError(f"G, C: the closed loop is unstable (spectral radius {radius:.6g})")
        self._ng = ng
        self._ny: int = ny
        self._nu: int = nu
        self._fs = 1.0 / float(dt)
        self._force = force
        noise = np.broadcast_to(as_float_array("noise_std", noise_std), (ny,)).astype(np.float64)
        if not np.all(np.isfinite(noise)) or np.any(noise < 0):
            raise ValueError(f"noise_std: expected finite values >= 0, got {noise.tolist()}")
        self._noise = noise
        self._seed = as_int("seed", seed, 0, 2**63 - 1)
        self._next_trial = 0

    @property
    def fs(self) -> float:
        """Sample rate in Hz (1/dt of the models)."""
        return self._fs

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return self._ny

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return self._nu

    def process_sensitivity(self, n: int) -> BlockToeplitz:
        """J0 = (I + GC)⁻¹G from the feedforward to the outputs (II.1), n samples, as a
        :class:`milc.BlockToeplitz` (the linear loop: the force law is not part of it)."""
        markov = _ss_markov(self._acl, self._bf, self._cy, np.zeros((self._ny, self._nu)), n)
        return BlockToeplitz(markov, n)

    def run(self, reference: Reference, f: ArrayLike | None = None) -> Trial:
        """One trial following ``reference`` with the feedforward ``f`` (n, nu) (default 0)."""
        if not isinstance(reference, Reference):
            raise TypeError(
                f"reference: expected a milc.reference.Reference, got {type(reference).__name__}"
                " (Reference.from_samples makes one from sampled positions)"
            )
        if reference.channels != self._ny:
            raise ValueError(f"reference: expected {self._ny} channels, got {reference.channels}")
        r = np.asarray(reference.pos)
        n = r.shape[0]
        ff = np.zeros((n, self._nu)) if f is None else as_signal("f", f, n, self._nu)
        rng = np.random.default_rng([self._seed, self._next_trial])
        self._next_trial += 1
        noise = rng.standard_normal((n, self._ny)) * self._noise if np.any(self._noise) else None
        force = self._force
        dt = 1.0 / self._fs
        # steady state at r(0), f(0): z = Acl z + Br r0 + Bf (f0 + w0)
        w = np.zeros(self._nu)
        eye = np.eye(self._acl.shape[0])
        z = np.linalg.solve(eye - self._acl, self._br @ r[0] + self._bf @ (ff[0] + w))
        y_prev = self._cy @ z
        if force is not None:
            w = self._force_at(0.0, y_prev, np.zeros(self._ny))
            z = np.linalg.solve(eye - self._acl, self._br @ r[0] + self._bf @ (ff[0] + w))
            y_prev = self._cy @ z
        ny = self._ny
        acl, bf = self._acl, self._bf
        out = np.vstack([self._cy, self._cu])  # [y; u − Dc r − f − w] = out z
        drive = r @ self._br.T + ff @ bf.T  # the inputs' part of the state update
        u_open = r @ self._dc.T + ff  # the inputs' part of u
        ys = np.empty((n, ny))
        us = np.empty((n, self._nu))
        t0 = float(reference.t0)
        zero_v = np.zeros(ny)
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(n):
                yu = out @ z
                y = yu[:ny] if noise is None else yu[:ny] + noise[k]
                if force is not None:
                    v = (y - y_prev) / dt if k else zero_v
                    w = np.asarray(force(t0 + k * dt, y, v), dtype=np.float64)
                    z = acl @ z + drive[k] + bf @ w
                else:
                    z = acl @ z + drive[k]
                ys[k] = y
                us[k] = yu[ny:] + u_open[k] + w
                y_prev = y
        if not np.all(np.isfinite(us)):
            k = int(np.argmax(~np.all(np.isfinite(us), axis=1)))
            raise SimulationError(f"the closed loop diverged at sample {k}")
        return Trial(y=ys, e=r - ys, u=us, f=np.array(ff), r=np.array(r))

    def _force_at(self, t: float, y: NDArray[np.float64], v: NDArray[np.float64]) -> Any:
        assert self._force is not None
        w = np.asarray(self._force(t, y, v), dtype=np.float64)
        if w.shape != (self._nu,) or not np.all(np.isfinite(w)):
            raise ValueError(
                f"force: expected {self._nu} finite values from force(t, y, v), got {w!r} at t = "
                f"{t:g} s"
            )
        return w

    def __repr__(self) -> str:
        return f"ClosedLoop(ny={self._ny}, nu={self._nu}, fs={self._fs:g})"


# the two-mass axis builds on ClosedLoop, so it is imported after it
from ._two_mass import TwoMassAxis, two_mass_axis  # noqa: E402

__all__ += ["TwoMassAxis", "two_mass_axis"]
