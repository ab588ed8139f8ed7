"""Honest solves of standard norm-optimal ILC (II.6): scale invariance, singularity, CG's
fallback to the dense solver, recycling across trials, and a SolveInfo that tells the truth."""

from __future__ import annotations

import pickle
import queue

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
import scipy.sparse.linalg

import dense as ref
import milc

RTOL = 1e-9


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def decaying(rng, n_lags=15, coupling=0.3):
    k = np.arange(n_lags)
    m = rng.standard_normal((3, 3, n_lags)) * np.exp(-k / 4.0)
    m *= np.where(np.eye(3, dtype=bool), 1.0, coupling)[:, :, None]
    return m


def sigma_max(J) -> float:
    """σ̄(J) by ARPACK on the matrix-free operator (a dense SVD is slow on a shared machine)."""
    op = J.aslinearoperator()
    v0 = np.ones(min(op.shape))
    return float(scipy.sparse.linalg.svds(op, k=1, v0=v0, return_singular_vectors=False)[0])


def reference(J, We, Wf, Wdf, f, e):
    n = J.n
    Jd = J.to_dense()
    Wem, Wfm, Wdfm = (ref.weight_matrix(w, n, c) for w, c in ((We, J.ny), (Wf, J.nu), (Wdf, J.nu)))
    want = ref.norm_optimal_update(Jd, Wem, Wfm, Wdfm, ref.lift(f), ref.lift(e))
    return ref.unlift(want, J.nu)


def true_residual(J, We, Wf, Wdf, f, e, out) -> float:
    """‖b − KΔ‖/‖b‖ of the increment system, dense."""
    n = J.n
    Jd = J.to_dense()
    Wem, Wfm, Wdfm = (ref.weight_matrix(w, n, c) for w, c in ((We, J.ny), (Wf, J.nu), (Wdf, J.nu)))
    K = Jd.T @ Wem @ Jd + Wfm + Wdfm
    b = Jd.T @ Wem @ ref.lift(e) - Wfm @ ref.lift(f)
    return float(np.linalg.norm(b - K @ (ref.lift(out) - ref.lift(f))) / np.linalg.norm(b))


@pytest.mark.parametrize("method", ["dense", "cg", "auto"])
@pytest.mark.parametrize("w", [1e-170, 1e-300, 1e200, 1e300])
def test_weights_of_any_scale_give_the_update_of_the_scaled_problem(method, w):
    rng = np.random.default_rng(1)
    n = 60
    J = milc.BlockToeplitz(decaying(rng), n, -3)
    f, e = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    we, wf = np.array([1.0, 2.0, 0.5]), 1e-2 * rng.uniform(0.5, 1.5, (n, 3))
    want = reference(J, we, wf, 0.1, f, e)
    nilc = milc.NormOptimalILC(J, w * we, w * wf, w * 0.1, method=method, tol=1e-12)
    got = nilc.update(f, e)
    info = nilc.info
    assert rel(got, want) <= RTOL, info
    assert info.converged and 0.0 < info.residual <= 1e-12
    assert not np.array_equal(got, f)


@pytest.mark.parametrize("method", ["dense", "cg"])
@pytest.mark.parametrize("s", [1e-300, 1e250])
def test_signals_of_any_scale_give_a_scaled_update(method, s):
    rng = np.random.default_rng(2)
    n = 50
    J = milc.BlockToeplitz(decaying(rng), n)
    f, e = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    nilc = milc.NormOptimalILC(J, 1.0, 1e-3, 0.0, method=method, tol=1e-12)
    want = nilc.update(f, e)
    got = nilc.update(s * f, s * e)
    assert rel(got / s, want) <= RTOL
    assert nilc.info.converged and nilc.info.residual > 0.0


def test_an_update_that_overflows_is_an_error_not_inf():
    # a gain of 1e-3 asks for f ≈ 1e3·e: beyond float64 for e = 1e308
    J = milc.BlockToeplitz(np.array([[[1e-3, 5e-4]]]), 8)
    with pytest.raises(ValueError, match=r"the updated f \(f \+ Δ overflows float64\) is not"):
        milc.NormOptimalILC(J, 1.0, 1e-12).update(np.zeros((8, 1)), np.full((8, 1), 1e308))


@pytest.mark.parametrize("method", ["dense", "cg", "auto"])
def test_zero_leading_coefficient_without_wf_is_singular_for_every_method(method):
    rng = np.random.default_rng(3)
    n = 300
    m = decaying(rng)
    m[:, 1, 0] = 0.0  # input 1: its last sample reaches no output (start = 0)
    J = milc.BlockToeplitz(m, n)
    nilc = milc.NormOptimalILC(J, We=1.0, Wf=0.0, method=method)
    with pytest.raises(milc.ExcitationError, match=r"input channel 1, sample 299 reaches no"):
        nilc.update(np.zeros((n, 3)), rng.standard_normal((n, 3)))
    assert nilc.info is None


def test_a_zero_error_weight_on_the_outputs_a_sample_reaches_is_singular():
    # a pure one-sample delay with We = 0 on the last output sample: input n − 2 reaches
    # only that sample, input n − 1 none
    n = 20
    J = milc.BlockToeplitz(np.array([[[0.0, 1.0]]]), n)
    we = np.ones((n, 1))
    we[-1] = 0.0
    with pytest.raises(milc.ExcitationError, match=r"sample 18 .*\(2 such input samples\)"):
        milc.NormOptimalILC(J, We=we, method="cg").update(np.zeros((n, 1)), np.ones((n, 1)))


@pytest.mark.parametrize("method", ["cg", "dense"])
def test_numerically_singular_k_raises_excitation_error(method):
    """Wf = 0 and a very smooth response: every input sample reaches an output, but JᵀJ is
    singular to working precision. CG cannot solve it and falls back to dense, which raises."""
    n = 200
    k = np.arange(60)
    h = np.exp(-0.5 * ((k - 30) / 8.0) ** 2)
    J = milc.BlockToeplitz(h[None, None, :], n, -30)
    nilc = milc.NormOptimalILC(J, We=1.0, Wf=0.0, method=method, tol=1e-10)
    rng = np.random.default_rng(4)
    with pytest.raises(milc.ExcitationError, match="singular to working precision"):
        nilc.update(np.zeros((n, 1)), rng.standard_normal((n, 1)))


def structureless(rng, n, coupling=0.3):
    m = rng.standard_normal((3, 3, n)) * (1 + np.arange(n) / 20.0) ** -0.5
    return m * np.where(np.eye(3, dtype=bool), 1.0, coupling)[:, :, None]


def test_cg_on_a_structureless_operator_falls_back_to_dense_and_says_so():
    rng = np.random.default_rng(5)
    n = 300
    m = structureless(rng, n)
    J = milc.BlockToeplitz(m, n)
    wf = 1e-6 * sigma_max(J) ** 2
    nilc = milc.NormOptimalILC(J, 1.0, wf, 0.0, method="cg", tol=1e-10)
    f, e = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    got = nilc.update(f, e)
    info = nilc.info
    assert info.method == "dense" and info.iterations > 0, info
    assert info.fallback.startswith("cg stopped at relative residual")
    assert info.converged and info.residual <= 1e-10
    assert rel(got, reference(J, 1.0, wf, 0.0, f, e)) <= RTOL
    assert true_residual(J, 1.0, wf, 0.0, f, e, got) <= 1e-9
    # the next trial uses the cached factor directly
    f2, e2 = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    got2 = nilc.update(f2, e2)
    assert nilc.info.method == "dense" and nilc.info.iterations == 0
    assert "cached" in nilc.info.fallback
    assert rel(got2, reference(J, 1.0, wf, 0.0, f2, e2)) <= RTOL


def test_cg_that_cannot_converge_and_cannot_fall_back_raises_with_the_residual():
    # nu·n = 12 000: the dense K would need 1.07 GiB, over a 1 GiB limit; the probe of
    # analyze() says so before any trial, the update the same
    rng = np.random.default_rng(6)
    n = 12_000
    h = rng.standard_normal(n) * (1 + np.arange(n) / 20.0) ** -0.5
    J = milc.BlockToeplitz(h[None, None, :], n)
    nilc = milc.NormOptimalILC(
        J, 1.0, 1e-8, method="cg", tol=1e-12, maxiter=40, max_dense_bytes=2**30
    )
    want = (
        r"cg stopped at relative residual \S+ > tol = 1\.0e-12 after 40 iterations: maxiter = "
        r"40 reached; the dense fallback needs 1\.1 GiB, over the dense limit \(max_dense_bytes "
        r"= 1\.0 GiB; pass a larger max_dense_bytes\); give J a state-space realisation \(J "
        r"from ClosedLoop\.process_sensitivity or BlockToeplitz\.from_lti, or BlockToeplitz"
        r"\(\.\.\., realization=\(A, B, C, D\)\)\), or raise Wf, tol or maxiter"
    )
    with pytest.raises(milc.ExcitationError, match=want):
        nilc.analyze()
    with pytest.raises(milc.ExcitationError, match=want):
        nilc.update(np.zeros((n, 1)), rng.standard_normal((n, 1)))
    assert nilc.info is None


def _meminfo(field: str) -> int:
    with open("/proc/meminfo") as fh:
        line = next(ln for ln in fh if ln.startswith(field))
    return int(line.split()[1]) * 1024


@pytest.mark.skipif(not __import__("os").path.exists("/proc/meminfo"), reason="Linux only")
def test_the_default_dense_limit_is_the_memory_available_and_says_how_to_raise_it():
    # a K larger than the machine's memory: no fallback, and the message names the memory
    # available (not a fixed 1 GiB) and the option that raises the limit
    n = int(np.sqrt(2 * _meminfo("MemTotal:") / 8)) + 1
    h = np.random.default_rng(13).standard_normal(200)
    J = milc.BlockToeplitz(h[None, None, :], n)
    nilc = milc.NormOptimalILC(J, 1.0, 1e-12, method="cg", tol=1e-14, maxiter=1)
    with pytest.raises(
        milc.ExcitationError,
        match=r"the dense fallback needs \S+ GiB, over the dense limit \(the memory available "
        r"now, \S+ [GMT]iB; pass max_dense_bytes to allow more\)",
    ):
        nilc.analyze()


def test_method_dense_beyond_max_dense_bytes_is_a_memory_error_naming_the_option():
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 20), 300)
    nilc = milc.NormOptimalILC(J, 1.0, 1e-6, method="dense", max_dense_bytes=10**5)
    with pytest.raises(
        MemoryError,
        match=r"the dense K = JᵀWeJ \+ Wf \+ WΔf: needs 703\.1 KiB of memory \(.*; over the "
        r"dense limit, max_dense_bytes = 97\.7 KiB; pass a larger max_dense_bytes\)",
    ):
        nilc.update(np.zeros((300, 1)), np.ones((300, 1)))
    ok = milc.NormOptimalILC(J, 1.0, 1e-6, method="dense", max_dense_bytes=300 * 300 * 8)
    ok.update(np.zeros((300, 1)), np.ones((300, 1)))
    assert ok.info.method == "dense" and ok.info.converged
    with pytest.raises(ValueError, match="max_dense_bytes"):
        milc.NormOptimalILC(J, max_dense_bytes=-1)
    with pytest.raises(TypeError, match="max_dense_bytes"):
        milc.NormOptimalILC(J, max_dense_bytes=1.5)


def lightly_damped(n, rng, modes=4):
    """3×3 sum of lightly damped discrete modes (poles at radius 0.995–0.999)."""
    k = np.arange(n)
    m = np.zeros((3, 3, n))
    for i in range(3):
        for j in range(3):
            for _ in range(modes):
                r, w = rng.uniform(0.995, 0.999), rng.uniform(0.02, 2.5)
                m[i, j] += (1.0 if i == j else 0.1) * rng.uniform(0.2, 1) * r**k * np.sin(w * k)
    return m


def test_later_solves_recycle_the_first_krylov_space_and_stay_exact():
    # n = 800 with Wf = 1e-4·σ̄²: CG needs ~30 iterations, far below what the dense solve
    # costs on two cores
    rng = np.random.default_rng(7)
    n = 800
    J = milc.BlockToeplitz(lightly_damped(n, rng), n)
    Jd = J.to_dense()
    wf = 1e-4 * sigma_max(J) ** 2
    K = Jd.T @ Jd + wf * np.eye(3 * n)
    K_factor = scipy.linalg.cho_factor(K)
    nilc = milc.NormOptimalILC(J, 1.0, wf, 0.0, method="cg", tol=1e-11)
    assert nilc.recycled_dim == 0
    its = []
    for trial in range(3):
        f, e = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
        got = nilc.update(f, e)
        info = nilc.info
        assert info.method == "cg" and info.converged and info.fallback is None, info
        b = Jd.T @ ref.lift(e) - wf * ref.lift(f)
        delta = scipy.linalg.cho_solve(K_factor, b)
        assert rel(ref.lift(got) - ref.lift(f), delta) <= 1e-8
        assert rel(got, ref.unlift(ref.lift(f) + delta, 3)) <= RTOL
        # the reported residual is the true one
        res = np.linalg.norm(b - K @ (ref.lift(got) - ref.lift(f))) / np.linalg.norm(b)
        assert res == pytest.approx(info.residual, rel=0.05, abs=1e-14)
        assert info.deflation == (0 if trial == 0 else nilc.recycled_dim)
        its.append(info.iterations)
    assert nilc.recycled_dim > 0
    assert max(its[1:]) < 0.6 * its[0], its


def ringing_modes(n, rng, ny=3, nu=3, modes=10, fs=10_000.0):
    """ny×nu blocks of `modes` modes with 0.5–2 % damping over 20 Hz–3 kHz (zero-order-hold
    discretised), 10 % coupling and a 1e-6 noise floor: the slowest ring for ~1.6 s, far
    longer than the trial."""
    impulse = np.zeros(n)
    impulse[0] = 1.0
    m = np.zeros((ny, nu, n))
    for i in range(ny):
        for j in range(nu):
            fn = np.exp(rng.uniform(np.log(20.0), np.log(3000.0), modes))
            zeta = rng.uniform(0.005, 0.02, modes)
            amp = rng.uniform(0.2, 1.0, modes)
            if i != j:
                amp *= 0.1 * rng.choice([-1.0, 1.0], modes)
            for a, f, z in zip(amp, fn, zeta, strict=True):
                w = 2 * np.pi * f
                num, den, _ = scipy.signal.cont2discrete(([w * w], [1.0, 2 * z * w, w * w]), 1 / fs)
                m[i, j] += a * scipy.signal.lfilter(np.ravel(num), np.ravel(den), impulse)
    return m + 1e-6 * np.abs(m).max() * rng.standard_normal(m.shape)


def test_modes_that_outlast_the_trial_need_tens_of_iterations_not_one_per_state():
    # 3×3 blocks of ten modes: 180 states. A circulant preconditioner needs about one CG
    # iteration per state (170–200 on this family); the causal spectral factor of
    # HᴴWeH + Wf, whose Toeplitz inverse has no start effect, leaves the trial's end effects
    # (35–110 over draws of this family at N = 1000; this draw needs ~85).
    rng = np.random.default_rng(3)
    n = 1000
    J = milc.BlockToeplitz(ringing_modes(n, rng), n)
    wf = 1e-6 * sigma_max(J) ** 2
    Jd = J.to_dense()
    K_factor = scipy.linalg.cho_factor(Jd.T @ Jd + wf * np.eye(3 * n))
    nilc = milc.NormOptimalILC(J, 1.0, wf, 0.0, method="cg", tol=1e-11)
    its = []
    for _ in range(2):
        f, e = 1e-3 * rng.standard_normal((n, 3)), 1e-6 * rng.standard_normal((n, 3))
        got = nilc.update(f, e)
        assert nilc.info.method == "cg" and nilc.info.converged, nilc.info
        delta = scipy.linalg.cho_solve(K_factor, Jd.T @ ref.lift(e) - wf * ref.lift(f))
        assert rel(ref.lift(got) - ref.lift(f), delta) <= 1e-8
        its.append(nilc.info.iterations)
    assert its[0] <= 120 and its[1] <= 35, its


@pytest.mark.parametrize(
    ("ny", "nu", "start"), [(2, 3, 0), (3, 2, -2), (4, 4, -1), (1, 5, 0), (3, 1, 0)]
)
@pytest.mark.parametrize("kind", ["scalar", "channel", "sample"])
def test_cg_with_ringing_modes_matches_the_dense_reference_for_any_shape(ny, nu, start, kind):
    # every block size (the closed-form inverses up to 3×3, elimination above), non-causal
    # operators, and weights that vary over channels or samples (the preconditioner sees
    # their channel means). An over-actuated plant (nu > ny) with a small Wf leaves K close
    # to Wf alone on the inputs J barely sees, and CG there may stall: then the solve must
    # say so and hand over to the dense factor, never return an unconverged answer
    rng = np.random.default_rng(12 + ny * 7 + nu)
    n = 300
    m = ringing_modes(n, rng, ny, nu, modes=3)
    if start:
        m = np.concatenate([0.3 * rng.standard_normal((ny, nu, -start)), m[:, :, :start]], axis=2)
    J = milc.BlockToeplitz(m, n, start=start)
    s2 = sigma_max(J) ** 2
    if kind == "scalar":
        We, Wf = 1.0, 1e-5 * s2
    elif kind == "channel":
        We, Wf = rng.uniform(0.5, 2.0, ny), 1e-5 * s2 * rng.uniform(0.5, 2.0, nu)
    else:
        We = rng.uniform(0.5, 2.0, (n, ny))
        Wf = 1e-5 * s2 * rng.uniform(0.5, 2.0, (n, nu))
    nilc = milc.NormOptimalILC(J, We, Wf, 0.0, method="cg", tol=1e-12)
    f, e = rng.standard_normal((n, nu)), rng.standard_normal((n, ny))
    got = nilc.update(f, e)
    info = nilc.info
    assert info.converged, info
    if ny >= nu:
        assert info.method == "cg" and info.fallback is None, info
    else:
        assert info.method == "cg" or "cg stopped at relative residual" in info.fallback, info
    assert rel(got, reference(J, We, Wf, 0.0, f, e)) <= 1e-9


def test_solve_info_fields_pickle_and_repr():
    info = milc.SolveInfo("dense", 12, 1e-13, True, 0, "cg stopped at ...")
    assert info.fallback == "cg stopped at ..." and info.deflation == 0
    assert pickle.loads(pickle.dumps(info)) == info
    assert "fallback='cg stopped at ...'" not in repr(info)  # Rust-style quoting
    assert 'fallback="cg stopped at ..."' in repr(info)
    plain = milc.SolveInfo("cg", 3, 1e-11, True)
    assert plain.deflation == 0 and plain.fallback is None
    assert repr(plain).endswith("deflation=0, fallback=None)")


def _k_solve(J, We, Wf, Wdf, f, e):
    """Δ = K⁻¹ b with the dense K = JᵀWeJ + Wf + WΔf of the equations (II.6), NumPy."""
    n = J.n
    Jd = J.to_dense()
    Wem, Wfm, Wdfm = (ref.weight_matrix(w, n, c) for w, c in ((We, J.ny), (Wf, J.nu), (Wdf, J.nu)))
    K = Jd.T @ Wem @ Jd + Wfm + Wdfm
    return np.linalg.solve(K, Jd.T @ Wem @ ref.lift(e) - Wfm @ ref.lift(f))


@pytest.mark.parametrize(
    ("ny", "nu", "start", "lags"),
    [(3, 3, 0, 40), (2, 3, -7, 30), (3, 2, 3, 12), (1, 1, -45, 120), (2, 2, -20, 25)],
)
@pytest.mark.parametrize("weights", ["scalar", "channel", "sample"])
def test_the_dense_k_is_the_dense_normal_matrix(ny, nu, start, lags, weights):
    # tol = 0.5: the answer is the factor's solve with no refinement against the matrix-free
    # K, so any error in the formed K (recursion on the Markov parameters for time-constant
    # We, matrix-free columns for per-sample We) shows in it
    rng = np.random.default_rng(11)
    n = 70
    m = rng.standard_normal((ny, nu, lags)) * (1 + np.arange(lags) / 5.0) ** -1
    J = milc.BlockToeplitz(m, n, start)
    We = {
        "scalar": 2.5,
        "channel": rng.uniform(0.2, 3.0, ny),
        "sample": rng.uniform(0.0, 2.0, (n, ny)),
    }[weights]
    Wf = rng.uniform(0.5, 1.5, nu) * 1e-2 if weights == "channel" else 1e-2
    Wdf = rng.uniform(0.0, 0.1, (n, nu))
    f, e = rng.standard_normal((n, nu)), rng.standard_normal((n, ny))
    nilc = milc.NormOptimalILC(J, We, Wf, Wdf, method="dense", tol=0.5)
    got = ref.lift(nilc.update(f, e)) - ref.lift(f)
    assert nilc.info.iterations == 0 and nilc.info.converged
    assert rel(got, _k_solve(J, We, Wf, Wdf, f, e)) <= 1e-10


def _forked_dense_update(J, wf, f, e, queue):
    nilc = milc.NormOptimalILC(J, 1.0, wf, method="dense", tol=0.5)
    queue.put(nilc.update(f, e))


def test_a_forked_child_factors_after_a_parallel_factor_in_the_parent():
    # nu·n = 900: K is factored on every core in a pool milc owns; a child forked after that
    # has the pool's handle but not its threads, and must factor on its own thread. tol = 0.5
    # (no refinement): both answers are the factors' solves, the parallel one and the serial
    import multiprocessing as mp
    import warnings

    rng = np.random.default_rng(12)
    n = 300
    J = milc.BlockToeplitz(structureless(rng, n), n)
    wf = 1e-4 * sigma_max(J) ** 2
    f, e = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    parallel = milc.NormOptimalILC(J, 1.0, wf, method="dense", tol=0.5).update(f, e)
    assert rel(parallel, reference(J, 1.0, wf, 0.0, f, e)) <= RTOL
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # 3.12+: fork of a threaded process
        p = ctx.Process(target=_forked_dense_update, args=(J, wf, f, e, q))
        p.start()
    try:  # read before joining: a child that put a large array waits for it to be read
        serial = q.get(timeout=120)
    except queue.Empty:
        serial = None
    p.join(timeout=10)
    hung = p.is_alive()
    if hung:
        p.kill()
    assert not hung and serial is not None, "the forked child hung in a dense factor"
    assert p.exitcode == 0
    assert rel(serial, parallel) <= 1e-12


# -- stage loops (milc.families): notches at modes, delays, integral action, mixed units ---
def stage_problem(stage, n):
    """J0 (with its realisation), the feedback-only error e0 and We = 1/max|e0|² per axis."""
    J = stage.process_sensitivity(n)
    e0 = stage.plant(friction=False).run(stage.reference(n)).e
    return J, e0, 1.0 / np.abs(e0).max(axis=0) ** 2


def dense_solve_cost_and_gradient(J, We, Wf, e, f):
    """From f_j = 0, e_j = e (WΔf = 0): the dense update f* (II.6, Cholesky of K), and for f
    and f* the cost (II.4) and the gradient ‖JᵀWe(e − Jf) − Wf f‖ / ‖JᵀWe e‖."""
    n = J.n
    Jd = J.to_dense()
    we, wf = (np.diag(ref.weight_matrix(w, n, c)) for w, c in ((We, J.ny), (Wf, J.nu)))
    ev = ref.lift(e)
    b = Jd.T @ (we * ev)
    K = Jd.T @ (we[:, None] * Jd) + np.diag(wf)
    f_star = ref.unlift(scipy.linalg.cho_solve(scipy.linalg.cho_factor(K), b), J.nu)

    def judge(y):
        x = ref.lift(y)
        cost = ref.norm_optimal_cost(Jd, we, wf, 0 * wf, 0 * x, ev, x)
        grad = Jd.T @ (we * (ev - Jd @ x)) - wf * x
        return cost, float(np.linalg.norm(grad) / np.linalg.norm(b))

    return judge(f), judge(f_star)


STAGES = {
    "planar": lambda: milc.families.planar_stage(),
    "planar, delay 2": lambda: milc.families.planar_stage(delay=2),
    "4 axes, delay 2, two modes": lambda: milc.families.draw(7, axes=4, modes=2, delay=2),
    "3 axes, no delay": lambda: milc.families.draw(2, axes=3, delay=0),
}


@pytest.mark.parametrize("wf", [1e-4, 1e-8])
@pytest.mark.parametrize("name", list(STAGES))
def test_stage_loops_solve_exactly_without_the_dense_fallback(name, wf):
    # the problem at a test's size: K of a notched, delayed loop with integral
    # action, We from the feedback-only error; the spectral-factor CG stagnates here (its
    # symbol misses the delay's and the integral action's end effects) and only the dense
    # fallback answered. With the loop's realisation the Riccati sweep solves in one or two
    # iterations, the dense solve forbidden; the cost matches the dense reference's
    stage = STAGES[name]()
    n = 300
    J, e0, we = stage_problem(stage, n)
    nilc = milc.NormOptimalILC(J, we, wf, max_dense_bytes=0)
    assert nilc.resolved_method == "riccati"
    # the probe's right-hand side weighs K's weak directions (Wf alone) as much as its strong
    # ones: pᵀKp there is far below ε·‖K‖·‖p‖², and must not count as a breakdown; its answer
    # is ‖b‖/Wf large, so a sweep leaves round-off that CG removes in a few iterations
    probe = nilc.analyze()
    assert probe.method == "riccati" and probe.converged and probe.iterations <= 5, probe
    f = nilc.update(np.zeros((n, J.nu)), e0)
    info = nilc.info
    assert info.method == "riccati" and info.converged and info.iterations <= 2, info
    (cost, grad), (cost_ref, _) = dense_solve_cost_and_gradient(J, we, wf, e0, f)
    assert abs(cost - cost_ref) <= 1e-9 * cost_ref, (cost, cost_ref)
    assert grad <= 1e-10, grad


def test_markov_parameters_alone_stagnate_in_cg_and_say_so_before_the_first_trial():
    # the same loop without its realisation and without room for the dense K: CG alone
    # cannot reach tol, and analyze() says so (what was reached, how to proceed)
    stage = milc.families.planar_stage(delay=2)
    n = 1000
    J, e0, we = stage_problem(stage, n)
    bare = milc.BlockToeplitz(J.markov, n)
    assert bare.realization is None
    nilc = milc.NormOptimalILC(bare, we, 1e-8, maxiter=300, max_dense_bytes=0)
    assert nilc.resolved_method == "cg"
    with pytest.raises(milc.ExcitationError, match=r"cg stopped .* give J a state-space"):
        nilc.analyze()
    # with it, the CG of method="cg" hands over to the Riccati solver and says why
    cg = milc.NormOptimalILC(J, we, 1e-8, method="cg", max_dense_bytes=0)
    f = cg.update(np.zeros((n, 3)), e0)
    assert cg.info.method == "riccati" and cg.info.converged, cg.info
    assert cg.info.fallback.startswith("cg stopped at relative residual"), cg.info
    assert cg.info.iterations > 100
    # and every later trial goes to the Riccati solver directly
    cg.update(f, e0)
    assert cg.info.method == "riccati" and "cached" in cg.info.fallback, cg.info
    assert cg.info.iterations <= 2


def test_riccati_with_per_sample_weights_and_feedthrough_matches_the_dense_reference():
    # a realisation with D ≠ 0 (h(0) ≠ 0), We, Wf, WΔf varying over the trial
    rng = np.random.default_rng(14)
    n = 150
    sys = scipy.signal.dlti(
        [[0.9, 0.2], [-0.3, 0.7]],
        [[1.0, 0.0], [0.5, 1.0]],
        [[1.0, 0.0], [0.3, 1.0]],
        [[0.2, 0.0], [0.1, 0.4]],
        dt=1e-3,
    )
    J = milc.BlockToeplitz.from_lti(sys, n)
    assert J.realization is not None
    We = rng.uniform(0.5, 2.0, (n, 2))
    Wf = 1e-6 * rng.uniform(0.5, 2.0, (n, 2))
    Wdf = rng.uniform(0.0, 1e-3, (n, 2))
    f, e = rng.standard_normal((n, 2)), rng.standard_normal((n, 2))
    nilc = milc.NormOptimalILC(J, We, Wf, Wdf, method="riccati", tol=1e-12)
    got = nilc.update(f, e)
    assert nilc.info.method == "riccati" and nilc.info.iterations <= 2, nilc.info
    assert rel(got, reference(J, We, Wf, Wdf, f, e)) <= RTOL


def test_a_realisation_is_checked_carried_and_dropped_where_it_no_longer_holds():
    rng = np.random.default_rng(15)
    A = np.array([[0.8, 0.1], [0.0, 0.5]])
    B, C, D = np.array([[1.0], [1.0]]), np.array([[1.0, -0.5]]), np.zeros((1, 1))
    J = milc.BlockToeplitz.from_lti(scipy.signal.dlti(A, B, C, D, dt=1.0), 40)
    real = J.realization
    assert real is not None and real[0].shape == (2, 2) and not real[0].flags.writeable
    # a realisation of another system is refused, naming the first lag that differs
    bad = J.markov.copy()
    bad[0, 0, 3] *= 1.01
    with pytest.raises(ValueError, match=r"h_0,0\(3\) .* it is not a realisation of J"):
        milc.BlockToeplitz(bad, 40, realization=real)
    with pytest.raises(ValueError, match=r"realization B: expected shape \(nx, nu\) = \(2, 2\)"):
        milc.BlockToeplitz(J.markov, 40, realization=(A, B.T, C, D))
    with pytest.raises(TypeError, match="realization: expected a tuple"):
        milc.BlockToeplitz(J.markov, 40, realization=A)
    # pickled with J and with a learner; dropped by block_diagonal (another operator)
    back = pickle.loads(pickle.dumps(J))
    assert all(np.array_equal(a, b) for a, b in zip(back.realization, real, strict=True))
    nilc = pickle.loads(pickle.dumps(milc.NormOptimalILC(J, 1.0, 1e-6, max_dense_bytes=7)))
    assert nilc.resolved_method == "riccati" and nilc.J.realization is not None
    assert J.block_diagonal().realization is None
    # method="riccati" needs one
    with pytest.raises(ValueError, match=r"method=\"riccati\" needs J with a state-space"):
        milc.NormOptimalILC(milc.BlockToeplitz(J.markov, 40), method="riccati")
    f = milc.NormOptimalILC(J, 1.0, 1e-6).update(np.zeros((40, 1)), rng.standard_normal((40, 1)))
    assert np.all(np.isfinite(f))
