"""The exception hierarchy: every class a milc.MilcError that keeps its built-in base, with the
argument, channel and sample of the core's error as attributes, the message unchanged, and
pickling (process pools and Dask pass exceptions between processes)."""

from __future__ import annotations

import concurrent.futures as cf
import copyreg
import io
import multiprocessing as mp
import pickle
import types
import warnings

import numpy as np
import pytest
import scipy.signal

import milc
import milc._validate as V
from milc.wirebonder import AB383_LIKE, WireBonder

N = 16

#: each class and the built-in base users' code catches it by
BASES = [
    (milc.ShapeError, ValueError),
    (milc.NonFiniteError, ValueError),
    (milc.InvalidArgumentError, ValueError),
    (milc.MemoryBudgetError, MemoryError),
    (milc.ExcitationError, np.linalg.LinAlgError),
    (milc.ExcitationError, ValueError),
    (milc.SimulationError, RuntimeError),
    (milc.GuardError, ValueError),
    (milc.CampaignFileError, ValueError),
    (milc.io.TrialLogError, ValueError),
]


def operator(rng: np.random.Generator) -> milc.BlockToeplitz:
    return milc.BlockToeplitz(rng.standard_normal((3, 3, 6)), N)


def basis(rng: np.random.Generator) -> milc.Basis:
    return milc.Basis(rng.standard_normal((N, 3, 3)), ["a", "b", "c"])


def raised(call, *args, **kwargs) -> BaseException:
    try:
        call(*args, **kwargs)
    except Exception as exc:
        return exc
    raise AssertionError(f"{call} raised nothing")


def caught_by(exc: BaseException, base: type[BaseException]) -> bool:
    """True when ``except base`` (as users' code writes it) catches ``exc``."""
    try:
        raise exc
    except base:
        return True
    except Exception:
        return False


@pytest.mark.parametrize(("cls", "base"), BASES, ids=lambda c: c.__name__)
def test_every_class_is_a_milc_error_and_keeps_its_base(cls, base):
    assert issubclass(cls, milc.MilcError) and issubclass(cls, base)
    exc = cls("a message")
    assert caught_by(exc, milc.MilcError) and caught_by(exc, base)
    assert (exc.argument, exc.channel, exc.sample) == (None, None, None)
    assert str(exc) == "a message"


def test_the_compiled_module_hands_out_the_same_classes():
    from milc import _milc

    assert _milc.ExcitationError is milc.ExcitationError
    assert _milc.SimulationError is milc.SimulationError
    assert _milc.ExcitationWarning is milc.ExcitationWarning
    assert not issubclass(milc.ExcitationWarning, milc.MilcError)  # a warning, not an error
    for name in milc._errors.__all__:  # shown, and pickled, as milc.<name>
        assert getattr(milc, name).__module__ == "milc"


def test_a_nan_names_its_channel_and_sample():
    rng = np.random.default_rng(1)
    J, B = operator(rng), basis(rng)
    e = rng.standard_normal((N, 3))
    e[7, 2] = np.nan
    for law, call in [
        (milc.BasisILC(J), lambda law: law.update(np.zeros(3), e, B)),
        (milc.NormOptimalILC(J, Wf=1e-3), lambda law: law.update(np.zeros((N, 3)), e)),
    ]:
        exc = raised(call, law)
        assert type(exc) is milc.NonFiniteError
        assert (exc.argument, exc.channel, exc.sample) == ("e", 2, 7)
        assert np.isnan(exc.value)
        assert str(exc) == "e is not finite at channel 2, sample 7 (value NaN)"
        assert caught_by(exc, ValueError)


def test_non_finite_vectors_arrays_and_products_name_what_they_can():
    rng = np.random.default_rng(2)
    J, B = operator(rng), basis(rng)
    exc = raised(milc.BasisILC(J).update, np.array([0.0, np.inf, 0.0]), np.zeros((N, 3)), B)
    assert type(exc) is milc.NonFiniteError
    assert (exc.argument, exc.channel, exc.sample, exc.value) == ("theta", None, None, np.inf)
    assert str(exc) == 'theta is not finite at index 1 ("b") (value inf)'
    markov = np.ones((2, 2, 3))
    markov[0, 1, 2] = -np.inf
    exc = raised(milc.BlockToeplitz, markov, N)
    assert type(exc) is milc.NonFiniteError
    assert (exc.argument, exc.channel, exc.sample) == ("markov", None, None)
    assert str(exc) == "markov is not finite at [0, 1, 2] (value -inf)"
    # a product that overflows float64 from finite inputs
    u = np.zeros((N, 3))
    u[4, 1] = 1e308
    exc = raised(milc.BlockToeplitz(np.full((3, 3, 2), 1e10), N).apply, u)
    assert type(exc) is milc.NonFiniteError
    assert exc.argument == "J·u" and exc.sample is not None and exc.channel is not None
    assert str(exc).startswith(f"J·u overflows float64 at channel {exc.channel}, sample ")
    assert str(exc).endswith(": the inputs are too large")


def test_shapes_name_the_argument():
    rng = np.random.default_rng(3)
    J = operator(rng)
    exc = raised(J.apply, np.zeros((3, N)))
    assert type(exc) is milc.ShapeError
    assert (exc.argument, exc.channel, exc.sample) == ("u", None, None)
    assert (
        str(exc)
        == f"u: expected shape ({N}, 3), got (3, {N}) (time runs along axis 0: did you mean x.T?)"
    )
    exc = raised(milc.BasisILC(J).update, np.zeros(3), np.zeros((N, 2)), basis(rng))
    assert type(exc) is milc.ShapeError and exc.argument == "e"
    assert str(exc) == f"e: expected shape ({N}, 3), got ({N}, 2)"


def test_invalid_arguments_name_the_argument_and_where():
    rng = np.random.default_rng(4)
    J = operator(rng)
    exc = raised(milc.NormOptimalILC, J, method="lu")
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "method"
    assert str(exc) == 'method: expected one of ["auto", "dense", "cg", "riccati"], got "lu"'
    w = np.ones((N, 3))
    w[4, 1] = -1.0
    exc = raised(milc.BasisILC, J, We=w)
    assert type(exc) is milc.InvalidArgumentError
    assert (exc.argument, exc.channel, exc.sample) == ("We", 1, 4)
    assert (
        str(exc)
        == "We: weights must be finite and >= 0, got negative value -1 at channel 1, sample 4"
    )
    exc = raised(milc.BasisILC, J, Wf=np.array([1.0, -2.0, 1.0]))
    assert (exc.argument, exc.channel, exc.sample) == ("Wf", 1, None)
    exc = raised(milc.BlockToeplitz, np.ones(3), 2**70)
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "n"
    ref = milc.reference.Reference.constant([0.0], N, 1000.0, names=["x"])
    exc = raised(milc.BasisBuilder(ref).add, "c", x="acc_x +")
    assert type(exc) is milc.InvalidArgumentError
    assert exc.argument == 'term "acc_x +"' and str(exc).startswith('term "acc_x +": ')


def test_budget_excitation_and_simulation_errors():
    exc = raised(milc.BlockToeplitz, np.ones((1, 1, 20)), 2**40)
    assert type(exc) is milc.MemoryBudgetError and caught_by(exc, MemoryError)
    assert exc.argument is not None and exc.bytes >= 2**40 * 8
    rng = np.random.default_rng(5)
    J = operator(rng)
    cols = rng.standard_normal((N, 3, 3))
    cols[:, :, 1] = 0.0  # a column the task does not excite
    B = milc.Basis(cols, ["a", "idle", "c"])
    exc = raised(milc.BasisILC(J, unexcited="raise").update, np.zeros(3), np.ones((N, 3)), B)
    assert type(exc) is milc.ExcitationError and caught_by(exc, np.linalg.LinAlgError)
    assert exc.groups == [["idle"]]
    exc = raised(WireBonder, AB383_LIKE.replace(bw_z=700.0, lp_ratio=3.0), fidelity="realistic")
    assert type(exc) is milc.SimulationError and caught_by(exc, RuntimeError)
    assert (exc.channel, exc.sample) == (2, None)  # axis Z
    wb = WireBonder()
    r = np.tile([0.0, 0.0, wb.equilibrium_z()], (400, 1))
    f = np.zeros((400, 3))
    f[50:, 0] = 1e6  # saturates: a constant push on X
    exc = raised(wb.run, r, f)
    assert type(exc) is milc.SimulationError
    assert exc.channel == 0 and f"diverged on axis X at sample {exc.sample}:" in str(exc)
    exc = raised(AB383_LIKE.replace, bw_x=-1.0)
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "bw_x"


def test_the_python_layer_raises_the_same_classes():
    x = np.zeros((N, 3))
    x[7, 2] = np.inf
    for call in (V.check_finite, lambda name, a: V.as_signal(name, a, N, 3)):
        exc = raised(call, "r", x)
        assert type(exc) is milc.NonFiniteError
        assert (exc.argument, exc.channel, exc.sample, exc.value) == ("r", 2, 7, np.inf)
    exc = raised(V.as_signal, "r", np.zeros(N), N, 1)
    assert type(exc) is milc.ShapeError and exc.argument == "r"
    exc = raised(V.as_real, "gain", float("nan"))
    assert type(exc) is milc.NonFiniteError and exc.argument == "gain"
    assert str(exc) == "gain: expected a finite number, got nan"
    for call, args in [
        (V.as_int, ("k", 0, 1)),
        (V.as_names, ("names", ["a", "a"])),
        (V.as_names, ("names", ["a"], 2)),
        (V.as_seed, ("seed", -1)),
    ]:
        exc = raised(call, *args)
        assert type(exc) is milc.InvalidArgumentError and exc.argument == args[0]
    assert type(raised(V.check_size, "J", [2**40, 2**40])) is milc.MemoryBudgetError
    assert type(raised(V.as_int, "k", True)) is TypeError  # types stay TypeError


def examples() -> list[BaseException]:
    rng = np.random.default_rng(6)
    J = operator(rng)
    e = np.zeros((N, 3))
    e[7, 2] = np.nan
    cols = rng.standard_normal((N, 3, 2))
    cols[:, :, 0] = 0.0
    return [
        raised(milc.BasisILC(J).update, np.zeros(3), e, basis(rng)),
        raised(J.apply, np.zeros((3, N))),
        raised(milc.BasisILC, J, We=-1.0),
        raised(milc.BlockToeplitz, np.ones((1, 1, 20)), 2**40),
        raised(
            milc.BasisILC(J, unexcited="raise").update,
            np.zeros(2),
            np.ones((N, 3)),
            milc.Basis(cols, ["idle", "b"]),
        ),
        raised(WireBonder, AB383_LIKE.replace(bw_z=700.0, lp_ratio=3.0), fidelity="realistic"),
    ]


FIELDS = ("args", "argument", "channel", "sample", "value", "bytes", "groups")


def same(a: BaseException, b: BaseException) -> None:
    assert type(a) is type(b) and str(a) == str(b)
    for name in FIELDS:
        x, y = getattr(a, name, None), getattr(b, name, None)
        assert x == y or (np.isnan(x) and np.isnan(y)), name


def test_exceptions_pickle_with_their_attributes():
    for exc in examples():
        same(pickle.loads(pickle.dumps(exc)), exc)


def test_exceptions_pickle_as_dask_pickles_them():
    # distributed installs tblib's reducer for every exception: it rebuilds an exception with
    # a custom __init__ by ``cls.__new__(cls)`` and its __dict__
    support = pytest.importorskip("tblib.pickling_support")
    for exc in examples():
        buf = io.BytesIO()
        pickler = pickle.Pickler(buf)
        pickler.dispatch_table = copyreg.dispatch_table.copy()
        pickler.dispatch_table[type(exc)] = support.pickle_exception
        pickler.dispatch_table[types.TracebackType] = support.pickle_traceback
        pickler.dump(exc)
        same(pickle.loads(buf.getvalue()), exc)


def _fail(k: int) -> None:
    raise examples()[k]


def test_exceptions_cross_a_process_pool():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # 3.12+: fork of a threaded process
        with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("fork")) as pool:
            for k, exc in enumerate(examples()):
                same(pool.submit(_fail, k).exception(timeout=60), exc)


def test_core_errors_name_the_argument_they_are_about():
    """A sample of the core's invalid-argument errors, one or more per core module: each
    carries ``.argument`` (the bridge maps the core's field)."""
    rng = np.random.default_rng(5)
    # riccati: a realisation of another system
    J = milc.BlockToeplitz.from_lti(
        scipy.signal.dlti([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=1.0), N
    )
    bad = J.markov.copy()
    bad[0, 0, 2] *= 1.01
    exc = raised(milc.BlockToeplitz, bad, N, realization=J.realization)
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "realization", exc
    # norm_optimal: the Riccati solver without a realisation
    exc = raised(milc.NormOptimalILC, milc.BlockToeplitz(J.markov, N), method="riccati")
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "J", exc
    # terms: a term beyond the length limit
    ref = milc.reference.Reference.constant([0.0], N, 1000.0, names=["x"])
    exc = raised(milc.BasisBuilder(ref).add, "c", x="+".join(["acc_x"] * 2000))
    assert type(exc) is milc.InvalidArgumentError and exc.argument.startswith("term "), exc
    # basis_ilc: θ whose feedforward overflows, and an update θ cannot hold
    Jb = operator(rng)
    cols = rng.standard_normal((N, 3, 3))
    cols[:, :, 1] *= 1e10
    big = milc.Basis(cols, ["a", "b", "c"])
    e = rng.standard_normal((N, 3))
    exc = raised(milc.BasisILC(Jb).update, np.array([0.0, 1e300, 0.0]), e, big)
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "theta", exc
    cols[:, :, 1] *= 1e-310 / 1e10
    tiny = milc.Basis(cols, ["a", "b", "c"])
    exc = raised(milc.BasisILC(Jb).update, np.zeros(3), 1e300 * e, tiny)
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "e", exc
    # constrained: a limit below what float64 resolves against the update it bounds
    b = basis(rng)
    law = milc.ConstrainedBasisILC(Jb, Wf=1e-6, limits=milc.Limits(amplitude=1e-200))
    exc = raised(law.update, np.zeros(3), Jb.apply(b.feedforward([1.0, 2.0, 3.0])), b)
    assert type(exc) is milc.InvalidArgumentError and exc.argument == "amplitude", exc
