"""Atomic, checksummed, locked files: the storage under :class:`milc.Campaign`.

A store is one zip archive of ``manifest.json`` (plain JSON) and NumPy ``.npy`` arrays, so
any language with a zip and a JSON reader can open it (NumPy's ``.npy`` header is a short
text line). The manifest lists the SHA-256 of every array member and its own SHA-256 (of
its canonical JSON without that field). Writes go to a temporary file in the same folder,
are flushed and fsynced, then renamed over the old file (``os.replace``) and the folder is
fsynced: a crash at any moment leaves the old file or the new one. An exclusive
``fcntl.flock`` on a side file ``<path>.lock`` serialises writers across processes.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import hashlib
import io
import json
import os
import re
import time
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._errors import MilcError
from ._validate import as_nonnegative

__all__ = [
    "MAX_BYTES",
    "StoreError",
    "commit_atomic",
    "discard",
    "file_lock",
    "prepare_atomic",
    "read_store",
    "target",
    "write_atomic",
    "write_store",
]

MANIFEST = "manifest.json"


class StoreError(MilcError, ValueError):
    """A file that is not a readable, intact store (truncated, altered, foreign)."""


def _canonical(d: Mapping[str, Any]) -> bytes:
    return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def write_json_file(path: str | os.PathLike[str], body: dict[str, Any]) -> None:
    """Write ``body`` with its ``"sha256"`` (of the canonical JSON without it) atomically."""
    body = dict(body)
    body["sha256"] = _sha(_canonical(body))
    write_atomic(path, (json.dumps(body, indent=1, ensure_ascii=False) + "\n").encode())


def read_json_file(
    path: str | os.PathLike[str], what: str, fmt: str, newest: int
) -> dict[str, Any]:
    """The object of a versioned JSON file of ``"format"`` ``fmt`` (version 1 … ``newest``),
    its ``"sha256"`` checked and removed; ValueError naming ``what`` and the file otherwise."""
    p = Path(path)
    try:
        body = json.loads(p.read_bytes())
    except FileNotFoundError:
        raise ValueError(f"{what} {p}: no such file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{what} {p}: not JSON ({exc})") from None
    if not isinstance(body, dict) or body.get("format") != fmt:
        raise ValueError(f'{what} {p}: not a {what} (expected "format": "{fmt}")')
    version = body.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ValueError(f"{what} {p}: expected a version >= 1, got {version!r}")
    if version > newest:
        raise ValueError(
            f"{what} {p}: version {version} is newer than this milc reads ({newest}); upgrade milc"
        )
    stored = body.pop("sha256", None)
    if stored is not None and stored != _sha(_canonical(body)):
        raise ValueError(f"{what} {p}: the SHA-256 does not match (altered or damaged file)")
    return body


def _npy(a: NDArray[Any]) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


#: The largest store :func:`read_store` reads (bytes on disk, and unpacked): 1 GiB, far above
#: any campaign (a 3×3 model of 6500 samples and 10 000 decisions is a few MB).
MAX_BYTES = 1 << 30


def target(path: str | os.PathLike[str]) -> Path:
    """The file a write to ``path`` replaces: symbolic links resolved (the link stays and
    its target is written), ValueError when that is not a regular file (a folder, a FIFO,
    a device: a rename would replace it)."""
    p = Path(os.path.realpath(path))
    if p.exists() and not p.is_file():
        raise ValueError(
            f"{path}: not a regular file (a folder, FIFO or device); milc writes only regular files"
        )
    return p


def prepare_atomic(path: str | os.PathLike[str], data: bytes) -> tuple[Path, Path]:
    """The first half of :func:`write_atomic`: ``data`` in a flushed, fsynced temporary
    file beside the file ``path`` resolves to; returns (temporary, target). Nothing visible
    changes; every failure of a full disk or a read-only folder happens here."""
    p = target(path)
    if not p.parent.is_dir():
        raise FileNotFoundError(f"{path}: the folder {p.parent} does not exist")
    tmp = p.parent / f".{p.name}.{os.getpid()}.{time.monotonic_ns()}.tmp"
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return tmp, p


def commit_atomic(prepared: tuple[Path, Path]) -> None:
    """The second half of :func:`write_atomic`: rename the temporary over the target and
    fsync the folder."""
    tmp, p = prepared
    try:
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(p.parent)


def discard(prepared: tuple[Path, Path]) -> None:
    """Remove a prepared temporary that will not be committed."""
    with contextlib.suppress(OSError):
        prepared[0].unlink()


def write_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temporary file in the same folder, fsync,
    ``os.replace``, fsync of the folder. A symbolic link is written through (its target is
    replaced); a path that resolves to anything but a regular file is refused (ValueError)."""
    commit_atomic(prepare_atomic(path, data))


def remove_stale_temporaries(path: str | os.PathLike[str]) -> None:
    """Delete temporary files a killed writer of ``path`` left behind (call with the lock)."""
    p = Path(os.path.realpath(path))
    mine = re.compile(rf"\.{re.escape(p.name)}\.\d+\.\d+\.tmp")  # not another file's
    for tmp in p.parent.glob(f".{glob.escape(p.name)}.*.tmp"):
        if not mine.fullmatch(tmp.name):
            continue
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_store(
    path: str | os.PathLike[str], manifest: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]
) -> str:
    """Write a store atomically; returns the manifest's SHA-256."""
    blobs = {f"{k}.npy": _npy(v) for k, v in arrays.items()}
    body = dict(manifest)
    body["checksums"] = {k: _sha(b) for k, b in sorted(blobs.items())}
    body.pop("sha256", None)
    digest = _sha(_canonical(body))
    body["sha256"] = digest
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr(MANIFEST, json.dumps(body, indent=1, allow_nan=False))
        for k, b in blobs.items():
            z.writestr(k, b)
    write_atomic(path, buf.getvalue())
    return digest


def read_store(
    path: str | os.PathLike[str],
) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The manifest (with its ``sha256``) and the arrays of a store, every checksum
    verified; StoreError naming the file and what is wrong otherwise."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise StoreError(
                f"{p}: {size} bytes, larger than any milc file ({MAX_BYTES} bytes at most)"
            )
        raw = p.read_bytes()
    except FileNotFoundError:
        raise StoreError(f"{p}: no such file") from None
    except OSError as exc:
        raise StoreError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            names = set(z.namelist())
            unpacked = sum(i.file_size for i in z.infolist())
            if unpacked > MAX_BYTES:
                raise StoreError(
                    f"{p}: unpacks to {unpacked} bytes, more than any milc file holds "
                    f"({MAX_BYTES} bytes at most)"
                )
            if MANIFEST not in names:
                raise StoreError(f"{p}: not a milc file (no {MANIFEST} inside)")
            body = json.loads(z.read(MANIFEST))
            if not isinstance(body, dict):
                raise StoreError(f"{p}: {MANIFEST} is not a JSON object")
            sums = body.get("checksums")
            stored = body.pop("sha256", None)
            if not isinstance(sums, dict) or stored != _sha(_canonical(body)):
                raise StoreError(f"{p}: the manifest's SHA-256 does not match (altered file)")
            body["sha256"] = stored
            arrays: dict[str, NDArray[Any]] = {}
            for member, want in sums.items():
                if member not in names:
                    raise StoreError(f"{p}: member {member!r} is missing")
                b = z.read(member)
                if _sha(b) != want:
                    raise StoreError(f"{p}: member {member!r}: SHA-256 mismatch (altered file)")
                arrays[member.removesuffix(".npy")] = np.load(io.BytesIO(b), allow_pickle=False)
    except StoreError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
        raise StoreError(f"{p}: damaged or truncated archive ({exc})") from None
    except Exception as exc:  # any decoder failure on a damaged file
        raise StoreError(f"{p}: damaged file ({type(exc).__name__}: {exc})") from None
    return body, arrays


@contextlib.contextmanager
def file_lock(path: str | os.PathLike[str], timeout: float) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``<path>.lock``; TimeoutError after ``timeout`` s.

    The kernel releases the lock when the holder dies, so a killed process never leaves a
    campaign locked.
    """
    wait = as_nonnegative("lock_timeout", timeout)
    lock = Path(f"{os.path.realpath(path)}.lock")
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise TimeoutError(
                        f"{path}: another process is learning into this campaign (lock "
                        f"{lock} held for more than {timeout:g} s); try again when it is done"
                    ) from None
                time.sleep(0.02)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
