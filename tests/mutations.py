"""Malformed copies of a valid file for fuzzing readers: cut, one bit flipped, bytes spliced in."""

from __future__ import annotations

from hypothesis import strategies as st


def mutate(raw: bytes, data: st.DataObject) -> bytes:
    """A cut, bit-flipped or spliced copy of ``raw``, drawn from Hypothesis' ``data``."""
    k = data.draw(st.integers(0, max(len(raw) - 1, 0)))
    how = data.draw(st.sampled_from(["cut", "flip", "splice"]))
    if how == "cut":
        return raw[:k]
    if how == "flip":
        return raw[:k] + bytes([raw[k] ^ (1 << data.draw(st.integers(0, 7)))]) + raw[k + 1 :]
    return raw[:k] + data.draw(st.binary(min_size=1, max_size=40)) + raw[k:]
