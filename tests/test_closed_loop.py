"""ClosedLoop against the loop's per-sample equations (tests/dense.py): SISO and MIMO, with and
without noise, delay states and force laws, generated family members, the gantry example's
loop; and what it rejects."""

from __future__ import annotations

import dataclasses
import pickle
import sys
from pathlib import Path

import control
import numpy as np
import pytest
from test_plants import FS
from test_plants import models as siso_models

import milc
from dense import closed_loop
from milc import families
from milc._operators import state_space
from milc.plants import ClosedLoop
from milc.reference import Reference

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import gantry  # noqa: E402


def reference_loop(g, c, force, ref, f, noise_std, seed):
    """(y, u) of the dense reference for the first trial of a ClosedLoop of the models
    g = (A, B, C, D, dt) and c."""
    Ag, Bg, Cg, _, dt = g
    Ac, Bc, Cc, Dc, _ = c
    n, ny = ref.pos.shape
    std = np.broadcast_to(np.asarray(noise_std, dtype=float), (ny,))
    # the noise of trial 0: NumPy's generator seeded with [seed, 0]
    noise = np.random.default_rng([seed, 0]).standard_normal((n, ny)) * std if std.any() else None
    ff = np.zeros((n, Bg.shape[1])) if f is None else f
    ts = 1.0 / (1.0 / float(dt))
    return closed_loop((Ag, Bg, Cg), (Ac, Bc, Cc, Dc), ref.pos, ff, ts, noise, force, ref.t0)


def assert_same_loop(G, C, ref, *, force=None, f=None, noise_std=0.0, seed=0):
    plant = ClosedLoop(G, C, force=force, noise_std=noise_std, seed=seed)
    trial = plant.run(ref, f)
    y, u = reference_loop(state_space(G), state_space(C), force, ref, f, noise_std, seed)
    # y to 1e-12 of its peak; u, a sum of controller terms larger than itself, to 1e-12 of its
    # peak in a linear loop and to 1e-11 with a force law (a smoothed Coulomb friction turns
    # rounding of y into force with the gain fc/(v_c Ts))
    np.testing.assert_allclose(trial.y, y, rtol=0, atol=1e-12 * np.abs(y).max())
    tol = 1e-12 if force is None else 1e-11
    np.testing.assert_allclose(trial.u, u, rtol=0, atol=tol * np.abs(u).max())
    np.testing.assert_array_equal(trial.e, ref.pos - trial.y)
    return trial


@pytest.mark.parametrize("noise_std", [0.0, 1e-7])
@pytest.mark.parametrize("friction", [False, True])
def test_siso_loop_is_its_equations(noise_std, friction):
    G, C = siso_models()
    n = 600
    ref = milc.reference.point_to_point(0.01, 0.2, 0.05, n, FS)
    f = np.sin(np.arange(n) / 17.0)[:, None] * 0.1
    force = (lambda t, y, v: -0.05 * np.tanh(v / 1e-3)) if friction else None
    assert_same_loop(G, C, ref, force=force, f=f, noise_std=noise_std, seed=4)


@pytest.mark.parametrize("friction", [False, True])
def test_the_gantry_loop_is_its_equations(friction):
    G, C = gantry.models()
    ref = gantry.setpoint(1500, [0.05, 0.03], [0.15, 0.12], [0.05, 0.08])
    force = gantry.coulomb if friction else None
    trial = assert_same_loop(G, C, ref, force=force, noise_std=[2e-8, 2e-8], seed=1)
    # the example's plant is this loop
    np.testing.assert_array_equal(gantry.gantry(friction).run(ref).y, trial.y)


@pytest.mark.parametrize(
    "stage",
    [*families.family(3, seed=3), families.draw(1, delay=2)],
    ids=lambda s: f"{s.nu}axes-delay{s.delay}",
)
def test_family_members_are_their_equations(stage):
    # measurement delays of 0, 1 and 2 samples: the delay states of the plant model
    ref = stage.reference(800)
    G, C = stage.plant_model(), stage.controller()
    for force in (None, stage.friction):
        assert_same_loop(G, C, ref, force=force, noise_std=1e-7, seed=2)
    # the member's own plant: the same loop, its J0 the pulse response of the linear loop
    lin = stage.plant(friction=False)
    f = np.zeros((ref.n, stage.nu))
    f[10, 0] = 1.0
    y = lin.run(Reference.constant(np.zeros(stage.ny), ref.n, stage.fs), f).y
    h = stage.process_sensitivity(ref.n).markov
    np.testing.assert_allclose(y[10:], h[:, 0, : ref.n - 10].T, rtol=0, atol=1e-12 * abs(h).max())


def test_the_two_mass_axis_with_coulomb_friction_is_its_equations():
    axis = milc.plants.two_mass_axis(coulomb=2.0, noise_std=1e-8, seed=3)
    ref = milc.reference.point_to_point(0.01, 0.05, 0.02, 400, axis.fs)
    trial = axis.run(ref)
    assert axis._force is not None
    y, _ = reference_loop(*axis._models, axis._force, ref, None, 1e-8, 3)
    np.testing.assert_allclose(trial.y, y, rtol=0, atol=1e-12 * np.abs(y).max())


def test_the_force_law_gets_the_time_and_the_measured_outputs():
    G, C = siso_models()
    calls = []

    def force(t, y, v):
        calls.append((t, y.copy(), v.copy()))
        return np.zeros(1)

    plant = ClosedLoop(G, C, force=force, noise_std=1e-6, seed=9)
    ref = Reference.from_samples(np.linspace(0, 1e-3, 30)[:, None], FS, t0=0.25)
    trial = plant.run(ref)
    assert len(calls) == 31  # once at the steady state, then at every sample
    assert calls[0][0] == 0.25 and not calls[0][2].any()
    for k, (t, y, v) in enumerate(calls[1:]):
        assert t == 0.25 + k / FS
        np.testing.assert_array_equal(y, trial.y[k])
        np.testing.assert_array_equal(v, (trial.y[k] - trial.y[k - 1]) / (1 / FS) if k else 0.0)


def test_trials_draw_successive_noise_streams_and_pickle():
    st = dataclasses.replace(families.draw(5, axes=2, delay=1), noise_std=1e-6)
    plant = st.plant(seed=7)
    ref = st.reference(300)
    first, second = plant.run(ref), plant.run(ref)
    assert not np.array_equal(first.y, second.y)
    clone = pickle.loads(pickle.dumps(plant))
    np.testing.assert_array_equal(clone.run(ref).y, plant.run(ref).y)  # both at trial 2
    np.testing.assert_array_equal(st.plant(seed=7).run(ref).y, first.y)


def test_bad_inputs_are_named_and_change_nothing():
    G, C = gantry.models()
    ref = gantry.setpoint(50, [0.05, 0.03], [0.15, 0.12], [0.05, 0.08])

    def plant(force=gantry.coulomb):
        return ClosedLoop(G, C, force=force, noise_std=1e-8, seed=5)

    def late(t, y, v):
        return np.zeros(2) if t < 5 / 4000 else np.zeros(3)

    bad_forces = [
        (ValueError, r"force: expected 2 finite values .* at t = 0.00125 s", late),
        (ValueError, "force: expected 2 finite", lambda t, y, v: [0.0, np.nan]),
        (ValueError, r"force: .* of shape \(1, 2\)", lambda t, y, v: [[0.0, 0.0]]),
        (ZeroDivisionError, "division", lambda t, y, v: 1 / 0),
    ]
    for exc, match, force in bad_forces:
        with pytest.raises(exc, match=match):
            plant(force).run(ref)
    p = plant()
    first = p.run(ref)
    bad_f = np.zeros((50, 2))
    bad_f[3, 1] = np.nan
    for f, match in [
        (np.zeros((2, 50)), r"f: expected shape \(50, 2\), got \(2, 50\) \(time runs along axis 0"),
        (bad_f, "f is not finite at channel 1, sample 3"),
    ]:
        with pytest.raises(ValueError, match=match):
            p.run(ref, f)
    # the failed runs used no noise stream: the next trial is trial 1
    fresh = plant()
    np.testing.assert_array_equal(fresh.run(ref).y, first.y)
    np.testing.assert_array_equal(p.run(ref).y, fresh.run(ref).y)


def test_divergence_names_the_sample():
    G, C = siso_models()
    plant = ClosedLoop(G, C)
    big = np.finfo(np.float64).max
    f = np.zeros((40, 1))
    f[20], f[21] = -big, big  # at 21 the controller's reaction pushes u beyond the range
    ref = Reference.constant([0.0], 40, FS)
    with pytest.raises(
        milc.SimulationError, match="the closed loop diverged at sample 21: input 0"
    ):
        plant.run(ref, f)
    short = Reference.constant([0.0], 21, FS)
    trial = plant.run(short, f[:21])  # the samples before are finite
    assert np.all(np.isfinite(trial.y)) and np.all(np.isfinite(trial.u))


def test_models_that_do_not_close_a_loop_are_named():
    G, C = siso_models()
    import scipy.signal as sig

    nan = sig.dlti(np.array([[np.nan]]), np.ones((1, 1)), np.ones((1, 1)), 0.0, dt=1 / FS)
    with pytest.raises(ValueError, match=r"G: A is not finite at \(0, 0\)"):
        ClosedLoop(nan, C)
    with pytest.raises(ValueError, match="C: sample time 0.002 differs from G's 0.001"):
        ClosedLoop(G, control.c2d(control.tf([1.0], [1.0, 1.0]), 2e-3))
    with pytest.raises(TypeError, match="force: expected a callable"):
        ClosedLoop(G, C, force=3.0)  # type: ignore[arg-type]
    with pytest.raises(
        ValueError, match=r"G, C: the closed loop is unstable \(spectral radius 1\.0"
    ):
        ClosedLoop(G, -C)


def test_markov_parameters_of_state_space_models():
    # h(0) = D, h(k) = C A^(k-1) B against python-control's impulse response
    rng = np.random.default_rng(0)
    A = rng.standard_normal((5, 5))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    sys_ = control.ss(A, rng.standard_normal((5, 2)), rng.standard_normal((3, 5)),
                      rng.standard_normal((3, 2)), 1e-3)  # fmt: skip
    h = milc.markov_parameters(sys_, 40)
    ref = control.impulse_response(sys_, np.arange(40) * 1e-3).outputs * 1e-3
    np.testing.assert_allclose(h, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
