"""The Z motor's cogging (``Params.cogging_on``): off by default and then without any effect,
the force of its formula when on, and the periodic candidates that express it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import milc
from milc import reference as R
from milc import wirebonder as W

COGGING = {"cogging_z": 0.7, "cogging_pitch": 6e-4, "cogging_phase": -1.2}


def test_off_by_default_and_its_settings_then_change_nothing_bitwise() -> None:
    assert W.AB383_LIKE.cogging_on is False
    base = W.WireBonder(fidelity="realistic", seed=3)
    other = W.WireBonder(W.AB383_LIKE.replace(**COGGING), fidelity="realistic", seed=3)
    r = R.point_to_point([1e-3, 2e-3, -1.5e-3], [0.01, 0.012, 0.008], [0.002, 0.004, 0.006],
                         300, base.fs, initial=[0, 0, base.equilibrium_z()])  # fmt: skip
    a, b = base.run(r), other.run(r)
    assert np.array_equal(a.e, b.e) and np.array_equal(a.u, b.u)
    on = W.WireBonder(W.AB383_LIKE.replace(cogging_on=True), fidelity="realistic", seed=3)
    assert not np.array_equal(on.run(r).e[:, 2], a.e[:, 2])
    rigid = W.WireBonder(W.AB383_LIKE.replace(cogging_on=True), fidelity="rigid")
    assert np.array_equal(rigid.run(r).e, W.WireBonder(fidelity="rigid").run(r).e)


def test_the_cogging_force_is_its_formula_on_the_pivot() -> None:
    """From rest, the cogging torque a·Fc·sin(2π·z/p + φ) accelerates the rocker through the
    (y, γ) mass matrix of (A.1): Δz(h) = −l·½·γ̈·h² to O(h³)."""
    quiet = {"friction_viscous_on": False, "friction_coulomb_on": False, "flexible_on": False}
    p_off = W.AB383_LIKE.replace(**quiet, **COGGING)
    p_on = p_off.replace(cogging_on=True)
    off = W.WireBonder(p_off, fidelity="realistic")
    on = W.WireBonder(p_on, fidelity="realistic")
    u = np.zeros((1, 3))
    dz = on.simulate_open_loop(u)[1, 2] - off.simulate_open_loop(u)[1, 2]
    p = p_on
    z0 = off.equilibrium_z()
    g0 = -z0 / p.l
    tau = p.a * p.cogging_z * math.sin(2 * math.pi * z0 / p.cogging_pitch + p.cogging_phase)
    inertia = p.i3xx + p.m3 * (p.b32y**2 + p.b32z**2)
    my = p.m2 + p.m3
    hc = p.m3 * (p.b32y * math.sin(g0) + p.b32z * math.cos(g0))
    gdd = my * tau / (my * inertia - hc**2)
    want = -p.l * 0.5 * gdd / p.fs**2
    assert abs(want) > 1e-9
    assert dz == pytest.approx(want, rel=2e-3)


def test_the_bad_pitch_and_amplitude_are_errors_naming_the_field() -> None:
    with pytest.raises(ValueError, match="cogging_pitch"):
        W.AB383_LIKE.replace(cogging_pitch=0.0)
    with pytest.raises(ValueError, match="cogging_z"):
        W.AB383_LIKE.replace(cogging_z=-1.0)


# -- the periodic candidates ------------------------------------------------------------

N, FS, PITCH = 600, 1e4, 2.5e-3


def _ref(d: float, T: float) -> R.Reference:
    return R.point_to_point([d], [T], [0.005], N, FS, initial=[1e-3], names=["x"])


def test_library_offers_the_sine_and_cosine_of_each_pitch_on_every_row() -> None:
    lib = milc.candidate_library(["x", "y"], powers=(1,), snap=False, cross=False,
                                 acc_pos=False, periodic={"y": PITCH})  # fmt: skip
    waves = [nm for nm in lib.names if "pi" in nm]
    assert waves == [f"{r}:{f}(2*pi*pos_y/0.0025)" for r in ("x", "y") for f in ("sin", "cos")]
    r = R.point_to_point([1e-3, 4e-3], [0.01, 0.01], [0.0, 0.0], 150, FS, names=["x", "y"])
    got = lib.evaluate(r).select(["y:sin(2*pi*pos_y/0.0025)", "y:cos(2*pi*pos_y/0.0025)"])
    want = np.stack([np.sin(2 * np.pi * r.pos[:, 1] / PITCH),
                     np.cos(2 * np.pi * r.pos[:, 1] / PITCH)], axis=-1)  # fmt: skip
    np.testing.assert_allclose(got.columns[:, 1, :], want, rtol=1e-12, atol=1e-15)
    assert not got.columns[:, 0, :].any()
    assert (
        milc.candidate_library(["x"]).ntheta + 2
        == milc.candidate_library(["x"], periodic={"x": 1e-3}).ntheta
    )


@pytest.mark.parametrize(
    ("periodic", "err", "match"),
    [
        ([("x", 1e-3)], TypeError, "periodic: expected a mapping"),
        ({"q": 1e-3}, ValueError, r"periodic: unknown channel 'q'"),
        ({"x": 0.0}, ValueError, r"periodic\['x'\]: expected a positive number"),
        ({"x": math.inf}, ValueError, r"periodic\['x'\]: expected a finite number"),
        ({"x": "1e-3"}, TypeError, r"periodic\['x'\]"),
    ],
)
def test_library_rejects_bad_pitches(periodic: object, err: type, match: str) -> None:
    with pytest.raises(err, match=match):
        milc.candidate_library(["x"], periodic=periodic)  # type: ignore[arg-type]


def test_selector_finds_a_periodic_force_of_unknown_phase_noise_free() -> None:
    """A mass plus a force a·sin(2π·x/p + φ): the selector keeps the mass and the periodic
    pair (a·cos φ, a·sin φ), and nothing else."""
    k = np.arange(1, 40)
    J = milc.BlockToeplitz((0.6**k)[None, None, :], N)
    lib = milc.candidate_library(["x"], periodic={"x": PITCH})
    a, phi = 0.4, 0.9
    true = {"x:acc_x": 2.0, "x:sin(2*pi*pos_x/0.0025)": a * math.cos(phi),
            "x:cos(2*pi*pos_x/0.0025)": a * math.sin(phi)}  # fmt: skip

    def trial(r: R.Reference) -> tuple[R.Reference, np.ndarray, np.ndarray]:
        x = r.pos[:, 0]
        f = 2.0 * r.acc[:, 0] + a * np.sin(2 * np.pi * x / PITCH + phi)  # written out
        return r, np.zeros((N, 1)), J.apply(f[:, None])

    train = [trial(_ref(0.01, 0.02)), trial(_ref(-0.007, 0.025))]
    sel = milc.select_basis(J, lib, train, [trial(_ref(0.012, 0.03))], patience=3)
    assert set(sel.names) == set(true)
    got = dict(zip(sel.theta.names, sel.theta.values, strict=True))
    for nm, v in true.items():
        assert got[nm] == pytest.approx(v, rel=1e-6)
