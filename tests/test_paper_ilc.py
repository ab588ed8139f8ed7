"""The paper's findings on the virtual wire bonder: App. B, III.7–III.8, V.2, III.A.

Every trial uses the half-sample time-delay compensation of the basis (``shift=0.5``): a
zero-order hold delays the applied force by half a sample on average, and without it the
rigid-body feedforward is not exact (the residual error of the exact θ is ~0.75 µm in X
against ~0.002 µm with the shift).
"""

from __future__ import annotations

import numpy as np
import pytest

import milc
from milc import reference as R
from milc import wirebonder as W

N, FS = 3000, 10_000.0
SHIFT = 0.5


def task(wb: W.WireBonder, scale=(1.0, 1.0, 1.0)) -> R.Reference:
    """All three axes move, with different motion and start times (25, 25, 100 m/s² peaks)."""
    return W.paper_task(wb, N, distance=np.multiply(W.PAPER_DISTANCE, scale))


def psi(name, params=None):
    return lambda ref: W.basis(name, ref, params, shift=SHIFT)


@pytest.fixture(scope="module")
def rigid():
    wb = W.WireBonder(fidelity="rigid")
    return wb, wb.process_sensitivity(N)


def test_appendix_b_rigid_psi1_converges_to_the_model(rigid):
    """B.1: We = 1e10, Wf = 1e-10, WΔf = 0, θ0 = 0: errors vanish and θ → the model's."""
    wb, J = rigid
    r = task(wb)
    learner = milc.BasisILC(J, We=1e10, Wf=1e-10)
    h = milc.run_trials(wb, learner, psi("psi1"), [r] * 6, progress=False)
    true = wb.true_theta("psi1")
    assert h.theta.shape == (7, 6)
    rel = np.abs(h.theta[5] / true - 1)  # θ after 5 updates
    assert np.all(rel < 0.01), dict(zip(h.names, rel, strict=True))
    reduction = h.max_abs_error[0] / h.max_abs_error[5]
    assert np.all(reduction >= 100), reduction


def test_extrapolation_basis_ilc_vs_standard_ilc(rigid):
    """III.7–III.8: ±5 % setpoint changes keep basis-ILC errors small; standard ILC's grow."""
    wb, J = rigid
    r = task(wb)
    r_new = task(wb, scale=(1.05, 0.95, 1.05))
    basis_learner = milc.BasisILC(J, We=1e10, Wf=1e-10)
    hb = milc.run_trials(wb, basis_learner, psi("psi1"), [r] * 6 + [r_new], progress=False)
    converged, changed = hb.max_abs_error[5], hb.max_abs_error[6]
    assert np.all(changed[:2] <= 2 * converged[:2]), (converged, changed)

    # σ̄(J) ≈ 3.6e-4 m/N: Wf ≈ 1e-9·σ̄² lets standard ILC learn the repeated task to ~nm
    std = milc.NormOptimalILC(J, We=1.0, Wf=1e-16, tol=1e-10)
    hs = milc.run_trials(wb, std, None, [r] * 6 + [r_new], progress=False)
    conv_s, changed_s = hs.max_abs_error[5], hs.max_abs_error[6]
    assert np.all(conv_s[:2] < 0.05 * hs.max_abs_error[0, :2])  # it did learn the task
    assert np.all(changed_s[:2] >= 5 * conv_s[:2]), (conv_s, changed_s)
    # and basis ILC extrapolates far better than standard ILC on the changed task
    assert np.all(changed[:2] < changed_s[:2])


def test_persistence_of_excitation_lost_with_proportional_accelerations():
    """V.2, Table V.1: r̈y = c·r̈γ makes the Y/Z columns of Ψl nearly dependent."""
    wb = W.WireBonder(fidelity="rigid", input="current")
    J = wb.process_sensitivity(N)
    z0 = wb.equilibrium_z()
    rx = R.point_to_point(0.003, 0.03, 0.02, N, FS)
    ry = R.point_to_point(0.004, 0.035, 0.03, N, FS)
    prop = W.proportional_yz(rx, ry, c=0.5, l=wb.params.l, z_initial=z0)
    free = task(wb)
    ilc = milc.BasisILC(J, We=1e10, Wf=0.0)

    def normalised(b: milc.Basis) -> milc.Basis:
        # θ in units that make every column of unit RMS, like the paper's normalised signals
        rms = np.sqrt(np.mean(b.columns**2, axis=(0, 1)))
        return milc.Basis(b.columns / rms, b.names)

    a_prop = ilc.analyze(normalised(W.basis("psi_l", prop, shift=SHIFT)))
    a_free = ilc.analyze(normalised(W.basis("psi_l", free, shift=SHIFT)))
    assert a_prop.cond >= 1000 * a_free.cond, (a_prop.cond, a_free.cond)
    # in SI units of θ too, though there the column scales already dominate cond(A)
    si_prop = ilc.analyze(W.basis("psi_l", prop, shift=SHIFT))
    si_free = ilc.analyze(W.basis("psi_l", free, shift=SHIFT))
    assert si_prop.cond >= 100 * si_free.cond, (si_prop.cond, si_free.cond)
    flat = {nm for group in a_prop.dependent for nm in group}
    assert any("Ky" in nm for nm in flat) and any("Kz" in nm for nm in flat), a_prop.dependent
    assert si_prop.dependent == a_prop.dependent
    assert not a_free.dependent


def test_siso_structure_learns_two_values_for_shared_parameters():
    """III.A: on the realistic plant the SISO basis underfits and learns different values for
    the parameter it repeats in the Y and Z rows; Ψ1 shares the column, so it learns one."""
    wb = W.WireBonder(fidelity="realistic", seed=1)
    J = wb.process_sensitivity(N)
    r = task(wb)
    e0 = np.abs(wb.run(r, np.zeros((N, 3))).e).max(axis=0)
    wb = W.WireBonder(fidelity="realistic", seed=1)
    learner = milc.BasisILC(J, We=1.0 / e0**2, Wf=1e-10)
    h = milc.run_trials(wb, learner, psi("siso"), [r] * 6, progress=False)
    th = dict(zip(h.names, h.theta[-1], strict=True))
    gaps = [
        abs(th[f"{p}[y]"] - th[f"{p}[z]"]) / max(abs(th[f"{p}[y]"]), abs(th[f"{p}[z]"]))
        for p in ("m3*b32y", "m3*b32z")
    ]
    assert max(gaps) > 0.05, (th, gaps)
    b1 = W.basis("psi1", r)
    assert b1.names.count("m3*b32y") == 1 and b1.names.count("m3*b32z") == 1
    # the shared column really drives both rows in Ψ1
    k = b1.names.index("m3*b32y")
    assert np.abs(b1.columns[:, 1, k]).max() > 0 and np.abs(b1.columns[:, 2, k]).max() > 0
