"""``milc.wirebonder.population``: the manufacturing spread of the fleet, as documented."""

from __future__ import annotations

import numpy as np
import pytest

from milc import wirebonder as W


@pytest.fixture(scope="module")
def fleet():
    return W.population(2000, seed=3)


def test_reproducible_and_prefix_stable(fleet):
    again = W.population(10, seed=3)
    assert again == fleet[:10]
    assert W.population(10, seed=4) != again
    assert all(isinstance(p, W.Params) for p in again)


def test_spread_matches_the_table(fleet):
    nominal = W.AB383_LIKE.as_dict()
    for name, (kind, sigma) in W.SPREAD.items():
        v = np.array([p.as_dict()[name] for p in fleet])
        dev = v / nominal[name] - 1 if kind == "rel" else v - nominal[name]
        if name == "delay_samples":  # clipped at 0, nominal 0.7 is 7σ away
            assert v.min() >= 0
        assert abs(dev.std() / sigma - 1) < 0.06, name  # 2000 draws: ±3 % standard error
        assert abs(dev.mean()) < 4 * sigma / np.sqrt(len(v)), name
        assert np.abs(dev).max() <= 3 * sigma + 1e-12, name  # truncated at ±3σ
    # the parameters outside the table are the nominal machine's
    others = set(nominal) - set(W.SPREAD)
    assert all(p.as_dict()[k] == nominal[k] for p in fleet[:50] for k in others)


def test_independent_draws(fleet):
    a = np.array([[p.m1, p.kvx, p.mode_z] for p in fleet])
    c = np.corrcoef(a.T)
    assert np.abs(c - np.eye(3)).max() < 0.1


def test_spread_override_and_base(fleet):
    base = W.AB383_LIKE.replace(m3=0.4, flexible_on=False)
    f = W.population(20, spread={"m3": 0.0, "m1": 0.1}, seed=3, base=base)
    assert all(p.m3 == 0.4 and not p.flexible_on for p in f)
    # another σ rescales that parameter's draws only
    d0 = np.array([p.m1 / 1.2 - 1 for p in fleet[:20]])
    d1 = np.array([p.m1 / 1.2 - 1 for p in f])
    np.testing.assert_allclose(d1, 5 * d0, rtol=1e-9, atol=1e-12)
    assert [p.kvx for p in f] == [p.kvx for p in fleet[:20]]


def test_machines_run(fleet):
    wb = W.WireBonder(fleet[0], fidelity="realistic", seed=1)
    r = np.zeros((200, 3))
    r[:, 2] = wb.equilibrium_z()
    assert np.isfinite(wb.run(r, None).e).all()


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"n": 0}, ValueError, "n"),
        ({"n": 2.5}, TypeError, "n"),
        ({"spread": {"mass": 0.1}}, ValueError, "'mass' is not a spread parameter"),
        ({"spread": {"m1": -0.1}}, ValueError, r"spread\['m1'\]: expected 0 <= σ"),
        ({"spread": {"m1": 0.34}}, ValueError, r"spread\['m1'\]"),
        ({"spread": {"kx_mismatch": -1.0}}, ValueError, "σ >= 0"),
        ({"spread": {"m1": "big"}}, TypeError, r"spread\['m1'\]: expected a number"),
        ({"spread": [0.1]}, TypeError, "spread: expected a mapping"),
        ({"seed": -1}, ValueError, "seed"),
        ({"base": {"m1": 1.0}}, TypeError, "base"),
    ],
)
def test_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        W.population(**({"n": 3} | kwargs))
