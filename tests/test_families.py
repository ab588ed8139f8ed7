"""The machine family: generated stages are the physics their docstring states, checked
against python-control (the closed loop's impulse response, the continuous controller under
the bilinear transform) and against the continuous model's frequency response."""

from __future__ import annotations

import control
import numpy as np
import pytest

import milc
from milc import families


def member_cases() -> list[families.Stage]:
    return [families.planar_stage(), *families.family(4, seed=11)]


@pytest.mark.parametrize("stage", member_cases(), ids=repr)
def test_process_sensitivity_is_python_controls_closed_loop(stage):
    G, C = stage.plant_model(), stage.controller()
    Gc = control.ss(G.A, G.B, G.C, G.D, G.dt)
    Cc = control.ss(C.A, C.B, C.C, C.D, C.dt)
    J0 = control.feedback(Gc, Cc)  # (I + G C)⁻¹ G: f at the plant input → y
    n = 400
    want = control.impulse_response(J0, T=np.arange(n) * G.dt).outputs * G.dt
    got = stage.process_sensitivity(n).markov
    assert got.shape == (stage.ny, stage.nu, n)
    scale = np.abs(want).max(axis=2, keepdims=True)
    assert np.abs(got - want).max() <= 1e-9 * scale.max()


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_the_measurement_delay_is_whole_samples(delay):
    J = families.planar_stage(delay=delay).process_sensitivity(50)
    h = np.abs(J.markov).max(axis=(0, 1))
    assert np.all(h[: delay + 1] == 0.0) and h[delay + 1] > 0


def test_the_controller_is_the_bilinear_transform_of_the_stated_pid_lead_and_notch():
    st = families.planar_stage()
    Cd = st.controller()
    Cc = control.ss(Cd.A, Cd.B, Cd.C, Cd.D, Cd.dt)
    f = np.array([1.0, 10.0, 25.0, 180.0, 900.0])
    z = np.exp(2j * np.pi * f / st.fs)
    s = 2 * st.fs * (z - 1) / (z + 1)
    for i, ax in enumerate(st.axes):
        num, den = st.controller_tf(i)
        want = np.polyval(num, s) / np.polyval(den, s)
        got = np.array([Cc(zz)[i, i] for zz in z])
        np.testing.assert_allclose(got, want, rtol=1e-10)
        # the loop gain crosses 1 near the stated crossover on the rigid mass
        wc = 2 * np.pi * st.crossover[i]
        assert (
            0.5 < abs(np.polyval(num, 1j * wc) / np.polyval(den, 1j * wc)) / (ax.mass * wc**2) < 2
        )
        # the notch sits at the mode: the controller's gain dips there
        dip = abs(Cc(np.exp(2j * np.pi * 180.0 / st.fs))[i, i])
        near = abs(Cc(np.exp(2j * np.pi * 120.0 / st.fs))[i, i])
        assert dip < 0.2 * near
    assert np.all(Cc.D.diagonal() != 0)


def test_the_plant_is_the_continuous_model_sampled_with_a_zero_order_hold():
    st = families.planar_stage(delay=0)
    A, B, C, D = st.continuous_model()
    G = st.plant_model()
    Gd = control.c2d(control.ss(A, B, C, D), 1 / st.fs, "zoh")
    for f in (3.0, 50.0, 180.0, 700.0):
        z = np.exp(2j * np.pi * f / st.fs)
        want = Gd(z)
        got = G.C @ np.linalg.solve(z * np.eye(G.A.shape[0]) - G.A, G.B)
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12 * np.abs(want).max())


def test_units_and_the_modes_physics():
    st = families.planar_stage(delay=0, coupling=np.eye(3))
    assert st.input_units == ("N", "N", "N·m") and st.output_units == ("m", "m", "rad")
    A, B, C, _ = st.continuous_model()
    H = control.ss(A, B, C, 0)
    # well above the mode, axis i's compliance is the rigid one times (1 + |α_i|)
    w = 2 * np.pi * 2000.0
    for i, ax in enumerate(st.axes):
        alpha = abs(st.modes[0].participation[i])
        g = abs(H(1j * w)[i, i]) * ax.mass * w**2
        assert g == pytest.approx(1 + alpha, rel=0.03)
    # the off-axis lever: a force on x twists rz by the lever arm (1.6e-4 m) at low frequency
    A, B, C, _ = families.planar_stage(delay=0).continuous_model()
    Hl = control.ss(A, B, C, 0)(2j * np.pi * 1.0)
    assert abs(Hl[2, 0] / Hl[2, 2]) == pytest.approx(1.6e-4, rel=0.05)


def test_draws_are_reproducible_and_stable_and_cover_the_ranges():
    fam = families.family(40, seed=3)
    assert fam[:5] == families.family(5, seed=3)
    assert len({repr(s) for s in fam}) == 40
    assert all(s.closed_loop_radius() < 1 for s in fam)
    axes = {s.nu for s in fam}
    delays = {s.delay for s in fam}
    assert axes == {2, 3, 4} and delays == {0, 1, 2}
    assert any("rad" in s.output_units for s in fam) and any(
        "rad" not in s.output_units for s in fam
    )
    lo, hi = families.RANGES["mode_freq"]
    assert all(lo <= m.freq <= hi for s in fam for m in s.modes)


def test_a_member_is_a_plant_that_tracks_and_learns():
    st = families.draw(5, axes=2, delay=1)
    plant = st.plant(seed=1)
    assert isinstance(plant, milc.Plant)
    r = st.reference(1500)
    trial = plant.run(r)
    assert trial.e.shape == (1500, 2) and np.all(np.isfinite(trial.e))
    # the move is tracked: the error is a small fraction of the stroke
    strokes = np.array([a.stroke for a in st.axes])
    assert np.all(np.abs(trial.e).max(axis=0) < 0.2 * strokes)
    # and ILC with the exact J reduces it (norm-optimal, linear loop: no friction)
    lin = st.plant(friction=False)
    J = st.process_sensitivity(1500)
    we = 1 / np.abs(trial.e).max(axis=0) ** 2
    ilc = milc.NormOptimalILC(J, We=we, Wf=1e-8 * we.mean() * 1e-6)
    f = np.zeros((1500, 2))
    e0 = lin.run(r, f).e
    e = e0
    for _ in range(3):
        f = ilc.update(f, e)
        e = lin.run(r, f).e
    assert np.all(np.abs(e).max(axis=0) < 0.1 * np.abs(e0).max(axis=0))


@pytest.mark.parametrize(
    ("kw", "err", "match"),
    [
        ({"axes": 1}, ValueError, "axes"),
        ({"axes": 5}, ValueError, "axes"),
        ({"delay": -1}, ValueError, "delay"),
        ({"axes": True}, TypeError, "axes"),
        ({"rotary": 1}, TypeError, "rotary"),
        ({"notch": "yes"}, TypeError, "notch"),
    ],
)
def test_bad_draws_are_clear_errors(kw, err, match):
    with pytest.raises(err, match=match):
        families.draw(0, **kw)


def test_bad_stages_are_clear_errors():
    ax = families.Axis("x", False, 1.0)
    with pytest.raises(ValueError, match="mass"):
        families.Axis("x", False, -1.0)
    with pytest.raises(ValueError, match="distinct"):
        families.Stage((ax, ax))
    with pytest.raises(ValueError, match="participations"):
        families.Stage((ax,), (families.Mode(100.0, 0.01, (0.1, 0.2)),))
    with pytest.raises(ValueError, match="damping"):
        families.Mode(100.0, 1.5, (0.1,))
    with pytest.raises(ValueError, match="coupling"):
        families.Stage((ax,), coupling=np.ones((2, 2)))
    with pytest.raises(ValueError, match="bandwidth"):
        families.Stage((ax,), bandwidth=2000.0)
    with pytest.raises(ValueError, match="start, duration"):
        families.planar_stage().reference(100, start=0.8, duration=0.5)
