"""Basis selection: recovery of a known sparse feedforward, a dense NumPy transcription of the
greedy step, the result's use by the learning law, and bad inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import dense
import milc
from milc import families
from milc import reference as R

N = 500
FS = 1e4


def _J() -> milc.BlockToeplitz:
    """A coupled two-axis process sensitivity: first-order lags and a weak cross term."""
    k = np.arange(1, 40)
    m = np.zeros((2, 2, k.size))
    m[0, 0] = 0.6**k
    m[1, 1] = 0.4 * 0.7**k
    m[0, 1] = 0.05 * 0.5**k
    return milc.BlockToeplitz(m, N)


LIB = milc.candidate_library(["x", "y"])
TRUE = {"x:acc_x": 2.0, "y:acc_y": 1.5, "y:sign(vel_y)": 10.0, "x:acc_y": 0.3, "y:pos_y": 4e4}


def _ref(dx: float, dy: float, T: float) -> R.Reference:
    return R.point_to_point([dx, dy], [T, 0.8 * T], [0.004, 0.006], N, FS, names=["x", "y"])


def _trial(
    J: milc.BlockToeplitz, r: R.Reference, noise: float = 0.0, seed: int = 0
) -> tuple[R.Reference, np.ndarray, np.ndarray]:
    """The error of a feedforward-free trial whose exact feedforward is TRUE on LIB."""
    f_true = LIB.evaluate(r).select(list(TRUE)).feedforward(list(TRUE.values()))
    e = J.apply(f_true)
    if noise:
        e = e + noise * np.std(e, axis=0) * np.random.default_rng(seed).standard_normal(e.shape)
    return r, np.zeros((N, 2)), e


TRAIN = [_ref(0.01, 0.004, 0.02), _ref(-0.006, 0.008, 0.03)]
VALID = [_ref(0.012, -0.005, 0.025)]


def test_recovers_a_sparse_feedforward_noise_free() -> None:
    J = _J()
    sel = milc.select_basis(J, LIB, [_trial(J, r) for r in TRAIN], [_trial(J, r) for r in VALID])
    assert set(sel.names) == set(TRUE)
    np.testing.assert_allclose(
        [sel.theta.values[sel.names.index(k)] for k in TRUE], list(TRUE.values()), rtol=1e-6
    )
    assert sel.validation_error < 1e-8 * sel.baseline
    assert all(s.kept for s in sel.steps[: len(TRUE)])
    assert sel.candidates == LIB.ntheta == 42


def test_recovers_a_sparse_feedforward_with_noise() -> None:
    """Measurement noise of 3 % of each axis' error rms (white, per sample)."""
    J = _J()
    train = [_trial(J, r, 0.03, seed=j) for j, r in enumerate(TRAIN)]
    sel = milc.select_basis(J, LIB, train, [_trial(J, r, 0.03, seed=9) for r in VALID])
    assert set(sel.names) == set(TRUE)
    np.testing.assert_allclose(
        [sel.theta.values[sel.names.index(k)] for k in TRUE], list(TRUE.values()), rtol=0.05
    )


def _dense_path(
    J: milc.BlockToeplitz,
    lib: milc.BasisSpec,
    train: list[tuple[R.Reference, np.ndarray, np.ndarray]],
    validate: list[tuple[R.Reference, np.ndarray, np.ndarray]],
    We: object,
    Wf: object,
    **settings: float,
) -> tuple[list[tuple[int, list[int], float, float]], int]:
    """The selection written from the equations with dense matrices (tests/dense.py)."""
    Jd = J.to_dense()

    def stack(trials, wf):
        psis = [lib.evaluate(r).lifted() for r, _, _ in trials]
        fs, es = [t[1] for t in trials], [t[2] for t in trials]
        return dense.selection_stack(Jd, psis, fs, es, We, wf)

    G, y = stack(train, Wf)
    Gv, yv = stack(validate, None)
    return dense.forward_backward_path(G, y, Gv, yv, **settings)


def _check_path(sel: milc.Selection, lib: milc.BasisSpec, steps, best_at: int) -> None:
    names = lib.names
    assert [s.name for s in sel.steps] == [names[k] for k, *_ in steps]
    assert [s.removed for s in sel.steps] == [tuple(names[i] for i in r) for _, r, *_ in steps]
    np.testing.assert_allclose([s.train_error for s in sel.steps], [t for *_, t, _ in steps],
                               rtol=1e-7)  # fmt: skip
    np.testing.assert_allclose([s.validation_error for s in sel.steps], [v for *_, v in steps],
                               rtol=1e-6)  # fmt: skip
    assert [s.kept for s in sel.steps] == [i < best_at for i in range(len(steps))]


def test_greedy_steps_match_a_dense_transcription() -> None:
    n = 80
    J = milc.BlockToeplitz(np.stack([[0.5 ** np.arange(1, 20)]]), n)
    lib = milc.candidate_library(["x"], powers=(1, 2))
    rng = np.random.default_rng(3)
    refs = [R.point_to_point(d, 0.004, 0.001, n, FS) for d in (0.01, -0.02, 0.015)]
    data = [(r, 0.1 * rng.standard_normal((n, 1)), rng.standard_normal((n, 1))) for r in refs]
    we = 0.5 + rng.random((n, 1))
    settings = dict(tol=0.0, patience=99, max_terms=4)
    sel = milc.select_basis(J, lib, data[:2], data[2:], We=we, Wf=1e-3, **settings)
    steps, best_at = _dense_path(J, lib, data[:2], data[2:], we, 1e-3, rtol=1e-8, **settings)
    _check_path(sel, lib, steps, best_at)
    assert len(sel.steps) == 4
    # the validation error is that of the training fit on the held-out trial
    Jd = J.to_dense()
    r, f, e = data[2]
    v = np.sqrt(milc.lift(we)) * (milc.lift(e) + Jd @ milc.lift(f))
    th = np.asarray(sel.theta.values)
    pv = np.sqrt(milc.lift(we))[:, None] * (Jd @ lib.evaluate(r).select(list(sel.names)).lifted())
    np.testing.assert_allclose(np.linalg.norm(v - pv @ th), sel.validation_error, rtol=1e-8)
    # cond(A) of the column-scaled A = Ψᵀ(JᵀWeJ + Wf)Ψ of the first two columns
    names = [s.name for s in sel.steps]
    G = np.vstack(
        [
            np.vstack(
                [
                    np.sqrt(milc.lift(we))[:, None]
                    * (Jd @ lib.evaluate(rr).select(names[:2]).lifted()),
                    np.sqrt(1e-3) * lib.evaluate(rr).select(names[:2]).lifted(),
                ]
            )
            for rr, _, _ in data[:2]
        ]
    )
    A = G.T @ G
    d = 1 / np.sqrt(np.diag(A))
    np.testing.assert_allclose(sel.steps[1].cond, np.linalg.cond(d[:, None] * A * d), rtol=1e-6)


def test_removals_match_a_dense_transcription() -> None:
    """A family member whose path removes proxies, with a per-sample We and a per-channel
    Wf: every step, removal, training and validation error as the dense brute force."""
    p = families.selection_problem(100, axes=2, terms=4, candidates=38, noise=1e-3, n=150)
    rng = np.random.default_rng(2)
    we = p.We * (0.5 + rng.random((p.J.n, p.J.ny)))
    wf = np.array([1e-9, 3e-9])
    sel = milc.select_basis(p.J, p.candidates, p.train, p.validate, We=we, Wf=wf)
    steps, best_at = _dense_path(p.J, p.candidates, list(p.train), list(p.validate), we, wf,
                                 tol=1e-2, patience=3, rtol=1e-8, max_terms=38)  # fmt: skip
    assert any(s.removed for s in sel.steps)
    _check_path(sel, p.candidates, steps, best_at)


def test_an_early_proxy_leaves_when_later_columns_make_it_redundant() -> None:
    """Two axes, 4 true terms of 38 candidates, 1e-3 relative noise: the second step takes
    y:acc_y*pos_y, a proxy for terms that enter later; once they are in it is removed, and
    the selection is the truth, its held-out error the oracle's. Kept (as a greedy prefix
    keeps it), the proxy more than doubles the held-out error."""
    p = families.selection_problem(100, axes=2, terms=4, candidates=38, noise=1e-3)
    sel = milc.select_basis(p.J, p.candidates, p.train, p.validate, We=p.We)
    proxy = "y:acc_y*pos_y"
    assert proxy not in p.truth.names and sel.steps[1].name == proxy
    assert any(proxy in s.removed for s in sel.steps if s.kept)
    assert set(sel.names) == set(p.truth.names)
    oracle = p.held_out_error(p.oracle())
    assert p.held_out_error(sel.theta) < 1.05 * oracle
    assert p.held_out_error(p.fit([*p.truth.names, proxy])) > 2 * oracle
    assert f"− {proxy}" in sel.table()


@pytest.mark.parametrize("seed", range(8))
def test_on_the_family_every_true_term_few_spurious_near_the_oracle(seed: int) -> None:
    """Over two noise realisations of a member of milc.families.selection_problem (2–3
    axes, 3–6 true terms, 20–60 candidates, noise 0–1e-2): every true term kept, at most
    two spurious, and the mean held-out error within 2× the oracle's (the true terms fitted
    by weighted least squares on the same trials); noise-free, the truth to rounding."""
    errs, oracle = [], []
    for q in range(2):
        p = families.selection_problem(seed, realisation=q, n=300)
        sel = milc.select_basis(p.J, p.candidates, p.train, p.validate, We=p.We)
        assert set(p.truth.names) <= set(sel.names)
        assert len(set(sel.names) - set(p.truth.names)) <= 2
        errs.append(p.held_out_error(sel.theta))
        oracle.append(p.held_out_error(p.oracle()))
    if p.noise == 0:
        assert max(errs) <= 1e-9 * p.held_out_error(None)
    else:
        assert np.mean(errs) <= 2 * np.mean(oracle)


def test_dependent_candidates_are_reported_and_skipped() -> None:
    J = _J()
    lib = milc.BasisSpec(
        rows=("x", "y"),
        columns=(
            ("m", (("x", "acc_x"),)),
            ("m2", (("x", "2*acc_x"),)),
            ("kz", (("y", "vel_y"),)),
            ("still", (("x", "vel_z"),)),
        ),
        channels=("x", "y", "z"),
    )
    r = R.point_to_point([0.01, 0.004, 0.0], 0.02, 0.004, N, FS)
    r2 = R.point_to_point([-0.01, 0.006, 0.0], 0.03, 0.004, N, FS)

    def trial(r: R.Reference) -> tuple[R.Reference, np.ndarray, np.ndarray]:
        return r, np.zeros((N, 2)), J.apply(lib.evaluate(r).feedforward([1.0, 0.0, 0.5, 0.0]))

    sel = milc.select_basis(J, lib, [trial(r)], [trial(r2)])
    assert sel.names == ("m", "kz")
    assert sel.unexcited == ("still",)
    assert sel.steps[1].dependent == ("m2",)
    assert "m2" not in [s.name for s in sel.steps]


def test_selected_spec_drives_the_learning_law() -> None:
    J = _J()
    sel = milc.select_basis(J, LIB, [_trial(J, r) for r in TRAIN], [_trial(J, r) for r in VALID])
    assert "y:sign(vel_y)" in sel.table() and "kept" in sel.table()
    with pytest.raises(dataclasses.FrozenInstanceError):
        sel.baseline = 0.0  # type: ignore[misc]
    r, f, e = _trial(J, VALID[0])
    basis = sel.spec.evaluate(r)
    theta = milc.BasisILC(J, We=1.0, Wf=1e-14).update(np.zeros(basis.ntheta), e, basis)
    np.testing.assert_allclose(theta, sel.theta.values, rtol=1e-6)
    assert milc.BasisSpec.from_dict(sel.spec.to_dict()) == sel.spec


def test_trial_history_is_accepted() -> None:
    J = _J()
    data = [_trial(J, r) for r in TRAIN]
    hist = milc.TrialHistory(
        theta=None, names=None, f=np.stack([d[1] for d in data]),
        e=np.stack([d[2] for d in data]), y=None, max_abs_error=np.zeros((2, 2)),
        rms_error=np.zeros((2, 2)), references=tuple(d[0] for d in data),
    )  # fmt: skip
    sel = milc.select_basis(J, LIB, hist, [_trial(J, r) for r in VALID])
    assert set(sel.names) == set(TRUE)


def test_candidate_library_contents() -> None:
    lib = milc.candidate_library(["x", "y", "z"])
    assert lib.ntheta == 105
    names = set(lib.names)
    for t in (
        "z:snap_x",
        "x:pos_y^3",
        "y:pos_x*pos_z",
        "z:acc_x*pos_y",
        "x:acc_z*pos_z",
        "y:sign(vel_y)",
        "x:1",
    ):
        assert t in names
    small = milc.candidate_library(
        ["x"], ["fx"], powers=(1,), snap=False, cross=False, acc_pos=False
    )
    assert small.rows == ("fx",)
    assert small.names == (
        "fx:vel_x",
        "fx:acc_x",
        "fx:jerk_x",
        "fx:pos_x",
        "fx:sign(vel_x)",
        "fx:1",
    )


def test_bad_inputs() -> None:
    J = _J()
    train = [_trial(J, r) for r in TRAIN]
    valid = [_trial(J, r) for r in VALID]
    with pytest.raises(ValueError, match="channels: expected at least one name"):
        milc.candidate_library([])
    with pytest.raises(ValueError, match="channels: expected distinct names"):
        milc.candidate_library(["x", "x"])
    with pytest.raises(ValueError, match="rows: expected 2 names"):
        milc.candidate_library(["x", "y"], ["fx"])
    with pytest.raises(ValueError, match=r"powers\[1\]"):
        milc.candidate_library(["x"], powers=(1, 0))
    with pytest.raises(ValueError, match="columns: expected at least one column"):
        milc.BasisSpec(rows=("x", "y"), columns=())
    with pytest.raises(ValueError, match="columns: expected distinct names"):
        milc.BasisSpec(rows=("x",), columns=(("a", (("x", "acc_x"),)), ("a", (("x", "vel_x"),))))
    with pytest.raises(TypeError, match="J: expected a milc.BlockToeplitz"):
        milc.select_basis(J.to_dense(), LIB, train, valid)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="candidates: expected a milc.BasisSpec"):
        milc.select_basis(J, ["x:acc_x"], train, valid)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="candidates: 1 rows"):
        milc.select_basis(J, milc.candidate_library(["x"]), train, valid)
    with pytest.raises(ValueError, match="train: expected at least one trial"):
        milc.select_basis(J, LIB, [], valid)
    empty = milc.TrialHistory(
        theta=None, names=None, f=np.zeros((0, N, 2)), e=np.zeros((0, N, 2)), y=None,
        max_abs_error=np.zeros((0, 2)), rms_error=np.zeros((0, 2)), references=(),
    )  # fmt: skip
    with pytest.raises(ValueError, match="train: expected at least one trial"):
        milc.select_basis(J, LIB, empty, valid)
    with pytest.raises(TypeError, match="validate: expected a milc.TrialHistory"):
        milc.select_basis(J, LIB, train, None)
    with pytest.raises(TypeError, match=r"train\[0\]: expected a tuple"):
        milc.select_basis(J, LIB, [train[0][:2]], valid)
    r, f, e = train[0]
    with pytest.raises(ValueError, match=r"train\[0\]\.e"):
        milc.select_basis(J, LIB, [(r, f, e[:, :1])], valid)
    with pytest.raises(ValueError, match=r"validate\[0\]\.f"):
        milc.select_basis(J, LIB, train, [(r, f[:-1], e)])
    short = R.point_to_point([0.01, 0.0], 0.01, 0.0, N - 1, FS, names=["x", "y"])
    with pytest.raises(ValueError, match=r"train\[0\]: reference has n = 499"):
        milc.select_basis(J, LIB, [(short, f, e)], valid)
    with pytest.raises(TypeError, match=r"train\[0\]: expected a milc.reference.Reference"):
        milc.select_basis(J, LIB, [(None, f, e)], valid)
    with pytest.raises(ValueError, match="We: expected a scalar"):
        milc.select_basis(J, LIB, train, valid, We=np.ones(3))
    with pytest.raises(ValueError, match="Wf: weights must be finite and >= 0"):
        milc.select_basis(J, LIB, train, valid, Wf=-1.0)
    with pytest.raises(ValueError, match="max_terms"):
        milc.select_basis(J, LIB, train, valid, max_terms=0)
    with pytest.raises(TypeError, match="patience"):
        milc.select_basis(J, LIB, train, valid, patience=True)
    with pytest.raises(ValueError, match=r"tol: expected a finite value in \[0, 1\)"):
        milc.select_basis(J, LIB, train, valid, tol=2.0)
    with pytest.raises(ValueError, match="no candidate lowers the validation error"):
        milc.select_basis(J, LIB, train, [(r, f, np.zeros_like(e))])
