"""The virtual wire bonder: rigid-body model (A.1) or a realistic stage under feedback.

A three-axis bond head (X carriage, Y carriage, Z rocker about a pivot) under discrete
per-axis feedback, simulated in Rust (``milc._milc``): ZOH inputs, fixed-step RK4, saturation.

* Inputs ``u`` (and the feedforward ``f``) are ``[Fx, Fy, a·Fz]`` in N, N, N·m in force mode,
  the left-hand sides of (A.1), or ``[Ix, Iy, Iz]`` in A in current mode, with
  ``F = K·I`` through the motor constants (V.2).
* Outputs are ``[x, y, z]`` in m with ``z = −l·γ``; references ``r = [rx, ry, rz]``.
* ``f`` is added to the controller output at the plant input, so the error is
  ``e = S·r − J0·f`` (II.1) with the process sensitivity ``J0 = S·G``
  (:meth:`WireBonder.process_sensitivity`).

``fidelity="rigid"`` is exactly (A.1) under feedback. ``fidelity="realistic"`` adds what real
stages have and the basis functions miss: viscous and (smoothed) Coulomb friction, a cubic
pivot-stiffness polynomial, one flexible mode per axis between actuator and sensor, weak
cross-axis modal coupling, a fractional input delay, position-dependent force ripple, motor
constants of the plant that differ from the nominal ones, encoder quantisation and seeded
measurement noise; each is switched by a ``*_on`` parameter of :class:`Params`.

Example::

    import numpy as np
    from milc.wirebonder import WireBonder
    wb = WireBonder(fidelity="realistic")
    r = np.zeros((2000, 3)); r[:, 2] = wb.equilibrium_z()
    trial = wb.run(r, np.zeros((2000, 3)))     # trial.y, trial.e, trial.u, trial.f
"""

from __future__ import annotations

import dataclasses
import difflib
import os
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._operators import BlockToeplitz
from ._validate import as_float_array, as_int, as_positive_int, as_signal

__all__ = ["AB383_LIKE", "BASIS_NAMES", "Params", "Trial", "WireBonder", "basis", "basis_names"]

_FIDELITIES = ("rigid", "realistic")
_INPUTS = ("force", "current")


@dataclass(frozen=True)
class Params:
    """Every parameter of the virtual wire bonder (SI units).

    The defaults are :data:`AB383_LIKE`: *illustrative* values of an AB383-like bonder,
    physically consistent but not the real machine's (those are confidential). The rigid
    model (A.1) uses the masses ``m1, m2, m3``, the rocker geometry ``b32y, b32z``, the
    inertia ``i3xx``, the pivot stiffness ``k_gamma``, the lever ``a`` and the tip distance
    ``l``; motor constants ``kx, ky, kz`` enter in current mode (V.2). The ``*_on`` switches
    act only in the realistic fidelity.

    Change values with :meth:`replace` (unknown names are rejected) or load them from TOML
    with :meth:`from_toml`. Ranges are checked on construction (``ValueError`` naming the
    parameter).
    """

    fs: float = 10000.0
    """Sample rate of the feedback loop in Hz."""
    m1: float = 1.2
    """X-carriage mass m1 in kg (moves in x only)."""
    m2: float = 0.8
    """Y-carriage mass m2 in kg (moves in x and y)."""
    m3: float = 0.25
    """Bond-head (Z rocker) mass m3 in kg (moves in x, y and rotates by γ)."""
    b32y: float = 0.015
    """Centre of mass of the rocker from the pivot along y, b32y, in m."""
    b32z: float = 0.008
    """Centre of mass of the rocker from the pivot along z, b32z, in m."""
    i3xx: float = 2e-4
    """Rocker inertia about its own centre of mass, I3xx, in kg·m²."""
    k_gamma: float = 1.5
    """Linear pivot stiffness kγ in N·m/rad."""
    a: float = 0.08
    """Lever arm a of the Z motor in m (third input is the torque a·Fz)."""
    l: float = 0.1  # noqa: E741 - the paper's name
    """Distance l from the pivot to the bond tip in m (z = −l·γ)."""
    g: float = 9.80665
    """Gravitational acceleration in m/s²."""
    kx: float = 25.0
    """Nominal motor constant Kx in N/A (current mode, V.2)."""
    ky: float = 25.0
    """Nominal motor constant Ky in N/A."""
    kz: float = 12.0
    """Nominal motor constant Kz in N/A (torque = a·Kz·Iz)."""
    bw_x: float = 150.0
    """Feedback bandwidth (crossover) of X in Hz."""
    bw_y: float = 150.0
    """Feedback bandwidth of Y in Hz."""
    bw_z: float = 250.0
    """Feedback bandwidth of Z in Hz."""
    lead_ratio: float = 3.0
    """Lead filter: zero at bw/lead_ratio, pole at bw·lead_ratio."""
    int_ratio: float = 0.15
    """Integrator zero at int_ratio·bw."""
    lp_ratio: float = 6.0
    """Second-order low-pass at lp_ratio·bw."""
    lp_zeta: float = 0.7
    """Damping ratio of the low-pass."""
    fx_max: float = 300.0
    """Saturation of the X force in N (in current mode: fx_max/Kx amperes)."""
    fy_max: float = 300.0
    """Saturation of the Y force in N."""
    fz_max: float = 60.0
    """Saturation of the Z motor force in N (torque a·fz_max)."""
    substeps: int = 2
    """RK4 substeps per sample (fixed step)."""
    max_error: float = 0.05
    """A trial is declared diverged when |r − y| exceeds this on any axis, in m."""
    friction_viscous_on: bool = True
    """Realistic: viscous friction (kvx, kvy, kvz) on."""
    kvx: float = 8.0
    """Viscous friction of X in N·s/m."""
    kvy: float = 6.0
    """Viscous friction of Y in N·s/m."""
    kvz: float = 2e-3
    """Viscous friction of the pivot in N·m·s/rad."""
    friction_coulomb_on: bool = True
    """Realistic: Coulomb friction on, smoothed: fc·x/√(1 + x²) with x = v/v_c."""
    fcx: float = 0.4
    """Coulomb friction of X in N."""
    fcy: float = 0.3
    """Coulomb friction of Y in N."""
    fcz: float = 1e-3
    """Coulomb friction of the pivot in N·m."""
    coulomb_v: float = 2e-3
    """Smoothing velocity of Coulomb friction on X and Y, in m/s."""
    coulomb_w: float = 2e-2
    """Smoothing angular velocity of Coulomb friction on the pivot, in rad/s."""
    stiffness_poly_on: bool = True
    """Realistic: nonlinear pivot stiffness k0 + kγ·γ + k2·γ² + k3·γ³ on."""
    k_gamma0: float = 5e-3
    """Constant pivot torque (preload) k0 in N·m."""
    k_gamma2: float = 3.0
    """Quadratic pivot stiffness k2 in N·m/rad²."""
    k_gamma3: float = 150.0
    """Cubic pivot stiffness k3 in N·m/rad³."""
    flexible_on: bool = True
    """Realistic: one flexible mode per axis between actuator and sensor on."""
    mode_x: float = 650.0
    """Frequency of the X flexible mode in Hz."""
    mode_y: float = 800.0
    """Frequency of the Y flexible mode in Hz."""
    mode_z: float = 950.0
    """Frequency of the Z flexible mode in Hz."""
    mode_zeta: float = 0.03
    """Damping ratio of the flexible modes."""
    mode_rho: float = 0.05
    """Modal participation ρ of each axis' own acceleration: sensor = rigid + η with η̈ + 2ζωη̇ +
    ω²η = ρ·q̈, so y/q = 1 + ρs²/(s² + 2ζωs + ω²).
    """
    cross_coupling_on: bool = True
    """Realistic: weak cross-axis flexible coupling on."""
    mode_cross: float = 0.01
    """Participation of the other axes' accelerations in each axis' mode."""
    delay_on: bool = True
    """Realistic: input delay on."""
    delay_samples: float = 0.7
    """Input delay in samples (fractional allowed), between controller and actuator."""
    ripple_on: bool = True
    """Realistic: position-dependent force ripple on."""
    ripple: float = 0.01
    """Relative force-ripple amplitude: F·(1 + ripple·sin(2π·pos/ripple_pitch + φ_axis))."""
    ripple_pitch: float = 0.012
    """Magnetic pitch of the force ripple in m (position in output coordinates)."""
    motor_mismatch_on: bool = True
    """Realistic: motor constants of the plant differ from the nominal ones."""
    kx_mismatch: float = 0.03
    """Relative error of the plant's Kx: K_plant = K·(1 + kx_mismatch)."""
    ky_mismatch: float = -0.02
    """Relative error of the plant's Ky."""
    kz_mismatch: float = 0.04
    """Relative error of the plant's Kz."""
    quantization_on: bool = True
    """Realistic: encoder quantisation on."""
    encoder_res: float = 5e-9
    """Encoder resolution in m (all three outputs)."""
    noise_on: bool = True
    """Realistic: seeded measurement noise on."""
    noise_std: float = 2e-9
    """Standard deviation of the measurement noise in m."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            kind = _KINDS[f.name]
            if kind == "bool":
                if not isinstance(v, (bool, np.bool_)):
                    raise ValueError(f"{f.name}: expected a bool, got {type(v).__name__} {v!r}")
                object.__setattr__(self, f.name, bool(v))
            elif kind == "int":
                object.__setattr__(self, f.name, as_int(f.name, v))
            else:
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)):
                    raise ValueError(f"{f.name}: expected a number, got {type(v).__name__} {v!r}")
                object.__setattr__(self, f.name, float(v))
        # Ranges are checked once, in Rust (the same checks the simulator relies on).
        _milc.plant_params_from_toml("", self.as_dict())

    def as_dict(self) -> dict[str, Any]:
        """All parameters as a plain dict."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> Params:
        """A copy with ``changes`` applied; unknown names raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(self)}
        for k in changes:
            if k not in names:
                close = difflib.get_close_matches(k, names, n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                raise ValueError(f"Params.replace: unknown parameter {k!r}{hint}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str], base: Params | None = None) -> Params:
        """Parameters from a TOML file of ``name = value`` lines on top of ``base``
        (default :data:`AB383_LIKE`); unknown names raise ``ValueError``."""
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        base = AB383_LIKE if base is None else base
        try:
            d: dict[str, Any] = _milc.plant_params_from_toml(text, base.as_dict())
        except ValueError as exc:
            raise ValueError(f"{os.fspath(path)}: {exc}") from None
        return cls(**d)

    def to_toml(self) -> str:
        """The parameters as TOML text (read back by :meth:`from_toml`)."""
        lines = []
        for k, v in self.as_dict().items():
            lines.append(f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}")
        return "\n".join(lines) + "\n"


_KINDS: dict[str, str] = {k: v[0] for k, v in _milc.plant_param_docs().items()}

AB383_LIKE = Params()
"""Illustrative default parameters of an AB383-like wire bonder (not the confidential real
values): m1 1.2 kg, m2 0.8 kg, m3 0.25 kg, b32y 15 mm, b32z 8 mm, I3xx 2e-4 kg·m², kγ
1.5 N·m/rad, a 80 mm, l 100 mm, fs 10 kHz, bandwidths 150/150/250 Hz."""


@dataclass(frozen=True)
class Trial:
    """The signals of one closed-loop trial, each of shape (n, 3).

    ``y`` measured outputs [x, y, z] (quantised and noisy in the realistic fidelity),
    ``e = r − y`` the tracking error, ``u = sat(C·e + f)`` the plant input commanded at each
    sample (before delay, ripple and motor-constant mismatch), ``f`` the feedforward,
    ``r`` the reference; ``trial`` the noise-stream index, ``fs`` the sample rate.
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
        """Sample times k/fs in s."""
        return np.arange(self.y.shape[0]) / self.fs


def _as_reference(reference: Any) -> NDArray[np.float64]:
    pos = getattr(reference, "pos", reference)
    r = as_float_array("reference", pos)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 1:
        hint = " (time runs along axis 0: did you mean r.T?)" if r.shape[:1] == (3,) else ""
        raise ValueError(
            f"reference: expected positions of shape (n, 3) with n >= 1, got {r.shape}{hint}"
        )
    return as_signal("reference", r, r.shape[0], 3)


def _coulomb(coulomb: str) -> str:
    if coulomb not in ("sliding", "rest"):
        raise ValueError(f"coulomb: expected 'sliding' or 'rest', got {coulomb!r}")
    return coulomb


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
        Seed of the measurement noise; trial ``k`` uses noise stream ``k``, so the same seed
        gives the same sequence of trials.

    The feedback per axis is a PID with lead and low-pass designed for the bandwidths
    ``bw_x, bw_y, bw_z`` on the nominal rigid axis (the Z gain is negative as z = −l·γ),
    discretised by Tustin. A ``ValueError`` is raised if the linearised loop is unstable.
    Objects pickle; the trial counter travels with them.
    """

    def __init__(
        self,
        params: Params = AB383_LIKE,
        fidelity: str = "rigid",
        input: str = "force",  # noqa: A002 - the name is the public API
        seed: int = 0,
    ) -> None:
        if not isinstance(params, Params):
            raise TypeError(f"params: expected milc.wirebonder.Params, got {type(params).__name__}")
        if fidelity not in _FIDELITIES:
            raise ValueError(f"fidelity: expected one of {_FIDELITIES}, got {fidelity!r}")
        if input not in _INPUTS:
            raise ValueError(f"input: expected one of {_INPUTS}, got {input!r}")
        seed = as_int("seed", seed)
        if not 0 <= seed < 2**64:
            raise ValueError(f"seed: expected 0 <= seed < 2**64, got {seed}")
        try:
            core = _milc.WireBonderCore(params.as_dict(), fidelity, input, seed)
        except ValueError as exc:
            raise ValueError(f"params: {exc}") from None
        self._core = core
        self._params = params
        self._fidelity = fidelity
        self._input = input
        self._seed = seed
        self._next_trial = 0

    # -- properties --------------------------------------------------------------------
    @property
    def fs(self) -> float:
        """Sample rate in Hz."""
        return self._core.fs

    @property
    def params(self) -> Params:
        return self._params

    @property
    def fidelity(self) -> str:
        return self._fidelity

    @property
    def input(self) -> str:
        return self._input

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def delay(self) -> float:
        """Input delay in samples actually simulated (0 in the rigid fidelity)."""
        return self._core.delay

    @property
    def saturation(self) -> NDArray[np.float64]:
        """Saturation limits of ``u`` per axis, in input units."""
        return np.array(self._core.saturation)

    def equilibrium_z(self) -> float:
        """Z of the bond tip at rest (m), where pivot spring and gravity balance in (A.1).

        References should start (and end) here for the Z axis to be at rest."""
        return self._core.equilibrium_z()

    # -- simulation --------------------------------------------------------------------
    def run(self, reference: Any, f: ArrayLike | None = None, *, trial: int | None = None) -> Trial:
        """Run one closed-loop trial.

        Parameters
        ----------
        reference : array (n, 3) or object with ``.pos`` (n, 3)
            Reference positions ``[rx, ry, rz]`` in m.
        f : array (n, 3), optional
            Feedforward added to the controller output at the plant input (input units);
            default zeros. The error is ``e = S·r − J0·f`` (II.1).
        trial : int, optional
            Noise-stream index; default: the next one of this object (0, 1, 2, …).

        The trial starts at rest at ``r(0)`` with the loop in steady state given ``f(0)``
        (the integrators hold the input that keeps the stage there). Raises ``ValueError``
        for bad shapes or non-finite values, or if the simulation diverges (naming the axis
        and the sample).
        """
        r = _as_reference(reference)
        n = r.shape[0]
        ff = np.zeros((n, 3)) if f is None else as_signal("f", f, n, 3)
        if trial is None:
            k = self._next_trial
            self._next_trial += 1
        else:
            k = as_int("trial", trial)
            if k < 0:
                raise ValueError(f"trial: expected an integer >= 0, got {k}")
        r = np.ascontiguousarray(r)
        ff = np.ascontiguousarray(ff)
        y, e, u = self._core.run(r, ff, k)
        return Trial(y=y, e=e, u=u, f=ff.copy(), r=r.copy(), trial=k, fs=self.fs)

    def simulate_open_loop(self, u: ArrayLike, x0: ArrayLike | None = None) -> NDArray[np.float64]:
        """Open-loop plant response to the input ``u`` (n, 3) held over each sample.

        ``x0 = [x, y, γ, ẋ, ẏ, γ̇]`` (default: at rest at x = y = 0, z = equilibrium). Returns
        the noise-free outputs ``[x, y, z]`` at t = k/fs for k = 0..n, shape (n + 1, 3).
        In the rigid fidelity this integrates (A.1) with fixed-step RK4.
        """
        a = as_float_array("u", u)
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"u: expected shape (n, 3), got {a.shape}")
        a = as_signal("u", a, a.shape[0], 3)
        if x0 is None:
            x = np.array([0.0, 0.0, -self.equilibrium_z() / self._params.l, 0.0, 0.0, 0.0])
        else:
            x = as_float_array("x0", x0)
            if x.shape != (6,):
                raise ValueError(f"x0: expected shape (6,) [x, y, γ, ẋ, ẏ, γ̇], got {x.shape}")
            if not np.all(np.isfinite(x)):
                raise ValueError("x0: must be finite")
        return self._core.simulate_open_loop(np.ascontiguousarray(a), np.ascontiguousarray(x))

    def _position(self, position: ArrayLike | None) -> list[float]:
        if position is None:
            return [0.0, 0.0, self.equilibrium_z()]
        p = as_float_array("position", position)
        if p.shape != (3,):
            raise ValueError(f"position: expected [x, y, z] of shape (3,), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"position: must be finite, got {p}")
        return [float(v) for v in p]

    def process_sensitivity(
        self,
        n: int,
        position: ArrayLike | None = None,
        coulomb: Literal["sliding", "rest"] = "sliding",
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

        - ``"sliding"`` (default): the stage slides, |v| ≫ ``coulomb_v``, as along an ILC
          task; the friction force is locally constant and drops out of J0 (the bases learn
          it as a sign(v) column). This is the J0 of small excitations on a moving stage.
        - ``"rest"``: the stage stands still and the excitation stays below ``coulomb_v``;
          the friction then acts as a viscous damping ``fc / coulomb_v`` (about 200 N·s/m on
          X with the defaults, against kvx = 8).

        Without Coulomb friction (rigid fidelity, or switched off) both are the same.
        """
        n = as_positive_int("n", n)
        pos = self._position(position)
        coulomb = _coulomb(coulomb)
        try:
            markov = self._core.process_sensitivity(n, pos, coulomb)
        except ValueError as exc:
            raise ValueError(f"params: {exc}") from None
        return BlockToeplitz(markov, n)

    def true_theta(self, name: str) -> NDArray[np.float64]:
        """θ of basis ``name`` from this plant's own parameters, in the basis' column order.

        Force bases ("siso", "psi1" … "psi4") get the rigid-body parameters of (A.1) plus the
        modelled viscous friction (kv*) and stiffness polynomial (kgamma0, kgamma2, kgamma3);
        effects switched off, or absent in the rigid fidelity, are exactly 0. Force-mode gain
        errors (``*_mismatch``) are actuator errors, not parameters of (A.1), and are not
        folded in. Current bases go through the plant's motor constants K·(1 + mismatch)
        (V.2)–(V.8): "psi_l" is parameter / K_plant; "psi_m" (rows already divided by the
        nominal K) is parameter · K_nominal / K_plant.

        Raises ValueError naming what the model lacks where a column has no physical
        counterpart: snap terms (III.13) of a realistic plant with flexible modes, a current
        basis on a force-mode plant (or vice versa), or a "psi_m" column shared between rows
        whose motor constants are mismatched differently.
        """
        from ._wb_basis import basis_names

        names = basis_names(name)
        current = name in ("psi_m", "psi_l")
        if current != (self._input == "current"):
            want = "current" if current else "force"
            raise ValueError(
                f"name: basis {name!r} parametrises {want}s but this plant's input is "
                f"{self._input!r}; use WireBonder(input={want!r})"
            )
        p = self._params
        real = self._fidelity == "realistic"

        def on(flag: str, value: float) -> float:
            return value if real and getattr(p, flag) else 0.0

        inertia = p.i3xx + p.m3 * (p.b32y**2 + p.b32z**2)
        phys = {
            "m1+m2+m3": p.m1 + p.m2 + p.m3,
            "m2+m3": p.m2 + p.m3,
            "m3*b32y": p.m3 * p.b32y,
            "m3*b32z": p.m3 * p.b32z,
            "I": inertia,
            "kgamma": p.k_gamma,
            "kvx": on("friction_viscous_on", p.kvx),
            "kvy": on("friction_viscous_on", p.kvy),
            "kvz": on("friction_viscous_on", p.kvz),
            "kgamma0": on("stiffness_poly_on", p.k_gamma0),
            "kgamma2": on("stiffness_poly_on", p.k_gamma2),
            "kgamma3": on("stiffness_poly_on", p.k_gamma3),
        }
        mism = [
            1.0 + on("motor_mismatch_on", v) for v in (p.kx_mismatch, p.ky_mismatch, p.kz_mismatch)
        ]
        k_plant = {"Kx": p.kx * mism[0], "Ky": p.ky * mism[1], "a*Kz": p.a * p.kz * mism[2]}
        # rows each parameter enters in psi_m (the Ψ2 structure): x, y, z = 0, 1, 2
        rows_m = {"m1+m2+m3": [0], "kvx": [0], "m2+m3": [1], "kvy": [1],
                  "m3*b32y": [1, 2], "m3*b32z": [1, 2], "I": [2], "kvz": [2], "kgamma": [2]}
        out = []
        for col in names:
            base = col.split("[")[0]
            if base.startswith("snap_"):
                if real and p.flexible_on:
                    raise ValueError(
                        f"name: column {col!r} of {name!r} has no physical counterpart in the "
                        "realistic model (its flexible modes are not a snap coefficient); the "
                        "rigid model's snap coefficient is 0"
                    )
                out.append(0.0)
            elif name == "psi_l":
                par, _, den = base.partition("/")
                par = par.strip("()")
                out.append(phys[par] / k_plant[den.strip("()")])
            elif name == "psi_m":
                ratios = {1.0 / mism[r] for r in rows_m[base]}
                if max(ratios) - min(ratios) > 1e-12:
                    raise ValueError(
                        f"name: column {col!r} of 'psi_m' is shared by rows whose motor "
                        "constants are mismatched differently (ky_mismatch != kz_mismatch): "
                        "no single θ is exact"
                    )
                out.append(phys[base] * ratios.pop())
            else:
                out.append(phys[base])
        return np.asarray(out, dtype=float)

    def spectral_radius(
        self,
        position: ArrayLike | None = None,
        coulomb: Literal["sliding", "rest"] = "sliding",
    ) -> float:
        """Spectral radius of the linearised sampled closed loop at ``position`` (< 1: stable),
        Coulomb friction as in :meth:`process_sensitivity`."""
        return self._core.spectral_radius(self._position(position), _coulomb(coulomb))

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


from ._wb_basis import BASIS_NAMES, basis, basis_names  # noqa: E402  (milc.wirebonder.basis)
