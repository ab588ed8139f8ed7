"""``milc.sweep``: labelled results, per-point seeds, identical results serially, on a local
process pool and on a Dask cluster, recorded failures, dead workers, checkpoints."""

from __future__ import annotations

import concurrent.futures as cf
import functools
import os
import pickle
import threading
from pathlib import Path

import numpy as np
import pytest

import milc
from milc import _sweep
from milc import wirebonder as W

pytestmark = pytest.mark.cluster

GRID = {"x": [0.5, 1.0, 2.0], "k": [1, 2]}


def machine(point, rng):
    """Random numbers and a short noisy simulation on the realistic plant (Rust)."""
    wb = W.WireBonder(
        W.Params(m1=1.2 * point["x"]), fidelity="realistic", seed=int(rng.integers(2**31))
    )
    r = np.zeros((300, 3))
    r[:, 0] = 1e-4 * point["k"] * np.sin(np.linspace(0, 3, 300)) ** 2
    r[:, 2] = wb.equilibrium_z()
    e = wb.run(r, None).e
    return {"draw": rng.standard_normal(4) * point["x"], "max_e": np.abs(e).max(axis=0)}


def fails_at_two(point, rng):
    if point["x"] == 2.0:
        raise ValueError("x = 2 is not allowed")
    return machine(point, rng)


def dies_once(point, rng, marker):
    """Kills its own worker process the first time it meets x = 1, k = 2."""
    if point == {"x": 1.0, "k": 2} and not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(1)
    return machine(point, rng)


def dies_always(point, rng):
    """Kills its worker every time it meets x = 1, k = 2."""
    if point == {"x": 1.0, "k": 2}:
        os._exit(1)
    return machine(point, rng)


CALLS: list[object] = []


def counted(point, rng):
    CALLS.append(point)
    return machine(point, rng)


def interrupts_at(point, rng, stop):
    if point == stop:
        raise KeyboardInterrupt
    return counted(point, rng)


def same(a, b):
    assert a.shape == b.shape and a.axes.keys() == b.axes.keys()
    assert a.seed == b.seed
    for name in ("draw", "max_e"):
        np.testing.assert_array_equal(a[name], b[name])  # bitwise, NaN where failed


@pytest.fixture(scope="module")
def serial():
    return milc.sweep(machine, GRID, seed=7, progress=False)


def test_labelled_result_and_seeds_from_seed_sequence(serial):
    assert serial.shape == (3, 2)
    assert list(serial.axes) == ["x", "k"]
    np.testing.assert_array_equal(serial.axes["x"], GRID["x"])
    assert serial["draw"].shape == (3, 2, 4) and serial["max_e"].shape == (3, 2, 3)
    assert serial.variables == ("draw", "max_e") and serial.ok.all() and not serial.failures
    kids = np.random.SeedSequence(7).spawn(6)
    for k, point in enumerate(serial.points):
        i, j = np.unravel_index(k, serial.shape)
        assert point == {"x": GRID["x"][i], "k": GRID["k"][j]}
        ref = machine(point, np.random.default_rng(kids[k]))
        np.testing.assert_array_equal(serial["draw"][i, j], ref["draw"])
        np.testing.assert_array_equal(serial["max_e"][i, j], ref["max_e"])
    # the seed is the sweep's: another seed, other draws
    other = milc.sweep(machine, GRID, seed=8, progress=False)
    assert not np.array_equal(other["draw"], serial["draw"])
    # no seed: fresh entropy, stored so the sweep can be repeated
    fresh = milc.sweep(machine, GRID, progress=False)
    same(milc.sweep(machine, GRID, seed=fresh.seed, progress=False), fresh)


def test_sequence_of_points_and_plain_outputs():
    res = milc.sweep(lambda p, rng: p * 10 + rng.integers(0, 1), [1, 2, 3], progress=False)
    assert res.shape == (3,) and list(res.axes) == ["point"] and res.variables == ("value",)
    np.testing.assert_array_equal(res["value"], [10, 20, 30])


def test_local_pool_bitwise_identical(serial):
    same(milc.sweep(machine, GRID, executor=2, seed=7, progress=False), serial)
    same(milc.sweep(machine, GRID, executor=1, seed=7, progress=False), serial)
    same(milc.sweep(machine, GRID, executor=2, seed=7, progress=False, chunksize=4), serial)


class CountingExecutor(cf.ThreadPoolExecutor):
    """A thread pool that counts the tasks submitted to it."""

    def __init__(self):
        super().__init__(2)
        self.tasks = 0

    def submit(self, fn, /, *args, **kwargs):
        self.tasks += 1
        return super().submit(fn, *args, **kwargs)


@pytest.mark.parametrize(("chunksize", "tasks"), [(1, 6), (4, 2), (6, 1), (100, 1)])
def test_chunksize_points_per_task(serial, chunksize, tasks):
    with CountingExecutor() as ex:
        res = milc.sweep(machine, GRID, executor=ex, seed=7, progress=False, chunksize=chunksize)
    assert ex.tasks == tasks
    same(res, serial)


def test_chunksize_chosen_from_the_workers_an_executor_has():
    from milc._sweep import _auto_chunksize, _slots

    # about 16 tasks per worker, at least one point each
    assert [_auto_chunksize(p, w) for p, w in ((150, 2), (1681, 2), (31, 2), (32, 2))] == [
        4,
        52,
        1,
        1,
    ]
    assert _slots(3) == 3 and _slots(None) is None
    with CountingExecutor() as ex:  # an executor that does not say: one point per task
        assert _slots(ex) is None
        milc.sweep(machine, GRID, executor=ex, seed=7, progress=False)
    assert ex.tasks == 6


def test_failures_recorded_with_point_and_error(serial):
    # chunks of 5: a task whose points partly fail records each point on its own
    for ex, chunk in ((None, 1), (2, 1), (2, 5)):
        res = milc.sweep(fails_at_two, GRID, executor=ex, seed=7, progress=False, chunksize=chunk)
        assert [f.index for f in res.failures] == [(2, 0), (2, 1)]
        assert [f.point for f in res.failures] == [{"x": 2.0, "k": 1}, {"x": 2.0, "k": 2}]
        assert res.failures[0].error == "ValueError: x = 2 is not allowed"
        assert "fails_at_two" in res.failures[0].traceback
        assert res.ok.tolist() == [[True, True], [True, True], [False, False]]
        assert np.isnan(res["draw"][2]).all()
        np.testing.assert_array_equal(res["draw"][:2], serial["draw"][:2])


@pytest.mark.parametrize("chunksize", [1, 4])
def test_local_pool_survives_a_dead_worker(serial, tmp_path, chunksize):
    fn = functools.partial(dies_once, marker=str(tmp_path / "marker"))
    res = milc.sweep(fn, GRID, executor=2, seed=7, progress=False, chunksize=chunksize)
    assert (tmp_path / "marker").exists()
    same(res, serial)


def test_local_pool_fails_only_the_point_that_kills_its_worker(serial):
    res = milc.sweep(dies_always, GRID, executor=2, seed=7, progress=False)
    assert [f.point for f in res.failures] == [{"x": 1.0, "k": 2}]
    assert res.failures[0].error.startswith("BrokenProcessPool")
    ok = res.ok.reshape(-1)
    assert ok.sum() == 5
    np.testing.assert_array_equal(res["draw"][res.ok], serial["draw"][serial.ok & res.ok])


def test_outputs_of_different_kinds_or_keys_are_named():
    mixed = milc.sweep(lambda p, rng: {"a": 1.0} if p else 3.0, [0, 1], progress=False)
    with pytest.raises(ValueError, match=r"point \(0,\) returned a bare value, point \(1,\)"):
        mixed["a"]
    keys = milc.sweep(lambda p, rng: {"a": 1.0} if p else {"b": 2.0}, [0, 1], progress=False)
    with pytest.raises(ValueError, match=r"keys \['b'\], point \(1,\) keys \['a'\]"):
        _ = keys.variables


def test_failed_points_of_text_outputs_are_none():
    def label(p, rng):
        if p == 1:
            raise RuntimeError("no label")
        return {"name": f"axis{p}", "n": p}

    res = milc.sweep(label, [0, 1, 2], progress=False)
    assert res["name"].tolist() == ["axis0", None, "axis2"]
    np.testing.assert_array_equal(res["n"], [0.0, np.nan, 2.0])


def test_bad_executor_and_checkpoint_are_named(tmp_path):
    with pytest.raises(ValueError, match=r"executor: expected an integer in \[1, 1024\]"):
        milc.sweep(machine, GRID, executor=2**70, progress=False)
    with pytest.raises(ValueError, match="checkpoint: .* is a directory"):
        milc.sweep(machine, GRID, checkpoint=tmp_path, progress=False)


def test_checkpoint_resumes_and_retries_failures(serial, tmp_path):
    ck = tmp_path / "sub" / "sweep.ckpt"
    stop = {"x": 1.0, "k": 2}  # point 3 of 6
    with pytest.raises(KeyboardInterrupt):
        milc.sweep(
            functools.partial(interrupts_at, stop=stop), GRID, seed=7, progress=False, checkpoint=ck
        )
    assert ck.exists() and not list(ck.parent.glob("*.ckpt.*"))  # no temp file left
    CALLS.clear()
    res = milc.sweep(counted, GRID, seed=7, progress=False, checkpoint=ck)
    assert CALLS == serial.points[3:]  # only the missing points
    same(res, serial)
    # the seed travels with the checkpoint
    CALLS.clear()
    same(milc.sweep(counted, GRID, progress=False, checkpoint=ck), serial)
    assert CALLS == []
    # failed points are kept as failures, then tried again on resume
    ck2 = tmp_path / "f.ckpt"
    assert len(milc.sweep(fails_at_two, GRID, seed=7, progress=False, checkpoint=ck2).failures) == 2
    CALLS.clear()
    same(milc.sweep(counted, GRID, seed=7, progress=False, checkpoint=ck2), serial)
    assert CALLS == serial.points[4:]


def test_checkpoint_of_another_sweep_or_corrupt(tmp_path):
    ck = tmp_path / "s.ckpt"
    milc.sweep(machine, GRID, seed=7, progress=False, checkpoint=ck)
    with pytest.raises(ValueError, match="other points"):
        milc.sweep(machine, {"x": [0.5]}, seed=7, progress=False, checkpoint=ck)
    with pytest.raises(ValueError, match="seed 7, this sweep has seed 8"):
        milc.sweep(machine, GRID, seed=8, progress=False, checkpoint=ck)
    raw = bytearray(ck.read_bytes())
    raw[-3] ^= 0xFF
    ck.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="corrupt"):
        milc.sweep(machine, GRID, seed=7, progress=False, checkpoint=ck)
    (tmp_path / "other").write_bytes(b"hello\nworld\n")
    with pytest.raises(ValueError, match="not a sweep checkpoint"):
        milc.sweep(machine, GRID, checkpoint=tmp_path / "other", progress=False)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"grid": {}}, ValueError, "grid: expected at least one axis"),
        ({"grid": []}, ValueError, "grid: expected at least one point"),
        ({"grid": {"x": []}}, ValueError, r"grid\['x'\]: expected at least one value"),
        ({"grid": {"x": 3}}, TypeError, r"grid\['x'\]: expected a sequence"),
        ({"grid": {1: [1]}}, TypeError, "axis names"),
        ({"grid": "abc"}, TypeError, "grid: expected a mapping"),
        ({"executor": 0}, ValueError, "executor"),
        ({"executor": "dask"}, TypeError, "executor: expected None, an int"),
        ({"executor": True}, TypeError, "executor"),
        ({"seed": -1}, ValueError, "seed"),
        ({"chunksize": 0}, ValueError, "chunksize"),
        ({"chunksize": 2.0}, TypeError, "chunksize"),
        ({"chunksize": True}, TypeError, "chunksize"),
        ({"fn": 3}, TypeError, "fn: expected a callable"),
        ({"fn": lambda p, rng: p, "executor": 2}, TypeError, "fn: must be picklable"),
    ],
)
def test_bad_arguments(kwargs, exc, match):
    args = {"fn": machine, "grid": GRID, "progress": False} | kwargs
    with pytest.raises(exc, match=match):
        milc.sweep(**args)


def test_result_accessors(serial):
    with pytest.raises(KeyError, match="not a variable"):
        serial["nope"]
    res = milc.sweep(lambda p, rng: np.zeros(p), [1, 2], progress=False)
    with pytest.raises(ValueError, match="only equal shapes stack"):
        res["value"]
    assert pickle.loads(pickle.dumps(serial)).points == serial.points


def test_to_xarray(serial):
    xr = pytest.importorskip("xarray")
    ds = serial.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["draw"].dims == ("x", "k", "draw_dim0")
    np.testing.assert_array_equal(ds["max_e"].values, serial["max_e"])
    np.testing.assert_array_equal(ds["x"].values, GRID["x"])
    assert bool(ds["ok"].all())


# -- Dask ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    import dask

    with dask.config.set(milc.dask_worker_config()):  # read as the workers start
        cluster = distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # any free port: another cluster may hold Dask's 8787
            worker_dashboard_address=None,
        )
    client = distributed.Client(cluster, timeout=60)
    client.wait_for_workers(2, timeout=60)
    yield client
    client.close()
    cluster.close()


def _with_timeout(fn, seconds=120.0):
    box: dict[str, object] = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # reported in the test's thread
            box["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"the sweep did not finish within {seconds} s"
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    return box["value"]


def _worker_settings(dask_worker):
    return {
        "trim": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
        "omp": os.environ.get("OMP_NUM_THREADS"),
        "profiler": "profile" in dask_worker.periodic_callbacks,
    }


def test_dask_worker_config_in_effect_in_the_workers(dask_client):
    # glibc's adaptive mmap threshold (no MALLOC_TRIM_THRESHOLD_) and no stack sampling in
    # the worker processes; Dask's other defaults (one OpenMP thread) kept
    found = dask_client.run(_worker_settings)
    assert len(found) == 2
    for settings in found.values():
        assert settings == {"trim": None, "omp": "1", "profiler": False}


def test_dask_worker_config_keeps_dask_defaults_but_two():
    dask = pytest.importorskip("dask")
    default = dask.config.get("distributed.nanny.pre-spawn-environ")
    assert "MALLOC_TRIM_THRESHOLD_" in default  # what the configuration is there to drop
    conf = milc.dask_worker_config()
    assert conf["distributed.worker.profile.enabled"] is False
    env = conf["distributed.nanny.pre-spawn-environ"]
    assert env == {k: v for k, v in default.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    env["X"] = 1  # a fresh dict each call: Dask's own configuration is untouched
    assert "X" not in dask.config.get("distributed.nanny.pre-spawn-environ")
    assert "X" not in milc.dask_worker_config()["distributed.nanny.pre-spawn-environ"]


@pytest.mark.parametrize("chunksize", [1, 5])
def test_dask_bitwise_identical_and_failures(serial, dask_client, chunksize):
    ex = dask_client.get_executor()
    kw = {"executor": ex, "seed": 7, "progress": False, "chunksize": chunksize}
    same(_with_timeout(lambda: milc.sweep(machine, GRID, **kw)), serial)
    res = _with_timeout(lambda: milc.sweep(fails_at_two, GRID, **kw))
    assert [f.index for f in res.failures] == [(2, 0), (2, 1)]
    assert res.failures[0].error == "ValueError: x = 2 is not allowed"
    np.testing.assert_array_equal(res["draw"][:2], serial["draw"][:2])


def test_dask_executor_says_its_workers(dask_client):
    from milc._sweep import _slots

    assert _slots(dask_client.get_executor()) == 2  # two single-threaded workers


@pytest.mark.parametrize("chunksize", [1, 3])
def test_dask_survives_a_killed_worker(serial, dask_client, tmp_path, chunksize):
    fn = functools.partial(dies_once, marker=str(tmp_path / "marker"))
    ex = dask_client.get_executor()
    kw = {"executor": ex, "seed": 7, "progress": False, "chunksize": chunksize}
    res = _with_timeout(lambda: milc.sweep(fn, GRID, **kw))
    assert (tmp_path / "marker").exists()
    same(res, serial)


@pytest.mark.parametrize(
    ("study", "keys", "local"),
    [
        ("extra_fleet", ("from_nominal", "from_zero", "params"), True),
        # the local pool is checked on the fleet study, the prior study on the cluster
        ("extra_fleet_prior", ("first_theta", "trials_paper_commissioned",
                               "move_commissioned_healthy_d2", "move_commissioned_fault1_d2"),
         False),
    ],
)  # fmt: skip
def test_reproduce_same_numbers_serial_local_and_dask(dask_client, tmp_path, study, keys, local):
    from click.testing import CliRunner

    from milc.cli import main

    addr = dask_client.scheduler.address.replace("tcp://", "dask://")
    runs = {"serial": [], "local": ["--workers", "2"], "dask": ["--executor", addr]}
    if not local:
        del runs["local"]
    data = {}
    for name, extra in runs.items():
        out = tmp_path / name
        args = ["reproduce", "--quick", "--only", study, "--out", str(out), *extra]
        res = _with_timeout(lambda a=args: CliRunner().invoke(main, a))
        assert res.exit_code == 0, res.output
        with np.load(out / study / f"{study}.npz") as d:
            data[name] = {k: d[k] for k in keys}
    for name in sorted(set(runs) - {"serial"}):
        for k, v in data["serial"].items():
            np.testing.assert_array_equal(data[name][k], v)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--workers", "2", "--executor", "dask://x:1"], "exclude each other"),
        (["--executor", "nowhere"], "expected dask://HOST:PORT"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_reproduce_bad_executor_options(tmp_path, extra, match):
    from click.testing import CliRunner

    from milc.cli import main

    args = ["reproduce", "--quick", "--only", "b1", "--out", str(tmp_path / "o"), *extra]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2 and match in res.output
    assert not (tmp_path / "o").exists()


def test_connect_dask_bad_address():
    with pytest.raises(ValueError, match="address: expected dask://HOST:PORT"):
        _sweep.connect_dask("127.0.0.1:8786")
    with pytest.raises(TypeError, match="address"):
        _sweep.connect_dask(8786)
