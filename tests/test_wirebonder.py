"""The virtual wire bonder (milc.wirebonder): (A.1) against SciPy, inverse-dynamics
feedforward, the process sensitivity J0 against the plant's own pulse response, errors,
determinism."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

import milc
import milc.wirebonder as wbm
from milc.wirebonder import AB383_LIKE, Params, WireBonder

P = AB383_LIKE


# -- (A.1), written here independently of the Rust code ----------------------------------
def a1_forward(p: Params, q, v, force):
    """Accelerations of (A.1) for generalised forces [Fx, Fy, a·Fz]."""
    gam, vg = q[2], v[2]
    s, c = np.sin(gam), np.cos(gam)
    inertia = p.i3xx + p.m3 * (p.b32y**2 + p.b32z**2)
    h = p.m3 * (p.b32y * s + p.b32z * c)
    mass = np.array([[p.m1 + p.m2 + p.m3, 0, 0], [0, p.m2 + p.m3, h], [0, h, inertia]])
    rhs = np.array(
        [
            force[0],
            force[1] - p.m3 * vg**2 * (p.b32y * c - p.b32z * s),
            force[2] + p.m3 * p.g * (p.b32y * c - p.b32z * s) - p.k_gamma * gam,
        ]
    )
    return np.linalg.solve(mass, rhs)


def a1_inverse(p: Params, q, v, acc):
    """Generalised forces [Fx, Fy, a·Fz] of (A.1) along (x, y, γ), vectorised over time."""
    gam, vg, ag = q[..., 2], v[..., 2], acc[..., 2]
    s, c = np.sin(gam), np.cos(gam)
    inertia = p.i3xx + p.m3 * (p.b32y**2 + p.b32z**2)
    fx = (p.m1 + p.m2 + p.m3) * acc[..., 0]
    fy = (
        (p.m2 + p.m3) * acc[..., 1]
        + p.m3 * p.b32y * (ag * s + vg**2 * c)
        + p.m3 * p.b32z * (ag * c - vg**2 * s)
    )
    tz = (
        inertia * ag
        + p.m3 * p.b32y * (acc[..., 1] * s - p.g * c)
        + p.m3 * p.b32z * (acc[..., 1] * c + p.g * s)
        + p.k_gamma * gam
    )
    return np.stack([fx, fy, tz], axis=-1)


def septic(t, t0, dur, dist):
    """A 7th-order rest-to-rest polynomial move: position, velocity, acceleration."""
    tau = np.clip((t - t0) / dur, 0.0, 1.0)
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    ds = (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6) / dur
    dds = (420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5) / dur**2
    return dist * s, dist * ds, dist * dds


def move(wb: WireBonder, t):
    """A smooth 3-axis move: X 3 mm in 25 ms, Y −2 mm in 20 ms, Z 2 mm in 10 ms."""
    z0 = wb.equilibrium_z()
    x = septic(t, 0.010, 0.025, 3e-3)
    y = septic(t, 0.012, 0.020, -2e-3)
    z = septic(t, 0.015, 0.010, 2e-3)
    pos = np.stack([x[0], y[0], z0 + z[0]], axis=1)
    vel = np.stack([x[1], y[1], z[1]], axis=1)
    acc = np.stack([x[2], y[2], z[2]], axis=1)
    return pos, vel, acc


def inverse_dynamics_ff(wb: WireBonder, t):
    """(A.1) forces along the reference, in (x, y, γ) with γ = −z/l."""
    p = wb.params
    pos, vel, acc = move(wb, t)
    to_q = np.array([1.0, 1.0, -1.0 / p.l])
    return a1_inverse(p, pos * to_q, vel * to_q, acc * to_q)


def hold(wb: WireBonder, n: int, pos=None):
    pos = [0.0, 0.0, wb.equilibrium_z()] if pos is None else pos
    return np.tile(np.asarray(pos, dtype=float), (n, 1))


def quiet(**changes):
    return P.replace(noise_on=False, quantization_on=False, **changes)


# -- parameters -------------------------------------------------------------------------
def test_params_come_from_the_plant_table():
    fields = Params.fields()
    assert [f[0] for f in fields] == list(AB383_LIKE.as_dict())
    assert {f[0]: f[2] for f in fields} == AB383_LIKE.as_dict()
    for name, kind, default, doc in fields:
        assert {"float": float, "int": int, "bool": bool}[kind] is type(default), name
        assert type(getattr(AB383_LIKE, name)) is type(default)
        assert doc and getattr(Params, name).__doc__.strip() == doc, name
    assert Params() == AB383_LIKE and hash(Params()) == hash(AB383_LIKE)
    assert Params(m1=2.0) != AB383_LIKE and repr(Params(m1=2.0)) == "Params(m1=2.0)"
    with pytest.raises(AttributeError):
        AB383_LIKE.m1 = 3.0  # type: ignore[misc]


def test_replace_and_validation_name_the_parameter():
    p = P.replace(m1=2.0, noise_on=False, substeps=4)
    assert (p.m1, p.noise_on, p.substeps, P.m1) == (2.0, False, 4, 1.2)
    with pytest.raises(ValueError, match="parameter mass1: unknown parameter"):
        P.replace(mass1=2.0)
    with pytest.raises(ValueError, match="bw_z"):
        P.replace(bw_z=-1.0)
    with pytest.raises(ValueError, match="noise_on"):
        P.replace(noise_on=1.0)
    with pytest.raises(ValueError, match="m2"):
        P.replace(m2=float("nan"))


def test_toml_round_trip_and_overrides(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(P.replace(m3=0.3, delay_on=False).to_toml())
    assert Params.from_toml(f) == P.replace(m3=0.3, delay_on=False)
    f.write_text("bw_x = 120.0\nflexible_on = false\n")
    q = Params.from_toml(f)
    assert (q.bw_x, q.flexible_on, q.bw_y) == (120.0, False, P.bw_y)
    f.write_text("bandwidth_x = 120.0\n")
    with pytest.raises(ValueError, match="bandwidth_x"):
        Params.from_toml(f)


def test_submodule_and_constructor_checks():
    assert milc.wirebonder is wbm
    wb = WireBonder()
    assert wb.fs == 10_000.0 and wb.params is AB383_LIKE and wb.delay == 0.0
    assert WireBonder(fidelity="realistic").delay == pytest.approx(0.7)
    with pytest.raises(ValueError, match="fidelity"):
        WireBonder(fidelity="flexible")
    with pytest.raises(ValueError, match="input"):
        WireBonder(input="voltage")
    with pytest.raises(TypeError, match="params"):
        WireBonder(params={"m1": 1.0})  # type: ignore[arg-type]


def test_equilibrium_z_balances_spring_and_gravity():
    p = P
    for fid in ("rigid", "realistic"):
        wb = WireBonder(fidelity=fid)
        g = -wb.equilibrium_z() / p.l
        k = p.k_gamma * g
        if fid == "realistic":
            k += p.k_gamma0 + p.k_gamma2 * g**2 + p.k_gamma3 * g**3
        assert k == pytest.approx(p.m3 * p.g * (p.b32y * np.cos(g) - p.b32z * np.sin(g)), 1e-12)
    # rigid trial at rest stays at rest exactly
    wb = WireBonder()
    tr = wb.run(hold(wb, 500, [1e-3, 2e-3, wb.equilibrium_z()]))
    assert np.abs(tr.e).max() < 1e-15


@pytest.mark.parametrize("fidelity", ["rigid", "realistic"])
def test_a_reference_elsewhere_starts_from_the_loops_steady_state(fidelity):
    # Z away from equilibrium and a constant f(0) != 0: the integrators hold the plant there.
    wb = WireBonder(quiet(), fidelity=fidelity)
    r = hold(wb, 3000, [2e-3, -1e-3, wb.equilibrium_z() + 1.5e-3])
    f = np.tile([0.5, -0.3, 0.01], (3000, 1))
    tr = wb.run(r, f)
    assert np.abs(tr.e).max() < 1e-12
    assert abs(tr.u[0, 2]) > 1e-3  # the Z input holds the rocker against spring and gravity


# -- (A.1) against SciPy ----------------------------------------------------------------
def test_open_loop_rigid_matches_solve_ivp():
    wb = WireBonder()
    p, fs, n = wb.params, wb.fs, 600
    t = np.arange(n) / fs
    g0 = -wb.equilibrium_z() / p.l
    tau_hold = p.k_gamma * g0 - p.m3 * p.g * (p.b32y * np.cos(g0) - p.b32z * np.sin(g0))
    u = np.stack(
        [
            40.0 * np.sin(2 * np.pi * 15 * t),
            30.0 * np.sin(2 * np.pi * 20 * t + 0.3),
            tau_hold + 0.4 * np.sin(2 * np.pi * 30 * t),
        ],
        axis=1,
    )
    y = wb.simulate_open_loop(u)
    assert y.shape == (n + 1, 3)

    def f(_t, s, uk):
        return np.concatenate([s[3:], a1_forward(p, s[:3], s[3:], uk)])

    s = np.array([0.0, 0.0, g0, 0.0, 0.0, 0.0])
    ref = [s[:3] * [1, 1, -p.l]]
    for k in range(n):  # ZOH: integrate each hold interval separately
        sol = solve_ivp(
            f, (k / fs, (k + 1) / fs), s, args=(u[k],), method="DOP853", rtol=1e-13, atol=1e-16
        )
        s = sol.y[:, -1]
        ref.append(s[:3] * [1, 1, -p.l])
    ref = np.array(ref)
    span = np.abs(ref - ref[0]).max(axis=0)
    rel = np.abs(y - ref).max(axis=0) / span
    assert np.all(span > 1e-4)
    assert np.all(rel <= 1e-8), rel


# -- inverse-dynamics feedforward -------------------------------------------------------
def test_inverse_dynamics_feedforward_cuts_the_error_100x():
    wb = WireBonder(fidelity="rigid")
    n = 700
    t = np.arange(n) / wb.fs
    r, _, acc = move(wb, t)
    # peak accelerations: 20–40 m/s² in X and Y, 100–500 m/s² at the Z tip
    amax = np.abs(acc).max(axis=0)
    assert 20 <= amax[0] <= 40 and 20 <= amax[1] <= 40 and 100 <= amax[2] <= 500
    # forces of (A.1) at the middle of each hold interval (the ZOH's half-sample lag)
    f = inverse_dynamics_ff(wb, t + 0.5 / wb.fs)
    fb = wb.run(r)
    ff = wb.run(r, f)
    e_fb, e_ff = np.abs(fb.e).max(axis=0), np.abs(ff.e).max(axis=0)
    assert np.all(e_fb > 1e-6)
    assert np.all(e_fb / e_ff >= 100), e_fb / e_ff
    # the same through current mode (V.2): currents f/K give the same trial
    k = np.array([P.kx, P.ky, P.a * P.kz])
    cur = WireBonder(input="current").run(r, f / k)
    np.testing.assert_allclose(cur.y, ff.y, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cur.u * k, ff.u, rtol=1e-9, atol=1e-9)


# -- process sensitivity ----------------------------------------------------------------
@pytest.mark.parametrize("fidelity", ["rigid", "realistic"])
def test_process_sensitivity_matches_the_plants_pulse_response(fidelity):
    wb = WireBonder(quiet(), fidelity=fidelity)
    n, k0 = 800, 10
    pos = [1e-3, -1e-3, wb.equilibrium_z() + 5e-4]
    # small pulses on a stage at rest: Coulomb friction acts with its slope at v = 0
    J = wb.process_sensitivity(n, position=pos, coulomb="rest")
    assert isinstance(J, milc.BlockToeplitz) and J.markov.shape == (3, 3, n)
    assert np.all(J.markov[:, :, 0] == 0)
    r = hold(wb, n + k0, pos)
    base = wb.run(r).y
    for j, eps in enumerate([1e-3, 1e-3, 2e-5]):
        f = np.zeros((n + k0, 3))
        f[k0, j] = eps
        d = (wb.run(r, f).y - base)[k0:] / eps
        h = J.markov[:, j, :].T
        scale = np.abs(J.markov[j, j]).max()
        err = np.abs(d - h).max(axis=0) / scale
        # rigid: linearisation error only (~2e-8); realistic: plus RK4 vs the exact ZOH
        # discretisation of the 650–950 Hz modes and the once-per-step ripple (~4e-5)
        assert np.all(err <= (1e-6 if fidelity == "rigid" else 2e-4)), (j, err)
    # couplings are present: Y–Z through the rocker (A.1), all blocks in realistic
    assert np.abs(J.markov[1, 2]).max() > 1e-3 * np.abs(J.markov[1, 1]).max()
    if fidelity == "realistic":
        assert np.abs(J.markov[0, 1]).max() > 0


def test_process_sensitivity_predicts_a_feedforward_change():
    # Rigid along a move (J0 is linearised at rest; in the realistic model friction makes the
    # loop along a move differ from the loop at rest, as on a real machine).
    wb = WireBonder(fidelity="rigid")
    n = 600
    t = np.arange(n) / wb.fs
    f = inverse_dynamics_ff(wb, t)
    r = move(wb, t)[0]
    df = 0.02 * np.stack([np.sin(2 * np.pi * 40 * t)] * 3, axis=1) * [1, 1, 0.01]
    df[0] = 0
    J = wb.process_sensitivity(n)
    e0, e1 = wb.run(r, f).e, wb.run(r, f + df).e
    pred = -J.apply(df)  # e_{j+1} − e_j = −J0·Δf (II.1)
    assert np.abs((e1 - e0) - pred).max() <= 0.03 * np.abs(pred).max()


def test_sliding_process_sensitivity_predicts_a_change_on_a_scanning_stage():
    # X and Y scan at 50 and 40 mm/s (>= 20 coulomb_v): Coulomb friction is a constant force
    # and drops out of J0 ("sliding", the default); the linearisation at rest adds its slope
    # fc/v_c (~200 N·s/m) as damping and mispredicts. Measured: sliding 0.1 % / 0.9 %,
    # rest 6 % / 19 % of the predicted peak on X / Y (Z, at rest, is not compared).
    wb = WireBonder(quiet(), fidelity="realistic")
    n, k0 = 1500, 3000
    t = np.arange(k0 + n) / wb.fs
    r = np.stack([0.05 * t, -0.04 * t, np.full_like(t, wb.equilibrium_z())], axis=1)
    df = np.zeros((k0 + n, 3))
    tt = t[:n]
    df[k0:, 0] = 0.05 * np.sin(2 * np.pi * 40 * tt) * np.hanning(n)
    df[k0:, 1] = 0.05 * np.sin(2 * np.pi * 70 * tt + 1) * np.hanning(n)
    de = (wb.run(r, df).e - wb.run(r).e)[k0:, :2]

    def rel_err(coulomb):
        pred = -wb.process_sensitivity(n, coulomb=coulomb).apply(df[k0:])[:, :2]
        return np.abs(de - pred).max(axis=0) / np.abs(pred).max(axis=0)

    sliding, rest = rel_err("sliding"), rel_err("rest")
    assert np.all(sliding <= 0.02), sliding
    assert np.all(rest >= 0.04), rest
    with pytest.raises(ValueError, match=r'coulomb: expected one of \["sliding", "rest"\]'):
        wb.process_sensitivity(10, coulomb="moving")
    with pytest.raises(ValueError, match=r'coulomb: expected one of \["sliding", "rest"\]'):
        wb.spectral_radius(coulomb="Rest")


# -- errors -----------------------------------------------------------------------------
def test_bad_input_raises_clear_errors():
    wb = WireBonder()
    r = hold(wb, 100)
    with pytest.raises(ValueError, match=r"reference: expected shape \(100, 3\), got \(100, 2\)"):
        wb.run(r[:, :2])
    with pytest.raises(
        ValueError, match=r"got \(3, 100\) \(time runs along axis 0: did you mean x.T\?\)"
    ):
        wb.run(r.T)
    with pytest.raises(ValueError, match=r"f: expected shape \(100, 3\)"):
        wb.run(r, np.zeros((99, 3)))
    bad = r.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="reference is not finite at channel 1, sample 7"):
        wb.run(bad)
    f = np.zeros((100, 3))
    f[3, 2] = np.inf
    with pytest.raises(ValueError, match="f is not finite at channel 2, sample 3"):
        wb.run(r, f)
    with pytest.raises(ValueError, match="position"):
        wb.process_sensitivity(10, position=[0, 0])
    with pytest.raises(ValueError, match="n"):
        wb.process_sensitivity(0)
    with pytest.raises(ValueError, match="x0"):
        wb.simulate_open_loop(np.zeros((5, 3)), x0=np.zeros(5))


def test_unstable_gains_are_rejected_naming_the_axis():
    with pytest.raises(milc.SimulationError, match="the closed loop is unstable.*axis Z"):
        WireBonder(P.replace(bw_z=700.0, lp_ratio=3.0), fidelity="realistic")
    with pytest.raises(RuntimeError, match="unstable.*axis X"):
        WireBonder(P.replace(bw_x=700.0, lead_ratio=1.0, lp_ratio=3.0), fidelity="realistic")


def test_divergence_names_axis_and_sample():
    wb = WireBonder()
    r = hold(wb, 400)
    f = np.zeros((400, 3))
    f[50:, 0] = 1e6  # saturates at fx_max: a constant push
    with pytest.raises(milc.SimulationError, match=r"diverged on axis X at sample \d+"):
        wb.run(r, f)


# -- determinism, pickling --------------------------------------------------------------
def test_same_seed_same_result_and_pickle():
    n = 300
    a = WireBonder(fidelity="realistic", seed=5)
    b = WireBonder(fidelity="realistic", seed=5)
    r = hold(a, n)
    t0a, t0b = a.run(r), b.run(r)
    np.testing.assert_array_equal(t0a.y, t0b.y)
    assert t0a.trial == 0
    t1 = a.run(r)  # the next trial draws fresh noise
    assert t1.trial == 1 and not np.array_equal(t1.y, t0a.y)
    np.testing.assert_array_equal(a.run(r, trial=0).y, t0a.y)
    c = WireBonder(fidelity="realistic", seed=6)
    assert not np.array_equal(c.run(r).y, t0a.y)
    a2 = pickle.loads(pickle.dumps(a))
    assert a2.params == a.params and a2.fidelity == "realistic" and a2.seed == 5
    np.testing.assert_array_equal(a2.run(r).y, a.run(r).y)


def test_reference_object_with_pos_and_trial_fields():
    wb = WireBonder()
    n = 50

    class Ref:
        pos = hold(wb, n)

    tr = wb.run(Ref())
    assert tr.y.shape == tr.e.shape == tr.u.shape == tr.f.shape == (n, 3)
    np.testing.assert_allclose(tr.e, tr.r - tr.y)
    assert tr.t[1] == pytest.approx(1e-4)


@settings(max_examples=15, deadline=None)
@given(
    k0=st.integers(1, 200),
    channel=st.integers(0, 2),
    amp=st.floats(0.2, 1.0),
    sign=st.sampled_from([-1.0, 1.0]),
)
def test_superposition_of_small_pulses_follows_j0(k0, channel, amp, sign):
    # Rigid loop at rest: the response to any small pulse is J0 times the pulse (II.1).
    wb = WireBonder()
    n = 300
    J = _j0_rigid(wb, n)
    r = hold(wb, n)
    f = np.zeros((n, 3))
    f[k0, channel] = sign * amp * [1e-3, 1e-3, 2e-5][channel]
    dy = wb.run(r, f).y - wb.run(r).y
    pred = J.apply(f)
    assert np.abs(dy - pred).max() <= 1e-6 * np.abs(pred).max()


_J0_CACHE: dict[int, milc.BlockToeplitz] = {}


def _j0_rigid(wb: WireBonder, n: int) -> milc.BlockToeplitz:
    if n not in _J0_CACHE:
        _J0_CACHE[n] = wb.process_sensitivity(n)
    return _J0_CACHE[n]
