"""milc.BlockToeplitz against the dense reference (IV.1)–(IV.2), SciPy and python-control."""

from __future__ import annotations

import pickle
import threading

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

import milc
from dense import lift as ref_lift
from dense import toeplitz_apply, toeplitz_dense

RTOL = 1e-12


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def random_markov(rng, ny, nu, L, decay=None):
    m = rng.standard_normal((ny, nu, L))
    if decay:
        m *= np.exp(-np.arange(L) / decay)
    return m


# -- lifting --------------------------------------------------------------------------------
def test_lift_is_channel_major_and_unlift_inverts_it():
    x = np.arange(12.0).reshape(4, 3)
    v = milc.lift(x)
    np.testing.assert_array_equal(v, ref_lift(x))
    np.testing.assert_array_equal(v[:4], x[:, 0])
    np.testing.assert_array_equal(milc.unlift(v, 3), x)
    with pytest.raises(ValueError, match="multiple of c = 5"):
        milc.unlift(v, 5)
    with pytest.raises(ValueError, match=r"x: expected a signal of shape \(N, c\)"):
        milc.lift(np.ones(3))


# -- the dense definition -------------------------------------------------------------------
@pytest.mark.parametrize("method", ["auto", "fft", "direct"])
@pytest.mark.parametrize("n,L,start", [(1, 1, 0), (7, 3, -1), (50, 50, -20), (64, 200, -90)])
def test_dense_matches_reference(method, n, L, start):
    rng = np.random.default_rng(n + L)
    m = random_markov(rng, 3, 3, L)
    J = milc.BlockToeplitz(m, n, start, method=method)
    np.testing.assert_array_equal(J.to_dense(), toeplitz_dense(m, n, start))
    assert J.shape == (3 * n, 3 * n)


@pytest.mark.parametrize("n", [16, 257, 1000, 4096])
def test_products_match_reference_3x3_noncausal(n):
    rng = np.random.default_rng(n)
    L = n
    start = -(n // 3)
    m = random_markov(rng, 3, 3, L, decay=n / 5)
    J = milc.BlockToeplitz(m, n, start)
    u = rng.standard_normal((n, 3))
    e = rng.standard_normal((n, 3))
    if n <= 257:
        D = toeplitz_dense(m, n, start)
        y_ref = (D @ ref_lift(u)).reshape(3, n).T
        x_ref = (D.T @ ref_lift(e)).reshape(3, n).T
    else:
        # by convolution sums: Jᵀ is block-Toeplitz too, its block at lag l is h(−l)ᵀ (markov
        # reversed in time, blocks transposed, lags from −(start + L − 1))
        y_ref = toeplitz_apply(m, n, start, u)
        mt = m.transpose(1, 0, 2)[:, :, ::-1]
        x_ref = toeplitz_apply(mt, n, -(start + L - 1), e)
    assert rel_err(J.apply(u), y_ref) <= RTOL
    assert rel_err(J.apply_transpose(e), x_ref) <= RTOL
    # adjoint identity <J u, e> = <u, Jᵀ e>
    lhs, rhs = np.vdot(J.apply(u), e), np.vdot(u, J.apply_transpose(e))
    assert abs(lhs - rhs) <= 1e-12 * (abs(lhs) + np.abs(u).sum() * np.abs(e).sum() * 1e-3)


@settings(max_examples=60, deadline=None)
@given(
    ny=st.integers(1, 3),
    nu=st.integers(1, 3),
    n=st.integers(1, 40),
    L=st.integers(1, 60),
    start=st.integers(-70, 10),
    method=st.sampled_from(["fft", "direct"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_matches_dense_definition(ny, nu, n, L, start, method, seed):
    rng = np.random.default_rng(seed)
    m = random_markov(rng, ny, nu, L)
    m[rng.random((ny, nu)) < 0.3] = 0.0  # some zero blocks
    J = milc.BlockToeplitz(m, n, start, method=method)
    D = toeplitz_dense(m, n, start)
    u = rng.standard_normal((n, nu))
    e = rng.standard_normal((n, ny))
    scale = max(1.0, np.abs(m).max() * L)
    np.testing.assert_allclose(milc.lift(J.apply(u)), D @ ref_lift(u), atol=1e-12 * scale, rtol=0)
    np.testing.assert_allclose(
        milc.lift(J.apply_transpose(e)), D.T @ ref_lift(e), atol=1e-12 * scale, rtol=0
    )


def test_siso_against_scipy_matmul_toeplitz():
    rng = np.random.default_rng(3)
    n = 3000
    h = rng.standard_normal(2 * n - 1) * np.exp(-np.abs(np.arange(2 * n - 1) - (n - 1)) / 300)
    # lags -(n-1) .. n-1: first column h(0..n-1), first row h(0), h(-1), ..., h(-(n-1))
    col = h[n - 1 :]
    row = h[n - 1 :: -1]
    J = milc.BlockToeplitz(h, n, start=-(n - 1))
    x = rng.standard_normal(n)
    y_scipy = scipy.linalg.matmul_toeplitz((col, row), x)
    assert rel_err(J.apply(x[:, None])[:, 0], y_scipy) <= RTOL
    yt_scipy = scipy.linalg.matmul_toeplitz((row, col), x)
    assert rel_err(J.apply_transpose(x[:, None])[:, 0], yt_scipy) <= RTOL


def test_block_diagonal_drops_coupling_only():
    rng = np.random.default_rng(5)
    m = random_markov(rng, 3, 3, 20)
    J = milc.BlockToeplitz(m, 30, -5)
    Jd = J.block_diagonal()
    D = toeplitz_dense(m, 30, -5)
    for i in range(3):
        for j in range(3):
            blk = Jd.to_dense()[i * 30 : (i + 1) * 30, j * 30 : (j + 1) * 30]
            expect = D[i * 30 : (i + 1) * 30, j * 30 : (j + 1) * 30] if i == j else 0.0
            np.testing.assert_array_equal(blk, expect)
    assert Jd.nonzero_blocks == 3 and J.nonzero_blocks == 9
    assert np.all(Jd.markov[0, 1] == 0) and np.array_equal(Jd.markov[1, 1], m[1, 1])


def test_zero_blocks_cost_nothing_and_give_zero():
    m = np.zeros((3, 3, 10))
    m[1, 2, 3] = 2.0
    J = milc.BlockToeplitz(m, 12)
    assert J.nonzero_blocks == 1
    u = np.ones((12, 3))
    y = J.apply(u)
    assert np.all(y[:, [0, 2]] == 0.0)
    np.testing.assert_allclose(y[:, 1], 2.0 * (np.arange(12) >= 3))


def test_matvec_and_linear_operator_use_lifted_vectors():
    rng = np.random.default_rng(8)
    m = random_markov(rng, 2, 3, 15)
    J = milc.BlockToeplitz(m, 20, -4)
    D = toeplitz_dense(m, 20, -4)
    v = rng.standard_normal(60)
    w = rng.standard_normal(40)
    np.testing.assert_allclose(J @ v, D @ v, atol=1e-12)
    op = J.aslinearoperator()
    np.testing.assert_allclose(op.rmatvec(w), D.T @ w, atol=1e-12)
    np.testing.assert_allclose(op.matvec(v[:, None]), (D @ v)[:, None], atol=1e-12)
    assert op.shape == (40, 60)


def test_scipy_solvers_run_on_the_linear_operator():
    """svds passes (N, 1) vectors; lsqr solves least squares through matvec and rmatvec."""
    import scipy.sparse.linalg as sla

    rng = np.random.default_rng(9)
    m = random_markov(rng, 2, 2, 10)
    J = milc.BlockToeplitz(m, 30, -2)
    D = toeplitz_dense(m, 30, -2)
    op = J.aslinearoperator()
    top = sla.svds(op, k=2, v0=np.ones(60), return_singular_vectors=False)
    np.testing.assert_allclose(np.sort(top), np.linalg.svd(D, compute_uv=False)[:2][::-1],
                               rtol=1e-8)  # fmt: skip
    b = rng.standard_normal(60)
    x = sla.lsqr(op, b, atol=1e-14, btol=1e-14, iter_lim=2000)[0]
    np.testing.assert_allclose(x, np.linalg.lstsq(D, b, rcond=None)[0], rtol=1e-6, atol=1e-8)


# -- from_lti -------------------------------------------------------------------------------
def _mimo_ss(dt):
    rng = np.random.default_rng(11)
    A = rng.standard_normal((5, 5))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    return control.ss(
        A, rng.standard_normal((5, 3)), rng.standard_normal((2, 5)), rng.standard_normal((2, 3)), dt
    )


@pytest.mark.parametrize("kind", ["ss_mimo", "tf_siso", "tf_mimo", "ss_siso"])
def test_from_lti_matches_python_control_forced_response(kind):
    dt = 1e-3
    if kind == "ss_mimo":
        sys = _mimo_ss(dt)
    elif kind == "ss_siso":
        sys = control.ss(control.c2d(control.tf([1.0], [1.0, 2.0, 100.0]), dt))
    elif kind == "tf_siso":
        sys = control.c2d(control.tf([3.0, 1.0], [1.0, 2.0, 100.0]), dt)
    else:
        sys = control.tf(
            [[[1.0, 0.5], [0.2]], [[1.0], [0.3, 0.0, 0.1]]],
            [[[1.0, -0.5, 0.06], [1.0, -0.9]], [[1.0, -0.2], [1.0, -1.2, 0.5]]],
            dt,
        )
    n = 400
    J = milc.BlockToeplitz.from_lti(sys, n)
    assert (J.ny, J.nu) == (sys.noutputs, sys.ninputs)
    rng = np.random.default_rng(1)
    u = rng.standard_normal((n, sys.ninputs))
    T = np.arange(n) * dt
    if kind == "tf_mimo":
        # python-control simulates MIMO transfer functions only with Slycot: superpose the
        # SISO entries instead.
        y_ref = np.zeros((n, sys.noutputs))
        h_ref = np.zeros((sys.noutputs, sys.ninputs, n))
        for i in range(sys.noutputs):
            for j in range(sys.ninputs):
                g = sys[i, j]
                y_ref[:, i] += np.asarray(control.forced_response(g, T, u[:, j]).outputs)
                h_ref[i, j] = np.asarray(control.impulse_response(g, T).outputs) * dt
    else:
        resp = control.forced_response(sys, T, u.T)
        y_ref = np.atleast_2d(resp.outputs).reshape(sys.noutputs, n).T
        # Markov parameters are python-control's impulse response times dt
        imp = control.impulse_response(sys, T)
        h_ref = np.asarray(imp.outputs).reshape(sys.noutputs, sys.ninputs, n) * dt
    assert rel_err(J.apply(u), y_ref) <= 1e-10
    np.testing.assert_allclose(J.markov, h_ref, atol=1e-12 * np.abs(h_ref).max())


def test_from_lti_scipy_dlti():
    sys = scipy.signal.dlti([0.2, 0.1], [1.0, -1.1, 0.3], dt=0.01)
    n = 200
    J = milc.BlockToeplitz.from_lti(sys, n)
    u = np.sin(np.arange(n) / 7.0)
    _, y = scipy.signal.dlsim(sys, u)
    assert rel_err(J.apply(u[:, None])[:, 0], y[:, 0]) <= 1e-12
    A, B, C, D = control.ssdata(_mimo_ss(0.01))
    J2 = milc.BlockToeplitz.from_lti(scipy.signal.dlti(A, B, C, D, dt=0.01), 50)
    J3 = milc.BlockToeplitz.from_lti(_mimo_ss(0.01), 50)
    np.testing.assert_allclose(J2.markov, J3.markov, atol=1e-12)


def test_from_lti_rejects_continuous_and_foreign_systems():
    with pytest.raises(ValueError, match="continuous-time"):
        milc.BlockToeplitz.from_lti(control.tf([1.0], [1.0, 1.0]), 10)
    with pytest.raises(ValueError, match="continuous-time"):
        milc.BlockToeplitz.from_lti(scipy.signal.lti([1.0], [1.0, 1.0]), 10)
    with pytest.raises(TypeError, match="sys: expected"):
        milc.BlockToeplitz.from_lti(np.eye(2), 10)
    with pytest.raises(ValueError, match="improper"):
        milc.BlockToeplitz.from_lti(control.tf([1.0, 0.0, 0.0], [1.0, 0.5], 0.1), 10)
    with pytest.raises(ValueError, match="n: expected an integer >= 1"):
        milc.BlockToeplitz.from_lti(control.tf([1.0], [1.0, 0.5], 0.1), 0)


# -- bad input ------------------------------------------------------------------------------
def test_bad_construction_names_the_argument():
    with pytest.raises(ValueError, match=r"markov: expected shape \(ny, nu, L\).*\(2, 3\)"):
        milc.BlockToeplitz(np.ones((2, 3)), 5)
    with pytest.raises(ValueError, match=r"markov is not finite at \[0, 1, 2\]"):
        m = np.ones((1, 2, 4))
        m[0, 1, 2] = np.nan
        milc.BlockToeplitz(m, 5)
    with pytest.raises(
        ValueError, match=r"markov: expected shape \(ny >= 1, nu >= 1, L >= 1\), got \(1, 0, 3\)"
    ):
        milc.BlockToeplitz(np.ones((1, 0, 3)), 5)
    with pytest.raises(ValueError, match="n: expected an integer >= 1, got 0"):
        milc.BlockToeplitz(np.ones(3), 0)
    with pytest.raises(TypeError, match="n: expected an integer"):
        milc.BlockToeplitz(np.ones(3), 5.5)
    with pytest.raises(TypeError, match="start: expected an integer"):
        milc.BlockToeplitz(np.ones(3), 5, start=0.5)
    with pytest.raises(TypeError, match="complex"):
        milc.BlockToeplitz(np.ones(3) * 1j, 5)
    with pytest.raises(ValueError, match="method"):
        milc.BlockToeplitz(np.ones(3), 5, method="dense")


def test_bad_products_name_the_argument_and_shapes():
    J = milc.BlockToeplitz(np.ones((2, 3, 4)), 10)
    with pytest.raises(ValueError, match=r"u: expected shape \(10, 3\), got \(10, 2\)"):
        J.apply(np.ones((10, 2)))
    with pytest.raises(ValueError, match=r"did you mean x.T"):
        J.apply(np.ones((3, 10)))
    with pytest.raises(ValueError, match=r"e: expected shape \(10, 2\), got \(10,\)"):
        J.apply_transpose(np.ones(10))
    u = np.ones((10, 3))
    u[4, 1] = np.inf
    with pytest.raises(ValueError, match="u is not finite at channel 1, sample 4"):
        J.apply(u)
    siso = milc.BlockToeplitz(np.ones(4), 10)
    with pytest.raises(ValueError, match=r"reshape\(-1, 1\)"):
        siso.apply(np.ones(10))


# -- protocol: pickling, threads, immutability ----------------------------------------------
def test_pickle_roundtrip_preserves_operator():
    rng = np.random.default_rng(2)
    m = random_markov(rng, 3, 2, 30)
    J = milc.BlockToeplitz(m, 40, -7, method="direct")
    J2 = pickle.loads(pickle.dumps(J))
    assert repr(J2) == repr(J) and J2.method == "direct"
    u = rng.standard_normal((40, 2))
    np.testing.assert_array_equal(J.apply(u), J2.apply(u))
    Jd = pickle.loads(pickle.dumps(J.block_diagonal()))
    np.testing.assert_array_equal(Jd.markov, J.block_diagonal().markov)


def test_markov_is_read_only_and_copied():
    m = np.ones((1, 1, 3))
    J = milc.BlockToeplitz(m, 4)
    m[0, 0, 0] = 5.0  # the caller's array is not shared
    assert J.markov[0, 0, 0] == 1.0
    with pytest.raises(ValueError):
        J.markov[0, 0, 0] = 2.0


def test_shared_between_threads():
    rng = np.random.default_rng(4)
    n = 20_000
    J = milc.BlockToeplitz(random_markov(rng, 3, 3, n, decay=500), n, -100)
    inputs = [rng.standard_normal((n, 3)) for _ in range(4)]
    expected = [J.apply(u) for u in inputs]
    results: list = [None] * 4

    def work(k):
        for _ in range(3):
            results[k] = J.apply(inputs[k])

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r, e in zip(results, expected, strict=True):
        np.testing.assert_array_equal(r, e)


def test_fft_and_direct_agree_for_short_responses():
    rng = np.random.default_rng(9)
    m = random_markov(rng, 3, 3, 12)
    Jf = milc.BlockToeplitz(m, 500, -3, method="fft")
    Jd = milc.BlockToeplitz(m, 500, -3, method="direct")
    Ja = milc.BlockToeplitz(m, 500, -3)
    assert (Jf.method, Jd.method, Ja.method) == ("fft", "direct", "direct")
    u = rng.standard_normal((500, 3))
    assert rel_err(Jf.apply(u), Jd.apply(u)) <= RTOL


def _forked_product(J, u, expected, queue):
    queue.put(bool(np.allclose(J.apply(u), expected, rtol=0, atol=1e-12 * np.abs(expected).max())))


def test_long_products_work_in_a_forked_child():
    # long products share the work with a persistent thread pool; a child forked after the
    # pool exists has no pool threads and must compute on its own instead of waiting forever
    import multiprocessing as mp
    import warnings

    n = 70_000
    rng = np.random.default_rng(5)
    J = milc.BlockToeplitz(rng.standard_normal((3, 3, 64)) * np.exp(-np.arange(64) / 8.0), n)
    assert J._op.fft_len >= 1 << 16  # long enough for the channel transforms to go to the pool
    u = rng.standard_normal((n, 3))
    y = J.apply(u)  # builds and uses the pool in this process
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # 3.12+: fork of a threaded process
        p = ctx.Process(target=_forked_product, args=(J, u, y, q))
        p.start()
    p.join(timeout=120)
    hung = p.is_alive()
    if hung:
        p.kill()
    assert not hung, "the forked child hung in a pooled product"
    assert p.exitcode == 0 and q.get(timeout=5)


@pytest.mark.parametrize("peak", [5e-324, 1e-200, 1e200])
@pytest.mark.parametrize("method", ["fft", "direct"])
def test_products_are_exact_for_coefficients_far_from_one(peak, method):
    # subnormal or huge coefficients: the FFT's spectra (h/p) must not underflow or overflow
    # where the product itself is representable
    rng = np.random.default_rng(4)
    markov = peak * np.abs(rng.standard_normal((2, 2, 40))).round(0).clip(1, None)
    n = 64
    J = milc.BlockToeplitz(markov, n, -3, method=method)
    u = rng.standard_normal((n, 2)) * (1e150 if peak < 1 else 1e-150)
    dense = toeplitz_dense(markov, n, -3)
    for got, want in (
        (J.apply(u), dense @ ref_lift(u)),
        (J.apply_transpose(u), dense.T @ ref_lift(u)),
    ):
        assert np.all(np.isfinite(want)) and np.abs(want).max() > 0
        np.testing.assert_allclose(ref_lift(got), want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("start", [0, -2])
def test_frequency_response_is_each_blocks_dtft(start):
    from scipy import signal

    rng = np.random.default_rng(3)
    markov = rng.standard_normal((2, 3, 7))
    fs = 1000.0
    freqs = np.array([0.0, 12.5, 250.0, 499.0])
    H = milc.BlockToeplitz(markov, 32, start=start).frequency_response(freqs, fs)
    assert H.shape == (4, 2, 3)
    for i in range(2):
        for j in range(3):
            w, h = signal.freqz(markov[i, j], worN=freqs, fs=fs)
            want = h * np.exp(-2j * np.pi * freqs * start / fs)
            np.testing.assert_allclose(H[:, i, j], want, rtol=1e-12, atol=1e-12)


def test_frequency_response_names_bad_arguments():
    J = milc.BlockToeplitz([1.0, 0.5], 8)
    with pytest.raises(milc.InvalidArgumentError, match="fs: expected a positive number"):
        J.frequency_response([1.0], 0.0)
    with pytest.raises(milc.NonFiniteError, match="freqs"):
        J.frequency_response([1.0, np.nan], 100.0)


def test_a_tap_beyond_the_trial_does_not_scale_the_fft_product():
    """FFT products of coefficients far from 1 are scaled by the largest tap a product uses:
    a huge Markov parameter at a lag beyond the trial (never used) must not push the used
    tiny ones below the float range (the product was 0)."""
    J = milc.BlockToeplitz(np.array([[[1.46537514e-289, 1e170]]]), 1, method="fft")
    x = np.array([[0.125]])
    np.testing.assert_allclose(J.apply(x), 1.46537514e-289 * x, rtol=1e-12)
    np.testing.assert_allclose(J.apply_transpose(x), 1.46537514e-289 * x, rtol=1e-12)
