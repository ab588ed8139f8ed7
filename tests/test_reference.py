"""milc.reference: analytic setpoints (poly7 and snap-limited 4th-order profiles)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import milc
from milc import reference as R
from milc import wirebonder as W

FS = 10_000.0


def poly7_direct(t, d, T, t0, x0=0.0):
    """r(t) = x0 + D (35u⁴ − 84u⁵ + 70u⁶ − 20u⁷), u = (t − t0)/T clipped to [0, 1]."""
    u = np.clip((t - t0) / T, 0.0, 1.0)
    return x0 + d * (35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7)


def test_point_to_point_shapes_and_values():
    r = R.point_to_point([0.01, -0.02, 0.003], [0.01, 0.02, 0.015], [0.001, 0.0, 0.005], 400, FS,
                         initial=[0.0, 0.1, -0.002])  # fmt: skip
    assert (r.n, r.channels, r.fs) == (400, 3, FS)
    for a in (r.pos, r.vel, r.acc, r.jerk, r.snap):
        assert a.shape == (400, 3)
        assert not a.flags.writeable
    t = np.arange(400) / FS
    for ch, (d, T, t0, x0) in enumerate(
        [(0.01, 0.01, 0.001, 0.0), (-0.02, 0.02, 0.0, 0.1), (0.003, 0.015, 0.005, -0.002)]
    ):
        np.testing.assert_allclose(r.pos[:, ch], poly7_direct(t, d, T, t0, x0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.final, [0.01, 0.08, 0.001])
    # peak velocity of the poly7 move: D/T * 35/16
    vpeak = np.max(np.abs(r.at(np.linspace(0, 0.04, 4001)).vel), axis=0)
    np.testing.assert_allclose(vpeak, np.array([1.0, 1.0, 0.2]) * 35 / 16, rtol=1e-6)


@pytest.mark.parametrize("profile", ["poly7", "snap"])
def test_rest_to_rest_boundary_conditions(profile):
    d, T, t0 = 0.004, 0.012, 0.002
    r = R.point_to_point(d, T, t0, 300, FS, initial=0.5, profile=profile)
    eps = 1e-12
    for t in (0.0, t0, t0 - eps, t0 + T, t0 + T + eps, 0.0299):
        ev = r.at(t)
        assert ev.pos[0, 0] == pytest.approx(0.5 + (d if t >= t0 + T else 0.0), abs=1e-12)
        for k, a in enumerate((ev.vel, ev.acc, ev.jerk)):
            scale = d / T ** (k + 1)
            assert abs(a[0, 0]) <= 1e-6 * scale, (t, k)


@pytest.mark.parametrize("profile", ["poly7", "snap"])
def test_derivatives_are_consistent(profile):
    # Integrate each derivative numerically (in the test only) and compare with the next lower
    # one. Midpoint rule on a grid that contains every breakpoint, so that it is O(h²) even
    # where the snap jumps.
    r = R.point_to_point([0.01, -0.003], [0.015, 0.03], [0.001, 0.0], 400, FS, profile=profile)
    h = 1e-7
    t = np.arange(400_001) * h
    d = r.derivatives(t)
    dm = r.derivatives(t[:-1] + h / 2)
    for k in range(4, 0, -1):
        integ = d[k - 1][0] + np.concatenate([np.zeros((1, 2)), np.cumsum(dm[k] * h, axis=0)])
        scale = np.max(np.abs(d[k - 1]), axis=0)
        err = np.max(np.abs(integ - d[k - 1]), axis=0) / scale
        assert np.all(err < 1e-7), (k, err)


def test_jerk_continuous_for_both_profiles_snap_piecewise_constant():
    r = R.point_to_point(0.01, 0.015, 0.0, 300, FS, profile="snap")
    t = np.linspace(0, 0.015, 150_001)
    ev = r.at(t)
    jmax = np.max(np.abs(ev.jerk))
    assert np.max(np.abs(np.diff(ev.jerk[:, 0]))) < 1e-3 * jmax
    snaps = np.unique(np.round(ev.snap[:, 0] / np.max(np.abs(ev.snap)), 9))
    assert set(snaps.tolist()) <= {-1.0, 0.0, 1.0}


CASES = [
    # distance, vmax, amax, jmax, smax  (each exercising another limiting bound)
    (0.05, 0.5, 50.0, 5e4, 5e7),  # long move: every bound reached, t4 > 0
    (0.01, 0.5, 50.0, 5e4, 5e8),  # jerk-limited t1, t2 > 0
    (1e-5, 0.5, 50.0, 5e4, 5e7),  # very short: distance-limited, only snap reached
    (0.002, 10.0, 1e4, 5e4, 5e7),  # distance-limited t2
    (0.02, 10.0, 50.0, 5e5, 5e8),  # acceleration-limited, distance ends it
    (0.02, 0.05, 1e4, 1e7, 1e9),  # velocity-limited through t1/t2
]


@pytest.mark.parametrize("case", CASES)
def test_snap_limited_respects_bounds_and_is_rest_to_rest(case):
    D, v, a, j, s = case
    t1, t2, t3, t4 = R.snap_limited_durations(D, v, a, j, s)
    T = 8 * t1 + 4 * t2 + 2 * t3 + t4
    n = int(np.ceil((T + 0.002) * FS)) + 2
    r = R.snap_limited(D, v, a, j, s, 0.001, n, FS, initial=0.1)
    t = np.linspace(0.0, (n - 1) / FS, 400_001)
    ev = r.at(np.concatenate([t, [0.001 + T]]))
    peaks = [np.max(np.abs(x)) for x in (ev.vel, ev.acc, ev.jerk, ev.snap)]
    bounds = [v, a, j, s]
    for p, b in zip(peaks, bounds, strict=True):
        assert p <= b * (1 + 1e-9)
    assert peaks[3] == pytest.approx(s, rel=1e-9)  # snap always at its bound
    # time-optimal: the profile is limited by at least one further bound or by the distance
    reached = [p >= b * (1 - 1e-6) for p, b in zip(peaks[:3], bounds[:3], strict=True)]
    assert any(reached) or (t2, t3, t4) == (0.0, 0.0, 0.0) or t4 == 0.0
    np.testing.assert_allclose(ev.pos[-1, 0], 0.1 + D, rtol=0, atol=1e-12 * max(D, 1e-3))
    end = r.at(0.001 + T + 1e-9)
    assert end.pos[0, 0] == 0.1 + D
    assert abs(r.at(0.001 + T - 1e-12).vel[0, 0]) < 1e-9 * v


@settings(max_examples=60, deadline=None)
@given(
    D=st.floats(1e-6, 0.1),
    v=st.floats(0.01, 5.0),
    a=st.floats(1.0, 1e3),
    j=st.floats(1e2, 1e6),
    s=st.floats(1e4, 1e9),
)
def test_snap_limited_durations_property(D, v, a, j, s):
    t1, t2, t3, t4 = R.snap_limited_durations(D, v, a, j, s)
    assert min(t1, t2, t3, t4) >= 0 and t1 > 0
    jj = s * t1
    acc = jj * (t1 + t2)
    vel = acc * (2 * t1 + t2 + t3)
    dist = vel * (2 * (2 * t1 + t2) + t3 + t4)
    assert jj <= j * (1 + 1e-9) and acc <= a * (1 + 1e-9) and vel <= v * (1 + 1e-9)
    assert dist == pytest.approx(D, rel=1e-9)


def test_snap_profile_of_pure_snap_move_matches_closed_form():
    # t2 = t3 = t4 = 0: D = 8 s t1⁴
    s, t1 = 1e8, 0.001
    D = 8 * s * t1**4
    assert R.snap_limited_durations(D, 1e3, 1e6, 1e9, s) == pytest.approx((t1, 0, 0, 0), abs=1e-15)


def test_negative_distance_snap_limited_mirrors():
    a = R.snap_limited(0.01, 0.5, 50.0, 5e4, 5e7, 0.0, 500, FS)
    b = R.snap_limited(-0.01, 0.5, 50.0, 5e4, 5e7, 0.0, 500, FS)
    np.testing.assert_allclose(b.stacked(), -a.stacked(), atol=0)


def test_fractional_shift_is_analytic_evaluation():
    r = R.point_to_point([0.01, 0.02], [0.01, 0.008], [0.001, 0.002], 200, FS)
    for s in (0.5, -0.25, 3.7):
        rs = r.shifted(s)
        t = np.arange(200) / FS + s / FS
        np.testing.assert_array_equal(rs.stacked(), r.derivatives(t))
        np.testing.assert_allclose(rs.pos[:, 1], poly7_direct(t, 0.02, 0.008, 0.002), atol=1e-15)
        np.testing.assert_allclose(rs.t, t)
    # a half-sample shift is not a sample interpolation: it is the analytic value
    mid = 0.5 * (r.acc[1:] + r.acc[:-1])
    assert np.max(np.abs(r.shifted(0.5).acc[:-1] - mid)) > 0


def test_proportional_task_accelerations():
    arm, c = 0.1, 2.5
    rx = R.point_to_point(0.01, 0.01, 0.0, 300, FS)
    ry = R.point_to_point(0.004, 0.012, 0.003, 300, FS)
    task = W.proportional_yz(rx, ry, c, l=arm, z_initial=-0.001)
    assert task.channels == 3
    gamma_acc = -task.acc[:, 2] / arm
    np.testing.assert_allclose(
        task.acc[:, 1], c * gamma_acc, rtol=1e-12, atol=1e-12 * np.max(np.abs(task.acc))
    )
    assert task.pos[0, 2] == -0.001
    np.testing.assert_array_equal(task.pos[:, :2], milc.reference.stack(rx, ry).pos)


def test_scaled_sequence_stack_select_delayed():
    a = R.point_to_point([0.01, 0.02, 0.001], 0.01, 0.0, 600, FS, initial=[0.0, 0.1, 0.0])
    s = a.scaled([1.05, 0.95, 1.0])
    np.testing.assert_allclose(s.acc, a.acc * [1.05, 0.95, 1.0], atol=1e-9)
    np.testing.assert_allclose(
        s.pos - s.initial, (a.pos - a.initial) * [1.05, 0.95, 1.0], atol=1e-15
    )
    assert s.initial.tolist() == [0.0, 0.1, 0.0]
    # a sequence of moves: out and back
    back = R.point_to_point([-0.01, -0.02, -0.001], 0.01, 0.03, 600, FS, initial=0.0)
    seq = a + back
    assert np.allclose(seq.final, a.initial)
    np.testing.assert_allclose(seq.vel, a.vel + back.vel, atol=1e-15)
    st3 = R.stack(a.select(0), a.select([1, 2]))
    np.testing.assert_array_equal(st3.stacked(), a.stacked())
    d = a.delayed([0.0, 0.001, 0.002])
    np.testing.assert_allclose(d.pos[20:, 2], a.pos[:-20, 2], atol=1e-15)
    r2 = pickle.loads(pickle.dumps(seq))
    np.testing.assert_array_equal(r2.stacked(), seq.stacked())


def test_different_motion_and_start_times_multi_axis():
    r = R.point_to_point(0.01, [0.01, 0.02, 0.03], [0.0, 0.005, 0.01], 500, FS)
    ends = np.array([0.01, 0.025, 0.04])
    for ch, te in enumerate(ends):
        moving = np.nonzero(np.abs(r.vel[:, ch]) > 0)[0]
        assert moving[0] / FS >= [0.0, 0.005, 0.01][ch]
        assert moving[-1] / FS <= te


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"duration": -0.01}, "duration"),
        ({"duration": 0.0}, "duration"),
        ({"duration": 30.0}, "duration"),  # samples given instead of seconds
        ({"start": -1.0}, "start"),
        ({"distance": [0.1, 0.2], "duration": [0.01, 0.01, 0.01]}, "distance"),
        ({"distance": float("nan")}, "distance"),
        ({"profile": "poly5"}, "profile"),
        ({"n": 0}, "n"),
        ({"fs": 0.0}, "fs"),
    ],
)
def test_point_to_point_bad_inputs(kwargs, match):
    args = {"distance": 0.01, "duration": 0.01, "start": 0.0, "n": 300, "fs": FS}
    args.update(kwargs)
    with pytest.raises((ValueError, TypeError), match=match):
        R.point_to_point(**args)


def test_other_bad_inputs():
    r = R.point_to_point(0.01, 0.01, 0.0, 300, FS)
    with pytest.raises(ValueError, match="factor"):
        r.scaled([1.0, 2.0])
    with pytest.raises(ValueError, match="samples"):
        r.shifted(float("inf"))
    with pytest.raises(ValueError, match="other"):
        _ = r + R.point_to_point(0.01, 0.01, 0.0, 301, FS)
    with pytest.raises(ValueError, match="smax"):
        R.snap_limited(0.01, 1.0, 1.0, 1.0, -1.0, 0.0, 300, FS)
    with pytest.raises(ValueError, match="distance"):
        R.snap_limited(1.0, 0.01, 1.0, 10.0, 100.0, 0.0, 300, FS)  # does not fit the trial
    with pytest.raises(ValueError, match="c"):
        W.proportional_yz(r, r, 0.0)
    with pytest.raises(ValueError, match="ry"):
        W.proportional_yz(r, R.stack(r, r), 1.0)
    with pytest.raises(ValueError, match="t"):
        r.at([0.0, float("nan")])


@pytest.mark.parametrize("profile", ["poly7", "snap"])
def test_unsorted_times_match_sorted(profile):
    r = R.point_to_point([0.01, -0.02], [0.015, 0.01], [0.001, 0.005], 300, FS, profile=profile)
    t = np.linspace(-0.001, 0.031, 5001)
    perm = np.random.default_rng(3).permutation(t.size)
    np.testing.assert_array_equal(r.derivatives(t[perm]), r.derivatives(t)[:, perm])


@pytest.mark.parametrize("case", CASES)
def test_snap_limited_discrete_rounds_to_samples_and_keeps_bounds(case):
    D, v, a, j, s = case
    fs = 20_000.0
    t1, t2, t3, t4 = R.snap_limited_durations(D, v, a, j, s)
    T = 8 * t1 + 4 * t2 + 2 * t3 + t4
    n = int(np.ceil((T + 0.002) * fs)) + 40
    r = R.snap_limited(D, v, a, j, s, 0.001, n, fs, discrete=True)
    piece = r._pieces[0][0]
    k = (piece.breaks - 0.001) * fs
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)  # every segment starts on a sample
    ev = r.at(np.linspace(0.0, (n - 1) / fs, 200_001))
    for x, b in zip((ev.vel, ev.acc, ev.jerk, ev.snap), (v, a, j, s), strict=True):
        assert np.max(np.abs(x)) <= b * (1 + 1e-9)
    assert r.final[0] == D
    assert (piece.breaks[-1] - piece.breaks[0]) >= T * (1 - 1e-12)


def test_snap_profile_peaks_closed_form():
    D, T = 0.01, 0.015
    h = T / 15
    r = R.point_to_point(D, T, 0.0, 200, FS, profile="snap")
    ev = r.at(np.linspace(0, T, 300_001))
    peaks = [np.max(np.abs(x)) for x in (ev.vel, ev.acc, ev.jerk, ev.snap)]
    want = [D / (8 * h), D / (32 * h**2), D / (64 * h**3), D / (64 * h**4)]
    np.testing.assert_allclose(peaks, want, rtol=1e-6)


# -- references from samples ---------------------------------------------------------------
def _rel(a, b):
    return np.max(np.abs(a - b), axis=0) / np.max(np.abs(b), axis=0)


def test_from_samples_is_exact_for_polynomials_of_its_degree():
    fs, n = 1000.0, 60
    T = (n - 1) / fs
    t = np.arange(n) / fs
    c = np.array([0.1, -0.3, 2.0, 5.0, -4.0, 9.0, -6.0, 2.5])  # degree 7 in τ = t/T
    poly = np.polynomial.Polynomial(c, domain=[0, T], window=[0, 1])

    def errors(degree):
        r = R.Reference.from_samples(poly(t)[:, None], fs, names=["q"], degree=degree)
        tt = t[:-1] + 0.37 / fs  # between the samples, too
        d = r.derivatives(tt)
        want = [poly.deriv(k)(tt) for k in range(5)]
        return r, [np.max(np.abs(d[k, :, 0] - w)) / np.max(np.abs(w)) for k, w in enumerate(want)]

    r, exact = errors(7)
    assert r.names == ("q",) and r.n == n and r.fs == fs
    # exact but for the rounding of the spline's solve, which the derivatives amplify
    assert max(exact) <= 1e-7, exact
    # a spline of lower degree is not exact for this polynomial
    assert min(np.array(errors(5)[1][1:]) / np.array(exact[1:])) >= 1e4


def test_from_samples_accuracy_on_smooth_and_on_poly7_profiles():
    fs, n = 10_000.0, 3000
    t = np.arange(n) / fs
    w = 2 * np.pi * 20
    sine = R.Reference.from_samples(np.sin(w * t)[:, None], fs)
    inner = slice(20, n - 20)
    bounds = [1e-15, 1e-12, 1e-9, 5e-8, 2e-5]  # the docstring's figures, with margin
    for order, name in enumerate(R.ORDERS):
        got = getattr(sine, name)[inner, 0]
        want = w**order * np.sin(w * t[inner] + order * np.pi / 2)
        assert np.max(np.abs(got - want)) / w**order <= bounds[order], name
    moves = R.point_to_point(W.PAPER_DISTANCE, W.PAPER_DURATION, W.PAPER_START, n, fs)
    sampled = R.Reference.from_samples(moves.pos, fs)
    ends = np.array([[0.02, 0.05], [0.03, 0.065], [0.05, 0.062]])
    far = np.all(np.abs(t[:, None, None] - ends[None]) > 30 / fs, axis=2)  # (n, 3)
    near = [1e-15, 3e-6, 1e-4, 0.05, 0.6]
    away = [1e-15, 3e-12, 2e-9, 3e-7, 1e-5]
    for order, name in enumerate(R.ORDERS):
        err = np.abs(getattr(sampled, name) - getattr(moves, name))
        peak = np.max(np.abs(getattr(moves, name)), axis=0)
        assert np.all(np.max(err, axis=0) / peak <= near[order]), name
        assert np.all(np.max(np.where(far, err, 0), axis=0) / peak <= away[order]), name


def test_from_samples_with_given_derivatives_matches_them_at_the_samples():
    fs, n = 10_000.0, 1500
    moves = R.point_to_point([3e-3, -1e-3], [0.03, 0.05], [0.01, 0.02], n, fs)
    given = {"vel": moves.vel, "acc": moves.acc, "jerk": moves.jerk, "snap": moves.snap}
    r = R.Reference.from_samples(moves.pos, fs, derivatives=given)
    for name in R.ORDERS:
        np.testing.assert_allclose(getattr(r, name), getattr(moves, name), rtol=0,
                                   atol=1e-12 * np.max(np.abs(getattr(moves, name))))  # fmt: skip
    vel_only = R.Reference.from_samples(moves.pos, fs, derivatives={"vel": moves.vel})
    np.testing.assert_allclose(vel_only.vel, moves.vel, atol=1e-14)


def test_a_sampled_setpoint_gives_the_same_shifted_basis_as_the_analytic_one():
    fs, n = 10_000.0, 3000
    moves = R.point_to_point([3e-3, 4e-3], [0.03, 0.035], [0.02, 0.03], n, fs)
    sampled = R.Reference.from_samples(moves.pos, fs)

    def psi(r):
        b = milc.BasisBuilder(r, shift=0.5)
        return b.add("mx", x="acc_x").add("fc_y", y="sign(vel_y)").add("c", y="jerk_x").build()

    a, b = psi(moves).columns, psi(sampled).columns
    assert np.max(np.abs(a[:, 0, 0] - b[:, 0, 0])) <= 1e-4 * np.max(np.abs(a[:, 0, 0]))
    assert np.array_equal(a[:, 1, 1], b[:, 1, 1]) or np.mean(a[:, 1, 1] != b[:, 1, 1]) < 0.01


def test_from_samples_rejects_what_it_cannot_use():
    fs = 1000.0
    good = np.zeros((50, 2))
    with pytest.raises(ValueError, match=r"pos is not finite at channel 1, sample 3"):
        bad = good.copy()
        bad[3, 1] = np.nan
        R.Reference.from_samples(bad, fs)
    with pytest.raises(ValueError, match="degree"):
        R.Reference.from_samples(good, fs, degree=6)
    with pytest.raises(ValueError, match="more than 7 samples"):
        R.Reference.from_samples(np.zeros((5, 1)), fs)
    with pytest.raises(ValueError, match=r"\['acc'\] given without the lower orders"):
        R.Reference.from_samples(good, fs, derivatives={"acc": good})
    with pytest.raises(ValueError, match="unknown orders"):
        R.Reference.from_samples(good, fs, derivatives={"accel": good})
    with pytest.raises(ValueError, match=r"derivatives\['vel'\]: expected shape \(50, 2\)"):
        R.Reference.from_samples(good, fs, derivatives={"vel": good[:10]})
    with pytest.raises(ValueError, match="fs"):
        R.Reference.from_samples(good, -1.0)
    with pytest.raises(ValueError, match="names"):
        R.Reference.from_samples(good, fs, names=["x", "x"])


@pytest.mark.parametrize("n", [1, 2, 50])
def test_a_ramp_moves_at_its_velocity_on_every_sample(n):
    r = R.Reference.ramp([1.0, -2.0], [10.0, 0.0], n, 100.0)
    t = np.arange(n) / 100.0
    np.testing.assert_allclose(r.pos, np.c_[1.0 + 10.0 * t, np.full(n, -2.0)], rtol=1e-14)
    np.testing.assert_array_equal(r.vel, np.c_[np.full(n, 10.0), np.zeros(n)])
    np.testing.assert_array_equal(r.acc, np.zeros((n, 2)))
