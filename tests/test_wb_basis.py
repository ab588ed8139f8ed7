"""Wire-bonder bases (III.1–III.13, V.2–V.8) against a direct NumPy evaluation."""

from __future__ import annotations

import pickle
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import milc
from milc import BasisBuilder
from milc import reference as R
from milc.wirebonder import PRESETS, basis, basis_builder, basis_names, basis_spec, constants

FS = 10_000.0
N = 400
G = 9.80665


def task():
    # z moves of several mm with a short arm so that γ reaches ~0.3 rad (sin/cos matter)
    return R.point_to_point([0.01, 0.02, -0.008], [0.012, 0.02, 0.015], [0.001, 0.0, 0.004], N,
                            FS, initial=[0.0, 0.001, 0.002])  # fmt: skip


PARAMS = SimpleNamespace(l=0.02, a=0.07, Kx=3.0, Ky=5.0, Kz=7.0, g=9.81)


def direct(name, ref, prm):
    """Ψ written out from EQUATIONS.md (III.5)–(III.13), (V.2)–(V.8), column by column."""
    arm, a, Kx, Ky, Kz, g = prm.l, prm.a, prm.Kx, prm.Ky, prm.Kz, getattr(prm, "g", G)
    rx, ry, rz = ref.pos.T
    vx, vy, vz = ref.vel.T
    ax, ay, az = ref.acc.T
    sx, sy, sz = ref.snap.T
    gm, gd, gdd = -rz / arm, -vz / arm, -az / arm
    p = gdd * np.sin(gm) + gd**2 * np.cos(gm)
    q = gdd * np.cos(gm) - gd**2 * np.sin(gm)
    v = ay * np.sin(gm) - g * np.cos(gm)
    w = ay * np.cos(gm) + g * np.sin(gm)
    z = np.zeros_like(rx)
    one = np.ones_like(rx)

    def col(fx=z, fy=z, fz=z):
        return np.stack([fx, fy, fz], axis=1)

    if name == "siso":
        cols = [col(fx=ax), col(fy=ay), col(fy=p), col(fy=q),
                col(fz=gdd), col(fz=gm), col(fz=v), col(fz=w)]  # fmt: skip
    elif name == "psi1":
        cols = [col(fx=ax), col(fy=ay), col(fy=p, fz=v), col(fy=q, fz=w), col(fz=gdd), col(fz=gm)]
    elif name in ("psi2", "psi_m"):
        cols = [col(fx=ax), col(fx=vx), col(fy=ay), col(fy=vy), col(fy=p, fz=v), col(fy=q, fz=w),
                col(fz=gdd), col(fz=gd), col(fz=gm)]  # fmt: skip
        if name == "psi_m":
            scale = np.array([1 / Kx, 1 / Ky, 1 / (a * Kz)])
            cols = [c * scale for c in cols]
    elif name == "psi3":
        cols = [col(fx=ax), col(fx=vx), col(fy=ay), col(fy=vy), col(fy=p, fz=v), col(fy=q, fz=w),
                col(fz=gdd), col(fz=gd), col(fz=one), col(fz=gm), col(fz=gm**2),
                col(fz=gm**3)]  # fmt: skip
    elif name == "psi4":
        cols = [col(fx=sx), col(fx=ax), col(fx=vx), col(fy=sy), col(fy=ay), col(fy=vy),
                col(fy=p, fz=v), col(fy=q, fz=w), col(fz=sz), col(fz=gdd), col(fz=gd),
                col(fz=one), col(fz=gm), col(fz=gm**2), col(fz=gm**3)]  # fmt: skip
    elif name == "psi_l":
        cols = [col(fx=ax), col(fx=vx), col(fy=ay), col(fy=vy), col(fy=p), col(fy=q),
                col(fz=v), col(fz=w), col(fz=gdd), col(fz=gd), col(fz=gm)]  # fmt: skip
    else:
        raise KeyError(name)
    return np.stack(cols, axis=2)


NAMES = {
    "siso": ["m1+m2+m3", "m2+m3", "m3*b32y[y]", "m3*b32z[y]", "I", "kgamma", "m3*b32y[z]",
             "m3*b32z[z]"],
    "psi1": ["m1+m2+m3", "m2+m3", "m3*b32y", "m3*b32z", "I", "kgamma"],
    "psi2": ["m1+m2+m3", "kvx", "m2+m3", "kvy", "m3*b32y", "m3*b32z", "I", "kvz", "kgamma"],
    "psi3": ["m1+m2+m3", "kvx", "m2+m3", "kvy", "m3*b32y", "m3*b32z", "I", "kvz", "kgamma0",
             "kgamma", "kgamma2", "kgamma3"],
    "psi4": ["snap_x", "m1+m2+m3", "kvx", "snap_y", "m2+m3", "kvy", "m3*b32y", "m3*b32z",
             "snap_z", "I", "kvz", "kgamma0", "kgamma", "kgamma2", "kgamma3"],
    "psi_m": ["m1+m2+m3", "kvx", "m2+m3", "kvy", "m3*b32y", "m3*b32z", "I", "kvz", "kgamma"],
    "psi_l": ["(m1+m2+m3)/Kx", "kvx/Kx", "(m2+m3)/Ky", "kvy/Ky", "m3*b32y/Ky", "m3*b32z/Ky",
              "m3*b32y/(a*Kz)", "m3*b32z/(a*Kz)", "I/(a*Kz)", "kvz/(a*Kz)", "kgamma/(a*Kz)"],
}  # fmt: skip


@pytest.mark.parametrize("name", list(NAMES))
def test_columns_match_direct_numpy(name):
    ref = task()
    b = basis(name, ref, PARAMS)
    assert isinstance(b, milc.Basis)
    assert b.names == tuple(NAMES[name]) == basis_names(name)
    assert (b.n, b.nu, b.ntheta) == (N, 3, len(NAMES[name]))
    want = direct(name, ref, PARAMS)
    scale = np.max(np.abs(want), axis=(0, 1), keepdims=True)
    np.testing.assert_allclose(b.columns / scale, want / scale, rtol=0, atol=1e-14)
    # γ really reaches a large angle in this task
    assert np.max(np.abs(ref.pos[:, 2] / PARAMS.l)) > 0.25


@pytest.mark.parametrize("name", list(NAMES))
def test_defaults_without_params(name):
    ref = task()
    # params=None is the nominal machine AB383_LIKE (its motor constants are spelled kx, ky, kz)
    p = milc.wirebonder.AB383_LIKE
    prm = SimpleNamespace(l=p.l, a=p.a, Kx=p.kx, Ky=p.ky, Kz=p.kz, g=p.g)
    np.testing.assert_allclose(basis(name, ref).columns, direct(name, ref, prm), atol=1e-12)
    np.testing.assert_array_equal(basis(name, ref).columns, basis(name, ref, p).columns)


def test_third_row_units_psi1_vs_psi_m_vs_psi_l():
    ref = task()
    p2 = basis("psi2", ref, PARAMS).columns
    pm = basis("psi_m", ref, PARAMS).columns
    np.testing.assert_allclose(pm[:, 2], p2[:, 2] / (PARAMS.a * PARAMS.Kz), rtol=1e-14)
    np.testing.assert_allclose(pm[:, 0], p2[:, 0] / PARAMS.Kx, rtol=1e-14)
    # at rest with γ = 0 the torque row of m3*b32y is −g (gravity, A.1)
    still = R.point_to_point([0.0, 0.0, 0.0], 0.01, 0.0, 10, FS)
    b = basis("psi1", still)
    np.testing.assert_array_equal(b.columns[:, 2, 2], -G)
    assert np.count_nonzero(b.columns) == 10


@pytest.mark.parametrize("shift", [0.5, 1, -0.3, 2.75])
def test_fractional_shift_is_analytic(shift):
    ref = task()
    got = basis("psi3", ref, PARAMS, shift=shift)
    np.testing.assert_array_equal(got.columns, basis("psi3", ref.shifted(shift), PARAMS).columns)
    shifted = ref.shifted(shift)
    np.testing.assert_allclose(shifted.t, ref.t + shift / FS)
    want = direct("psi3", shifted, PARAMS)
    np.testing.assert_allclose(got.columns, want, rtol=1e-13, atol=1e-9)


def geometry(params):
    return tuple(v for _, v in constants(params))


def test_params_duck_typing():
    p = milc.wirebonder.AB383_LIKE
    assert geometry(None) == (p.l, p.a, p.kx, p.ky, p.kz, p.g) == geometry(p)
    assert [k for k, _ in constants(p)] == ["l", "a", "Kx", "Ky", "Kz", "g"]
    no_g = SimpleNamespace(l=0.2, a=0.05, Kx=2.0, Ky=3.0, Kz=4.0, extra="ignored")
    assert geometry(no_g) == (0.2, 0.05, 2.0, 3.0, 4.0, 9.80665)
    assert geometry({"l": 0.2, "a": 0.05, "Kx": 2, "Ky": 3, "Kz": 4, "g": 9.8})[-1] == 9.8
    with pytest.raises(TypeError, match="'Kz'"):
        geometry(SimpleNamespace(l=0.2, a=0.05, Kx=2.0, Ky=3.0))
    with pytest.raises(ValueError, match="params.l"):
        geometry(SimpleNamespace(l=0.0, a=0.05, Kx=2.0, Ky=3.0, Kz=1.0))
    with pytest.raises(ValueError, match="params.Ky"):
        geometry(SimpleNamespace(l=0.1, a=0.05, Kx=2.0, Ky=float("nan"), Kz=1.0))


def test_bad_inputs():
    ref = task()
    with pytest.raises(ValueError, match="name"):
        basis("psi5", ref)
    with pytest.raises(TypeError, match="reference"):
        basis("psi1", ref.pos)
    with pytest.raises(ValueError, match="shift"):
        basis("psi1", ref, shift=float("nan"))
    with pytest.raises(TypeError, match="shift"):
        basis("psi1", ref, shift="1")
    with pytest.raises(ValueError, match="name"):
        basis_names("nope")
    with pytest.raises(ValueError, match=r"reference: expected 3 channels \['x', 'y', 'z'\]"):
        basis_spec("psi1").evaluate(ref.select([0, 1]))


def test_basis_pickles_and_feedforward():
    b = basis("psi1", task(), PARAMS, shift=0.5)
    b2 = pickle.loads(pickle.dumps(b))
    assert b2 == b
    th = np.arange(1.0, 7.0)
    np.testing.assert_allclose(b.feedforward(th), b.columns @ th)


def test_builder_reproduces_psi1_and_psi3():
    ref = task()
    bb = basis_builder(ref, PARAMS, shift=0.5)
    bb.add("m1+m2+m3", fx="acc_x").add("m2+m3", fy="acc_y")
    bb.add("m3*b32y", fy="p", fz="v").add("m3*b32z", fy="q", fz="w")
    bb.add("I", fz="acc_gamma").add("kgamma", fz="pos_gamma")
    np.testing.assert_allclose(
        bb.build().columns, basis("psi1", ref, PARAMS, shift=0.5).columns, rtol=1e-15, atol=1e-15
    )
    b3 = basis_builder(ref, PARAMS)
    for nm, rows in [
        ("m1+m2+m3", {"fx": "acc_x"}), ("kvx", {"fx": "vel_x"}), ("m2+m3", {"fy": "acc_y"}),
        ("kvy", {"fy": "vel_y"}), ("m3*b32y", {"fy": "p", "fz": "v"}),
        ("m3*b32z", {"fy": "q", "fz": "w"}), ("I", {"fz": "acc_gamma"}),
        ("kvz", {"fz": "vel_gamma"}), ("kgamma0", {"fz": 1.0}), ("kgamma", {"fz": "pos_gamma"}),
        ("kgamma2", {"fz": "pos_gamma^2"}), ("kgamma3", {"fz": "pos_gamma^3"}),
    ]:  # fmt: skip
        b3.add(nm, rows)
    want = basis("psi3", ref, PARAMS)
    got = b3.build()
    assert got.names == want.names
    np.testing.assert_allclose(got.columns, want.columns, rtol=1e-14, atol=1e-14)


def test_builder_terms_and_errors():
    ref = task()
    bb = basis_builder(ref, PARAMS)
    gm = -ref.pos[:, 2] / PARAMS.l
    np.testing.assert_allclose(bb.signal("pos_gamma*acc_y"), gm * ref.acc[:, 1])
    np.testing.assert_allclose(bb.signal("-2*snap_z"), -2 * ref.snap[:, 2])
    np.testing.assert_allclose(bb.signal("jerk_y"), ref.jerk[:, 1])
    np.testing.assert_array_equal(bb.signal(np.arange(N)), np.arange(N))
    two = BasisBuilder(ref.select([0, 1]).renamed(("a", "b")), rows=("u0", "u1"))
    b = two.add("c", u1="acc_b^2").add("k", u0=3.0).build()
    np.testing.assert_allclose(b.columns[:, 1, 0], ref.acc[:, 1] ** 2)
    assert b.names == ("c", "k")
    with pytest.raises(ValueError, match='unknown name "p"'):
        two.signal("p")
    with pytest.raises(ValueError, match='unknown name "acc_gamma"'):
        two.signal("acc_gamma")
    with pytest.raises(ValueError, match='unknown name "accel_x".*did you mean acc_x'):
        bb.signal("accel_x")
    with pytest.raises(ValueError, match="row"):
        bb.add("x", fw="acc_x")
    bb.add("x", fx="acc_x")
    with pytest.raises(ValueError, match="already"):
        bb.add("x", fy="acc_y")
    with pytest.raises(ValueError, match="shape"):
        bb.signal(np.zeros(3))
    with pytest.raises(ValueError, match="no columns"):
        BasisBuilder(ref).build()
    with pytest.raises(ValueError, match="milc.wirebonder.basis_builder"):
        BasisBuilder(ref).add("m", fx="acc_x")


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    name=st.sampled_from(list(NAMES)),
    arm=st.floats(0.01, 1.0),
    lever=st.floats(0.01, 1.0),
    k=st.tuples(st.floats(0.1, 10), st.floats(0.1, 10), st.floats(0.1, 10)),
)
def test_table_matches_direct_on_random_derivatives(seed, name, arm, lever, k):
    # arbitrary (not necessarily consistent) derivative arrays exercise every term
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((5, 50, 3)) * [[[0.01]], [[0.5]], [[50.0]], [[1e3]], [[1e5]]]
    prm = SimpleNamespace(l=arm, a=lever, Kx=k[0], Ky=k[1], Kz=k[2], g=9.80665)
    fake = SimpleNamespace(pos=d[0], vel=d[1], acc=d[2], jerk=d[3], snap=d[4])
    got = basis_spec(name, prm)._evaluate(d, ("x", "y", "z"), {}).transpose(2, 1, 0)
    want = direct(name, fake, prm)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_every_table_names_its_physics_and_rows():
    wb = milc.wirebonder.WireBonder(fidelity="rigid")
    phys = wb.physical_parameters()
    for name, p in PRESETS.items():
        assert p.names == basis_names(name) == tuple(NAMES[name])
        for c in p.columns:
            assert c.terms and all(r in ("fx", "fy", "fz") for r, _ in c.terms), (name, c)
            if c.parameter is not None:
                used = milc._milc.check_terms([c.parameter], list(phys))[0]
                assert used, (name, c)


def test_spec_round_trips_and_evaluates_like_the_preset():
    import json

    spec = basis_spec("psi3", PARAMS, shift=0.5)
    again = milc.BasisSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec
    ref = task()
    assert again.evaluate(ref) == basis("psi3", ref, PARAMS, shift=0.5)
    # channel names are positional for the presets: a renamed reference gives the same basis
    assert basis("psi3", ref.renamed(("a", "b", "c")), PARAMS) == basis("psi3", ref, PARAMS)
