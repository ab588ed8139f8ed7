"""Fuzzing the public API: arbitrary dtypes, layouts, shapes, extreme floats and integers.

Every call ends in a documented exception or in a finite, correct result (checked against
the dense reference of ``tests/dense.py`` where there is one) — never a panic, a hang (each
call runs under a deadline, ``tests/guard.py``), an undocumented exception or a silent NaN.
The last test fuzzes ``milc reproduce`` over generated TOML files, in-process.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from guard import within
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import milc
from dense import lift, toeplitz_dense
from milc import ident
from milc import reference as R
from milc.experiments._config import toml_value

#: examples per test (MILC_FUZZ_EXAMPLES raises it for a longer local hunt)
EXAMPLES = int(os.environ.get("MILC_FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
DEADLINE = 20.0  # seconds per call: far above any honest call here

#: the documented exception types of the public API
BAD_INPUT = (ValueError, TypeError, MemoryError)
SINGULAR = (milc.ExcitationError,)

EXTREME_FLOATS = [
    0.0,
    -0.0,
    5e-324,
    1e-300,
    1e-170,
    1e170,
    1e300,
    1.7e308,
    -1e300,
    math.inf,
    -math.inf,
    math.nan,
]
EXTREME_INTS = [-(2**64), -(2**63), -1, 0, 1, 2, 2**31, 2**40, 2**62, 2**63, 2**64, 2**70]

floats = st.one_of(
    st.sampled_from(EXTREME_FLOATS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10.0, 10.0),
)
moderate = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
ints = st.one_of(st.sampled_from(EXTREME_INTS), st.integers(-5, 64))
dtypes = st.sampled_from(
    [
        np.float64,
        np.float32,
        np.float16,
        np.int64,
        np.int8,
        np.uint16,
        np.bool_,
        np.complex128,
        np.object_,
        np.str_,
    ]
)


@st.composite
def arrays(draw, max_dims=3, max_side=6, elements=floats):
    """Arrays of any dtype and shape (empty ones too), C or Fortran order or strided views."""
    shape = draw(hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side))
    a = draw(hnp.arrays(np.float64, shape, elements=elements))
    dtype = draw(dtypes)
    with np.errstate(all="ignore"):
        if dtype is np.str_:
            a = a.astype(str)
        elif dtype is np.object_:
            a = a.astype(object)
        elif dtype is np.complex128:
            a = a + 1j * draw(st.sampled_from([0.0, 1.0]))
        elif dtype is not np.float64:
            a = np.nan_to_num(a, nan=0, posinf=1, neginf=-1).astype(dtype)
    layout = draw(st.sampled_from(["C", "F", "reversed"]))
    if layout == "F":
        a = np.asfortranarray(a)
    elif layout == "reversed" and a.ndim:
        a = a[::-1]
    return a


def attempt(fn, *args, documented=BAD_INPUT, **kwargs):
    """``fn(*args, **kwargs)`` under the deadline: its result, or None for a documented
    exception; any other exception (a panic, an OverflowError, a warning) fails."""
    try:
        return within(DEADLINE, fn, *args, **kwargs)
    except documented as exc:
        assert str(exc), "an exception without a message"
        return None
    except BaseException as exc:
        pytest.fail(f"undocumented {type(exc).__module__}.{type(exc).__name__}: {exc}")


def finite(a):
    a = np.asarray(a, dtype=float)
    assert np.all(np.isfinite(a)), "a result that is not finite"
    return a


# -- operators --------------------------------------------------------------------------


@FUZZ
@given(markov=arrays(), n=ints, start=st.one_of(ints, st.none()), u=arrays(max_dims=2))
def test_block_toeplitz_any_input(markov, n, start, u):
    J = attempt(milc.BlockToeplitz, markov, n, 0 if start is None else start)
    if J is None:
        return
    y = attempt(J.apply, u)
    if y is None:
        return
    finite(y)
    assert y.shape == (J.n, J.ny)
    if J.n <= 40 and np.all(np.abs(J.markov) < 1e100) and np.all(np.abs(u.astype(float)) < 1e100):
        Jd = toeplitz_dense(J.markov, J.n, J.start)
        np.testing.assert_allclose(
            lift(y),
            Jd @ lift(np.asarray(u, dtype=float)),
            atol=1e-9 * (1 + np.abs(Jd).sum() * np.abs(u.astype(float)).max(initial=0)),
        )


@FUZZ
@given(
    markov=hnp.arrays(
        np.float64,
        st.tuples(st.integers(1, 2), st.integers(1, 2), st.integers(1, 8)),
        elements=st.one_of(moderate, st.sampled_from(EXTREME_FLOATS)),
    ),
    n=st.integers(1, 30),
    start=st.integers(-10, 10),
    scale=st.sampled_from([1.0, 1e-300, 1e150, 1e300]),
    method=st.sampled_from(["auto", "fft", "direct", "fast", 3]),
)
def test_products_are_finite_and_exact(markov, n, start, scale, method):
    J = attempt(milc.BlockToeplitz, markov, n, start, method=method)
    if J is None:
        return
    rng = np.random.default_rng(0)
    u = rng.normal(size=(n, J.nu)) * scale
    for fn, x in ((J.apply, u), (J.apply_transpose, rng.normal(size=(n, J.ny)))):
        y = attempt(fn, x)
        if y is None:
            continue
        finite(y)
        dense = toeplitz_dense(J.markov, n, J.start)
        ref = dense @ lift(x) if fn == J.apply else dense.T @ lift(x)
        with np.errstate(all="ignore"):
            tol = 1e-10 * (np.abs(dense).sum(axis=1).max(initial=0) * np.abs(x).max() + 1e-300)
        if np.all(np.isfinite(ref)) and np.isfinite(tol):
            np.testing.assert_allclose(lift(y), ref, rtol=0, atol=tol)


@FUZZ
@given(v=arrays(max_dims=2), c=ints)
def test_lift_unlift(v, c):
    x = attempt(milc.unlift, v, c)
    if x is not None:
        back = attempt(milc.lift, x)
        np.testing.assert_array_equal(back, np.asarray(v, dtype=float).reshape(-1))


# -- learning laws ----------------------------------------------------------------------


weights = st.one_of(floats, arrays(max_dims=2, max_side=4))


@FUZZ
@given(
    we=weights,
    wf=weights,
    wdf=weights,
    e=arrays(max_dims=2, max_side=8),
    method=st.sampled_from(["auto", "dense", "cg", "qr"]),
    tol=floats,
    maxiter=ints,
)
def test_norm_optimal_any_weights(we, wf, wdf, e, method, tol, maxiter):
    J = milc.BlockToeplitz(np.array([0.0, 1.0, 0.5, 0.25]), 8)
    ilc = attempt(milc.NormOptimalILC, J, we, wf, wdf, method=method, tol=tol, maxiter=maxiter)
    if ilc is None:
        return
    f = attempt(ilc.update, np.zeros((8, 1)), e, documented=BAD_INPUT + SINGULAR)
    if f is not None:
        finite(f)
        assert ilc.info is not None and ilc.info.converged


@FUZZ
@given(
    we=weights,
    wf=weights,
    theta=arrays(max_dims=1, max_side=3),
    e=arrays(max_dims=2, max_side=8),
    unexcited=st.sampled_from(["freeze", "raise", "x"]),
)
def test_basis_ilc_any_weights(we, wf, theta, e, unexcited):
    J = milc.BlockToeplitz(np.array([0.0, 1.0, 0.5]), 8)
    t = np.arange(8.0)
    basis = milc.Basis(np.stack([t, t**2], axis=1)[:, None, :], ["a", "b"])
    ilc = attempt(milc.BasisILC, J, we, wf, unexcited=unexcited)
    if ilc is None:
        return
    with __import__("warnings").catch_warnings():
        __import__("warnings").simplefilter("ignore", milc.ExcitationWarning)
        th = attempt(ilc.update, theta, e, basis, documented=BAD_INPUT + SINGULAR)
    if th is not None:
        finite(th)


# -- references and identification -----------------------------------------------------


@FUZZ
@given(
    distance=st.one_of(floats, arrays(max_dims=1, max_side=3)),
    duration=floats,
    start=floats,
    n=ints,
    fs=floats,
    profile=st.sampled_from(["poly7", "snap", "cubic"]),
)
def test_point_to_point_any_input(distance, duration, start, n, fs, profile):
    r = attempt(R.point_to_point, distance, duration, start, n, fs, profile=profile)
    if r is None or r.n > 100_000:
        return
    d = attempt(r.stacked)
    if d is not None:
        finite(d)
        # long after every move: at rest at the final position
        late = r.at([1e300])
        np.testing.assert_array_equal(late.pos[0], r.final)
        np.testing.assert_array_equal(late.vel[0], 0.0)


@FUZZ
@given(
    fs=floats,
    n_period=ints,
    f_min=floats,
    f_max=floats,
    nu=st.integers(-1, 4),
    periods=ints,
    amplitude=st.one_of(floats, arrays(max_dims=1, max_side=4)),
    design=st.sampled_from(["orthogonal", "one_at_a_time", "zippered", "x"]),
    realisations=ints,
    step=ints,
)
def test_multisine_any_input(
    fs, n_period, f_min, f_max, nu, periods, amplitude, design, realisations, step
):
    ms = attempt(
        ident.multisine,
        fs,
        n_period,
        f_min,
        f_max,
        nu=nu,
        periods=periods,
        amplitude=amplitude,
        design=design,
        realisations=realisations,
        step=step,
    )
    if ms is None or ms.n * ms.nu > 1_000_000:
        return
    x = attempt(ms.signal, ms.n_experiments - 1)
    finite(x)
    # the excited lines carry the designed amplitude (one period's DFT)
    X = np.fft.rfft(ms.period(0), axis=0)[ms.lines] / (ms.n_period / 2)
    assert np.all(np.abs(X)[ms.excited.T] > 0)


@FUZZ
@given(
    f=arrays(max_dims=2, max_side=40), y=arrays(max_dims=2, max_side=40), fs=floats, nperseg=ints
)
def test_frf_welch_any_input(f, y, fs, nperseg):
    with __import__("warnings").catch_warnings():
        # SciPy's own note that a segment is longer than the record is not ours to raise
        __import__("warnings").simplefilter("ignore", UserWarning)
        frf = attempt(ident.frf_welch, f, y, fs, nperseg=nperseg)
    if frf is not None:
        assert np.all(np.isfinite(frf.H)) and np.all(frf.coherence >= 0)


# -- the command line --------------------------------------------------------------------

_LENGTHS = [0.0, 0.003, -0.002, 1e-9, 0.05, 3.0, 1e300]
#: (table, key) -> plausible and extreme values: most configurations pass validation, so the
#: run itself (its dry construction, its staging) is fuzzed too
CONFIG = {
    ("", "seed"): st.sampled_from([0, 7, -1, 2**63, 2**64, 1.5]),
    ("run", "n"): st.sampled_from([1000, 400, 199, 2**63]),
    ("run", "trials"): st.sampled_from([2, 3, 1, 2**40]),
    ("reference", "distance"): st.lists(st.sampled_from(_LENGTHS), min_size=2, max_size=4),
    ("reference", "duration"): st.lists(
        st.sampled_from([0.01, 0.02, 1e-9, 0.0, 1e300]), min_size=3, max_size=3
    ),
    ("reference", "start"): st.lists(
        st.sampled_from([0.0, 0.01, -1.0, 1e300]), min_size=3, max_size=3
    ),
    ("reference", "change"): st.sampled_from([0.05, 0.4, 0.0, 0.5, math.nan]),
    ("reference", "shift"): st.sampled_from(["auto", 0.0, 2.5, 1e300, "x"]),
    ("weights", "we"): st.sampled_from([1.0, 1e-300, 1e300, 0.0, -1.0]),
    ("weights", "wf"): st.sampled_from([4e-4, 0.0, 1e300, 1e-300]),
    ("plant", "m1"): st.sampled_from([0.5, 1000.0, 1e-300, 0.0, -1.0]),
    ("plant", "bw_z"): st.sampled_from([300.0, 1e6, 1.0, 0.0]),
    ("plant", "substeps"): st.sampled_from([1, 4, 0, 2**64]),
    ("plant", "nosuch"): st.just(1.0),
    ("iv1", "x"): st.just(1),
}
CONFIG_ENTRIES = st.sampled_from(sorted(CONFIG)).flatmap(lambda k: st.tuples(st.just(k), CONFIG[k]))


@settings(
    max_examples=max(6, EXAMPLES // 3), deadline=None, suppress_health_check=list(HealthCheck)
)
@given(
    entries=st.lists(CONFIG_ENTRIES, min_size=1, max_size=3),
    junk=st.sampled_from([b""] * 6 + [b"\xff\xfe", b"[[[", b"x = = 1"]),
)
def test_reproduce_over_generated_configs(tmp_path_factory, entries, junk):
    from click.testing import CliRunner

    from milc.cli import main

    tables: dict[str, dict[str, object]] = {}
    for (table, key), value in entries:
        tables.setdefault(table, {})[key] = value
    text = "".join(f"{k} = {toml_value(v)}\n" for k, v in tables.pop("", {}).items())
    for table, kv in tables.items():
        text += f"[{table}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in kv.items())
    tmp = tmp_path_factory.mktemp("cfg")
    cfg = tmp / "c.toml"
    cfg.write_bytes(text.encode() + junk)
    out = tmp / "out"
    args = ["reproduce", "--quick", "--only", "iv1", "--config", str(cfg), "--out", str(out)]
    res = within(120.0, CliRunner().invoke, main, args)
    event(f"exit {res.exit_code}")
    if res.exit_code == 0:
        assert (out / "report.md").exists()
        return
    # a failure is one line naming the file (or the experiment) and leaves nothing behind
    assert res.exit_code in (1, 2), (res.exit_code, res.output, res.exception)
    assert isinstance(res.exception, SystemExit), repr(res.exception)
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("milc reproduce: error: "), res.output
    assert str(cfg) in lines[0] or "[iv1]" in lines[0], lines[0]
    assert not out.exists() and list(tmp.iterdir()) == [cfg]
