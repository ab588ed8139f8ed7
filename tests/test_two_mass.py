"""The two-mass axis: its exact inverse against the plant's own frequency response."""

from __future__ import annotations

import numpy as np
import pytest

import milc


def continuous_G(p, s):
    """Motor position / force of the two-mass axis, from its equations of motion."""
    m1, m2, k, c, kv = p["m1"], p["m2"], p["k"], p["c"], p["kv"]
    A = np.array(
        [
            [0, 1, 0, 0],
            [-k / m1, -(c + kv) / m1, k / m1, c / m1],
            [0, 0, 0, 1],
            [k / m2, c / m2, -k / m2, -c / m2],
        ]
    )
    B = np.array([0, 1 / m1, 0, 0])
    return np.array([np.linalg.solve(si * np.eye(4) - A, B)[0] for si in s])


def test_inverse_is_exact():
    axis = milc.plants.two_mass_axis(fs=4000.0, f_antiresonance=40.0, damping=0.05, kv=2.0)
    freqs = np.array([1.0, 10.0, 39.0, 40.0, 41.0, 100.0])
    G = continuous_G(axis.params, 2j * np.pi * freqs)
    np.testing.assert_allclose(axis.inverse_response(freqs) * G, 1.0, rtol=1e-10)
    p = axis.params
    assert p["f_antiresonance"] == 40.0
    np.testing.assert_allclose(np.sqrt(p["k"] / p["m2"]) / (2 * np.pi), 40.0)
    assert axis.rational_theta.names == ("b1", "b2", "b3", "b4", "a1", "a2")


def test_is_a_plant_with_the_process_sensitivity():
    axis = milc.plants.two_mass_axis()
    assert isinstance(axis, milc.Plant) and (axis.ny, axis.nu, axis.fs) == (1, 1, 2000.0)
    n = 400
    r = milc.reference.point_to_point(0.01, 0.05, 0.02, n, axis.fs)
    f = np.sin(np.arange(n) / 20.0)[:, None]
    e0, e1 = axis.run(r).e, axis.run(r, f).e
    np.testing.assert_allclose(e0 - e1, axis.process_sensitivity(n).apply(f), atol=1e-12)
    den = axis.denominator()
    assert den.names == ("a1", "a2") and den.fs == axis.fs
    assert axis.numerator_basis(r).names == ("b1", "b2", "b3", "b4")


@pytest.mark.parametrize(
    ("kw", "exc"),
    [
        ({"fs": 0.0}, ValueError),
        ({"m_load": -1.0}, ValueError),
        ({"damping": 1.5}, ValueError),
        ({"f_antiresonance": "30"}, TypeError),
        ({"kv": -1.0}, ValueError),
        ({"coulomb": True}, TypeError),
        ({"bandwidth": float("nan")}, ValueError),
    ],
)
def test_bad_input(kw, exc):
    with pytest.raises(exc, match=next(iter(kw))):
        milc.plants.two_mass_axis(**kw)
