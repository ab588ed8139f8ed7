"""milc.io: trial logs from CSV, .npz, MATLAB v5 and v7.3 / HDF5 with a mapping; clear errors
naming file, column and sample; feedforward writers; readers fuzzed on malformed files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mutations import mutate

import milc
from milc import io as mio

FS, N = 1000.0, 50
T = np.arange(N) / FS
RX, RY = np.sin(T * 20), np.cos(T * 30)
YX, YY = RX - 1e-3, RY + 2e-3
FX, FY = np.full(N, 0.5), np.linspace(0, 1, N)
COLS = {"t": T, "r_x": RX, "r_y": RY, "y_x": YX, "y_y": YY, "f_x": FX, "f_y": FY}
MAP = {
    "fs": FS,
    "axes": {"x": {"r": "RefX", "y": "PosX", "f": "FfX", "unit": "mm", "f_unit": "mN"},
             "y": {"r": "RefY", "e": "ErrY", "unit": "um"}},
}  # fmt: skip


def _csv(path, cols):
    names = list(cols)
    np.savetxt(path, np.column_stack([cols[k] for k in names]), delimiter=",",
               header=",".join(names), comments="", fmt="%.17g")  # fmt: skip
    return path


def _hdf5(path, cols, matlab=False):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=512 if matlab else 0) as h:
        for k, v in cols.items():
            h[k] = np.asarray(v)[None, :]  # MATLAB stores a vector as 1 × n
    if matlab:  # the 128-byte MATLAB header in the user block
        head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 ."
        with open(path, "r+b") as fh:
            fh.write(head.ljust(116) + b"\0" * 8 + b"\x00\x02IM")
    return path


def _writers(tmp_path):
    from scipy.io import savemat

    yield "csv", _csv(tmp_path / "t.csv", COLS)
    np.savez(tmp_path / "t.npz", **COLS)
    yield "npz", tmp_path / "t.npz"
    savemat(tmp_path / "t.mat", COLS)
    yield "mat", tmp_path / "t.mat"
    yield "h5", _hdf5(tmp_path / "t.h5", COLS)
    yield "mat73", _hdf5(tmp_path / "t73.mat", COLS, matlab=True)


def test_every_format_reads_the_same_log(tmp_path):
    for kind, path in _writers(tmp_path):
        log = mio.read_trial(path)
        assert log.axes == ("x", "y") and log.fs == FS and log.n == N, kind
        np.testing.assert_array_equal(log.r, np.c_[RX, RY])
        np.testing.assert_array_equal(log.e, np.c_[RX - YX, RY - YY])
        np.testing.assert_array_equal(log.f, np.c_[FX, FY])
        assert isinstance(log.reference, milc.reference.Reference)


def test_mapping_units_and_error_column(tmp_path):
    cols = {"RefX": RX * 1e3, "PosX": YX * 1e3, "FfX": FX * 1e3, "RefY": RY * 1e6,
            "ErrY": (RY - YY) * 1e6}  # fmt: skip
    path = _csv(tmp_path / "m.csv", cols)
    (tmp_path / "m.toml").write_text(
        'fs = 1000.0\n[axes.x]\nr = "RefX"\ny = "PosX"\nf = "FfX"\nunit = "mm"\nf_unit = "mN"\n'
        '[axes.y]\nr = "RefY"\ne = "ErrY"\nunit = "um"\n'
    )
    for m in (MAP, tmp_path / "m.toml", mio.read_mapping(tmp_path / "m.toml")):
        log = mio.read_trial(path, m)
        np.testing.assert_allclose(log.r, np.c_[RX, RY], rtol=1e-14)
        np.testing.assert_allclose(log.e, np.c_[RX - YX, RY - YY], rtol=1e-9, atol=1e-15)
        assert log.y is None and log.f is None  # y has no y column, so neither is stacked


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda c: c.pop("y_y"), r"axes.y: give the output column 'y' or the error 'e'"),
        (lambda c: c.__setitem__("y_x", np.r_[YX[:10], np.nan, YX[11:]]), "'y_x', sample 10"),
        (lambda c: c.__setitem__("t", np.r_[T[:5], T[5:] + 1e-4]), "'t', sample 5: not on a"),
        (lambda c: c.pop("t"), "sample rate is unknown"),
    ],
)
def test_bad_logs_name_the_file_column_and_sample(tmp_path, change, match):
    cols = dict(COLS)
    change(cols)
    path = _csv(tmp_path / "bad.csv", cols)
    with pytest.raises(mio.TrialLogError, match=match) as exc:
        mio.read_trial(path)
    assert str(path) in str(exc.value) or "mapping" in str(exc.value)


def test_other_bad_inputs(tmp_path):
    path = _csv(tmp_path / "t.csv", COLS)
    with pytest.raises(mio.TrialLogError, match="differs from the expected 2000"):
        mio.read_trial(path, fs=2000.0)
    with pytest.raises(mio.TrialLogError, match="column 'RefX' is missing"):
        mio.read_trial(path, MAP)
    text = path.read_text().splitlines()
    (tmp_path / "s.csv").write_text("\n".join([text[0], text[1], "1,2,x,4,5,6,7"]) + "\n")
    with pytest.raises(mio.TrialLogError, match="column 'r_y', sample 1: 'x' is not a number"):
        mio.read_trial(tmp_path / "s.csv")
    (tmp_path / "w.csv").write_text("\n".join([text[0], text[1], "1,2"]) + "\n")
    with pytest.raises(mio.TrialLogError, match="row 3 has 2 fields"):
        mio.read_trial(tmp_path / "w.csv")
    np.savez(tmp_path / "l.npz", **{**COLS, "y_x": YX[:-1]})
    with pytest.raises(mio.TrialLogError, match="'y_x' has 49 samples, expected 50"):
        mio.read_trial(tmp_path / "l.npz")
    with pytest.raises(mio.TrialLogError, match="unknown file type"):
        mio.read_trial(tmp_path / "t.xls")
    with pytest.raises(mio.TrialLogError, match="unknown unit 'inch'"):
        mio.read_trial(path, {"fs": FS, "axes": {"x": {"r": "r_x", "y": "y_x", "unit": "inch"}}})
    with pytest.raises(mio.TrialLogError, match="unknown keys"):
        mio.read_trial(path, {"fs": FS, "axes": {"x": {"r": "r_x", "yy": "y_x"}}})
    with pytest.raises(mio.TrialLogError, match="not valid TOML"):
        (tmp_path / "b.toml").write_text("fs = = 3")
        mio.read_mapping(tmp_path / "b.toml")


@pytest.mark.parametrize("suffix", [".csv", ".mat", ".npz"])
def test_feedforward_writers_round_trip(tmp_path, suffix):
    f = np.c_[FX, FY, -FY]
    path = mio.write_feedforward(tmp_path / f"ff{suffix}", f, FS, ["fx", "fy", "fz"])
    m = {
        "axes": {k: {"r": k} for k in ("fx", "fy", "fz")},
        "time": "t" if suffix == ".csv" else None,
    }
    if suffix != ".csv":
        del m["time"]
    log = mio.read_trial(path, m, output=False)
    np.testing.assert_array_equal(log.r, f)
    assert log.fs == FS
    with pytest.raises(ValueError, match="f: .*not finite|nan|NaN"):
        mio.write_feedforward(tmp_path / "x.csv", np.full((3, 1), np.nan), FS)
    with pytest.raises(ValueError, match="unknown feedforward format"):
        mio.write_feedforward(tmp_path / "x.txt", f, FS)


_SOURCES: list[tuple[str, bytes]] = []  # the valid files every example mutates
_FUZZ = settings(max_examples=40, deadline=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip


@_FUZZ
@given(data=st.data())
def test_readers_fuzzed_on_malformed_files(tmp_path, data):
    """Truncated, bit-flipped or spliced files: a TrialLog or a TrialLogError, nothing else."""
    src = tmp_path / "src"
    if not src.exists():
        src.mkdir()
        _SOURCES.extend((p.suffix, p.read_bytes()) for _, p in _writers(src))
    sources = _SOURCES
    suffix, raw = data.draw(st.sampled_from(sources))
    mutated = mutate(raw, data)
    path = tmp_path / f"fuzz{suffix}"
    path.write_bytes(mutated)
    try:
        log = mio.read_trial(path, fs=None)
    except mio.TrialLogError as exc:
        assert str(path) in str(exc) or "mapping" in str(exc)
    else:
        assert np.all(np.isfinite(log.r)) and log.r.shape[0] == log.e.shape[0]
