"""The one plant protocol, and the closed loop built from one's own models."""

from __future__ import annotations

import control
import numpy as np
import pytest

import milc
from milc import ident
from milc.plants import ClosedLoop, Plant
from milc.reference import Reference

FS = 1000.0


def models():
    G = control.c2d(control.ss(control.tf([1.0], [2.0, 3.0, 0.0])), 1 / FS, "zoh")
    s = control.tf("s")
    Cc = 40.0 * (s / 5 + 1) / (s / 60 + 1) * (1 + 2 / s)
    return G, control.c2d(control.ss(Cc), 1 / FS, "tustin")


def test_closed_loop_matches_python_control_and_its_J0():
    G, C = models()
    plant = ClosedLoop(G, C)
    assert isinstance(plant, Plant) and (plant.ny, plant.nu, plant.fs) == (1, 1, FS)
    n = 600
    ref = milc.reference.point_to_point(0.01, 0.2, 0.05, n, FS, names=["q"])
    f = np.sin(np.arange(n) / 17.0)[:, None] * 0.1
    trial = plant.run(ref, f)
    # peer: python-control's closed loop from (r, f) to y, from rest
    loop = control.feedback(control.ss(G) * control.ss(C), 1)  # r -> y: GC/(1 + GC)
    Jf = control.feedback(control.ss(G), control.ss(C))  # f at the plant input: G/(1 + CG)
    t = np.arange(n) / FS
    y_r = control.forced_response(loop, t, ref.pos[:, 0]).outputs
    y_f = control.forced_response(Jf, t, f[:, 0]).outputs
    np.testing.assert_allclose(trial.y[:, 0], y_r + y_f, atol=1e-9 * np.max(np.abs(y_r)))
    np.testing.assert_allclose(trial.e, ref.pos - trial.y)
    # J0 = (1 + GC)⁻¹G from f to y
    J = plant.process_sensitivity(n)
    np.testing.assert_allclose(J.apply(f)[:, 0], y_f, atol=1e-10 * np.max(np.abs(y_f)))


def test_one_plant_drives_trials_and_identification():
    G, C = models()
    plant = ClosedLoop(G, C, force=lambda t, y, v: -0.05 * np.tanh(v / 1e-3), noise_std=1e-7)
    n = 800
    ms = ident.multisine(FS, 2000, 1.0, 200.0, nu=1, periods=2, seed=1)
    frf = ident.estimate_frf(ident.run_experiment(plant, ms, ident.scan(ms.n, FS, [0.05], [0.0])))
    J = milc.BlockToeplitz.from_frf(frf.freqs_full, frf.on_grid(), n, FS)
    ref = milc.reference.point_to_point(0.01, 0.3, 0.1, n, FS)

    def psi(r):
        b = milc.BasisBuilder(r, shift=0.5)
        return b.add("m", x="acc_x").add("kv", x="vel_x").add("fc", x="sign(vel_x)").build()

    h = milc.run_trials(plant, milc.BasisILC(J, We=1e8, Wf=1e-6), psi, [ref] * 5, progress=False)
    assert h.max_abs_error[-1, 0] < h.max_abs_error[0, 0] / 20
    th = h.named_theta()
    assert abs(th["m"] / 2.0 - 1) < 0.05


def test_closed_loop_rejects_what_it_cannot_run():
    G, C = models()
    with pytest.raises(ValueError, match="strictly proper"):
        ClosedLoop(control.ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 1 / FS), C)
    with pytest.raises(ValueError, match="C: expected a controller from 1 errors to 1 commands"):
        ClosedLoop(G, control.append(C, C))
    with pytest.raises(ValueError, match="unstable"):
        ClosedLoop(G, -C)
    with pytest.raises(ValueError, match="continuous"):
        ClosedLoop(control.tf([1.0], [1.0, 1.0]), C)
    with pytest.raises(ValueError, match="force: expected 1 finite values"):
        ClosedLoop(G, C, force=lambda t, y, v: np.zeros(2)).run(Reference.constant([0.0], 10, FS))
    with pytest.raises(TypeError, match="Reference.from_samples"):
        ClosedLoop(G, C).run(np.zeros((10, 1)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reference: expected 1 channels"):
        ClosedLoop(G, C).run(Reference.constant([0.0, 0.0], 10, FS))


def test_the_wire_bonder_is_a_plant():
    assert isinstance(milc.wirebonder.WireBonder(), Plant)
