"""The examples run, and do what they say.

CI runs this file in the release wheel's fresh environment (the wheel and its ``control``
extra): every example of ``examples/`` runs there, at its CI size where it has ``--quick``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
# the examples a test below runs and checks; every other one runs as a script
CHECKED = {"gantry.py", "two_mass_rational.py", "fleet.py", "controller.py"}
SCRIPTS = sorted(p.name for p in (ROOT / "examples").glob("*.py") if p.name not in CHECKED)


def test_every_example_is_run_here():
    assert CHECKED <= {p.name for p in (ROOT / "examples").glob("*.py")}
    assert SCRIPTS, "no example left to run as a script"


@pytest.mark.parametrize("name", SCRIPTS)
def test_example_runs_as_a_script(name, tmp_path):
    path = ROOT / "examples" / name
    quick = ["--quick"] if '"--quick"' in path.read_text(encoding="utf-8") else []
    run = subprocess.run([sys.executable, str(path), *quick], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)  # fmt: skip
    assert run.returncode == 0, f"{name} failed:\n{run.stdout[-2000:]}\n{run.stderr[-4000:]}"
    assert run.stdout.strip(), f"{name} printed nothing"


def test_gantry_learns_on_a_machine_that_is_not_a_wire_bonder():
    import gantry
    from doc_numbers import check_gantry, edited

    out = gantry.main(quick=True, echo=lambda *a: None)
    # the README quotes this run (the gallery's): its figures are the run's, and one edited
    # by hand is caught
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert check_gantry(readme, out) == []
    for old, new in [("masses 5.01", "masses 5.11"), ("friction 2.97 N", "friction 2.87 N")]:
        assert len(check_gantry(edited(readme, old, new), out)) == 1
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


def test_fleet_learns_from_the_nominal_theta():
    import runpy
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "FigureCanvasAgg is non-interactive")
        out = runpy.run_path(str(Path(__file__).resolve().parents[1] / "examples" / "fleet.py"))
    med = np.median(out["E"], axis=0)  # (trials, axes)
    assert out["E"].shape == (30, 3, 3) and not out["res"].failures
    assert np.all(med[1] < 0.5 * med[0])  # one learning trial helps every axis of the fleet


def test_controller_runs_the_exported_c_like_milc_on_a_new_move():
    import controller

    out = controller.main(quick=True, echo=lambda *a: None)
    if out["f_c"] is None:
        import pytest

        pytest.skip("no C compiler (cc) on this machine")
    assert out["deviation"].max() < 1e-10  # its own generator at t + shift·Ts: milc's preview
    e_fb, e_ff = out["errors"]
    assert np.all(e_ff < e_fb / 20)  # the learnt θ carries to a move it was not trained on
