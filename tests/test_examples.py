"""The examples run, and do what they say."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))


def test_gantry_learns_on_a_machine_that_is_not_a_wire_bonder():
    import gantry

    out = gantry.main(quick=True, echo=lambda *a: None)
    fall = out["first"] / out["converged"]
    assert np.all(fall >= 100), fall  # every moving axis
    assert out["idle_theta_kept"]  # the trial with Y idle left Y's parameters as they were
    assert np.all(out["new"] <= 5 * out["converged"])  # the physics extrapolates
    theta = out["history"].named_theta()
    assert abs(theta["m_x"] / 5.0 - 1) < 0.02 and abs(theta["m_y"] / 4.0 - 1) < 0.02
    assert abs(theta["fc_y"] / 3.0 - 1) < 0.1


def test_two_mass_rational_learns_the_inverse_and_extrapolates():
    import two_mass_rational

    out = two_mass_rational.main(quick=True, echo=lambda *a: None)
    hr, hp, m = out["rational"], out["polynomial"], out["trials"]
    assert hr.max_abs_error[m - 1, 0] * 100 < hp.max_abs_error[m - 1, 0]
    assert np.all(hr.max_abs_error[m:, 0] * 100 < hp.max_abs_error[m:, 0])
    np.testing.assert_allclose(hr.theta[m], np.asarray(out["axis"].rational_theta), rtol=0.01)
