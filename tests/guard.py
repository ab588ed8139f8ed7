"""A per-call deadline for tests of untrusted inputs: a call that hangs fails its test
instead of stalling the suite (a thread, so it also catches a hang inside the extension,
where a signal would wait for the call to return)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import pytest

#: What the public API documents for bad input (a Rust panic is a BaseException, not these).
DOCUMENTED = (ValueError, TypeError, MemoryError)


def within(seconds: float, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, failing the test when it takes longer than ``seconds``;
    its exception (if any) is re-raised here."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # a panic too: the caller decides
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    if t.is_alive():
        pytest.fail(f"{getattr(fn, '__qualname__', fn)!s} did not return within {seconds} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


def outcome(fn: Callable[..., Any], *args: Any, seconds: float = 20.0, **kwargs: Any) -> Any:
    """The result of a call that must return, or raise one of :data:`DOCUMENTED` (returned
    as the exception), within ``seconds``; anything else (a panic, another type) fails."""
    try:
        return within(seconds, fn, *args, **kwargs)
    except DOCUMENTED as exc:
        return exc
    except BaseException as exc:
        pytest.fail(f"undocumented {type(exc).__module__}.{type(exc).__name__}: {exc}")
