"""Profile generators: rest-to-rest moves of a 7th-order polynomial or of piecewise-constant
snap (time-optimal under bounds, Lambrechts, Boerlage & Steinbuch 2005)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_choice, as_positive, as_positive_int, as_real
from ._piecewise import Reference, _broadcast, _build, _Piece

#: The shapes of :func:`point_to_point`'s moves.
PROFILES = ("poly7", "snap")
_POLY7 = np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0])  # s(u), s(0)=0, s(1)=1


def _check_inside(name: str, end: NDArray[np.float64], n: int, fs: float) -> None:
    last = (n - 1) / fs
    for ch, te in enumerate(end):
        if te > last * (1 + 1e-12) + 1e-15:
            raise ValueError(
                f"{name}: the move of channel {ch} ends at t = {te:g} s, after the last sample "
                f"t = {last:g} s of the trial (n = {n}, fs = {fs:g}; times are in seconds)"
            )


def _poly7_piece(distance: float, duration: float, start: float) -> _Piece:
    """(Fig. III.1) s(u) = 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷: rest to rest, jerk continuous."""
    with np.errstate(over="ignore", invalid="ignore"):
        coefs = distance * _POLY7[None, :]
    return _Piece(np.array([start, start + duration]), coefs, distance)


def _snap_piece(
    distance: float, t1: float, t2: float, t3: float, t4: float, start: float
) -> _Piece:
    """Integrate the 15-segment piecewise-constant snap of the symmetric 4th-order profile.

    Snap pattern (Lambrechts et al. 2005): +s t1, 0 t2, −s t1, 0 t3, −s t1, 0 t2, +s t1,
    0 t4, then the mirror image with opposite signs. The snap ŝ is chosen such that the
    profile covers exactly ``distance`` (it equals the bound when the times come from it).
    """
    pattern = [
        (1, t1), (0, t2), (-1, t1), (0, t3), (-1, t1), (0, t2), (1, t1), (0, t4),
        (-1, t1), (0, t2), (1, t1), (0, t3), (1, t1), (0, t2), (-1, t1),
    ]  # fmt: skip
    # distance covered with unit snap: D = s t1 (t1+t2) (Tj + t3) (Ta + t4)
    tj = 2 * t1 + t2
    ta = 2 * tj + t3
    with np.errstate(all="ignore"):
        unit = np.float64(t1) * (t1 + t2) * (tj + t3) * (ta + t4)
        s = float(np.float64(distance) / unit) if unit > 0 else math.inf
    if not math.isfinite(s):
        raise ValueError(
            f"reference: the snap of a move of distance {distance!r} in {ta + t4:g} s is not "
            "finite in float64: a distance, a duration or a bound is too extreme"
        )
    with np.errstate(all="ignore"):  # an overflow becomes inf: _Piece says so
        breaks = [start]
        coefs = []
        x = np.zeros(4)  # pos, vel, acc, jerk at the segment start
        for sign, hf in pattern:
            if hf <= 0:
                continue
            h = np.float64(hf)  # inf on overflow (then ValueError), never OverflowError
            sn = sign * s
            # p(τ) = x0 + x1 τ + x2 τ²/2 + x3 τ³/6 + sn τ⁴/24, τ = u h
            coefs.append([x[0], x[1] * h, x[2] * h**2 / 2, x[3] * h**3 / 6, sn * h**4 / 24])
            x = np.array(
                [
                    x[0] + x[1] * h + x[2] * h**2 / 2 + x[3] * h**3 / 6 + sn * h**4 / 24,
                    x[1] + x[2] * h + x[3] * h**2 / 2 + sn * h**3 / 6,
                    x[2] + x[3] * h + sn * h**2 / 2,
                    x[3] + sn * h,
                ]
            )
            breaks.append(breaks[-1] + h)
        return _Piece(np.array(breaks), np.array(coefs), distance)


# ---- constructors ----------------------------------------------------------------------------
def point_to_point(
    distance: ArrayLike,
    duration: ArrayLike,
    start: ArrayLike,
    n: int,
    fs: float,
    initial: ArrayLike = 0.0,
    profile: str = "poly7",
    names: Sequence[str] | None = None,
) -> Reference:
    """One rest-to-rest move per channel; every argument a scalar or one value per channel.

    Channel ``ch`` sits at ``initial[ch]`` until ``start[ch]`` (seconds), moves by
    ``distance[ch]`` in ``duration[ch]`` seconds and rests at ``initial + distance`` until the
    end of the trial of ``n`` samples at ``fs`` Hz. A move must end within the trial.

    Parameters
    ----------
    distance : float or array_like
        The move of each channel (m, or the channel's unit).
    duration : float or array_like
        The time each move takes (s).
    start : float or array_like
        When each move starts (s from the trial's start).
    n : int
        Samples per trial.
    fs : float
        Sampling frequency (Hz).
    initial : float or array_like, default 0.0
        Each channel's position before its move.
    profile : {"poly7", "snap"}, default "poly7"
        ``"poly7"``: r = r0 + D·s(τ/T), s(u) = 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷: velocity,
        acceleration and jerk vanish at both ends (continuous jerk; the paper's 7th-order
        setpoints, Fig. III.1); snap jumps at the ends. ``"snap"``: the symmetric 4th-order
        profile of :func:`snap_limited` with all 15 segments of equal length h = T/15
        (piecewise-constant snap; continuous jerk): ``|snap| = D/(64 h⁴)``, peak jerk
        D/(64 h³), acceleration D/(32 h²), velocity D/(8 h) = 1.875 D/T (poly7: 2.1875 D/T).
    names : sequence of str, optional
        The channel names (default ``x, y, z``, see :attr:`Reference.names`).

    Returns
    -------
    Reference
        The setpoints: positions and their derivatives, channel by channel.

    Raises
    ------
    ValueError
        An unknown profile, a move that does not end within the trial, or values that are not
        finite or of another number of channels.

    Examples
    --------
    Two axes, 10 mm and −5 mm, starting at 10 and 20 ms, sampled at 10 kHz:

    >>> from milc import reference as R
    >>> r = R.point_to_point([0.01, -0.005], [0.05, 0.04], [0.01, 0.02], 1000, 1e4,
    ...                      names=["x", "y"])
    >>> r
    Reference(channels=2, names=['x', 'y'], n=1000, fs=10000, t0=0, moves=[1, 1])
    >>> r.at(0.035).pos  # halfway through X's move
    array([[ 0.005     , -0.00121511]])
    """
    as_choice("profile", profile, PROFILES)
    n = as_positive_int("n", n)
    fs = as_positive("fs", fs)
    c, a = _broadcast(distance=distance, duration=duration, start=start, initial=initial)
    if np.any(a["duration"] <= 0):
        raise ValueError(f"duration: expected durations > 0 s, got {a['duration'].tolist()}")
    if np.any(a["start"] < 0):
        raise ValueError(f"start: expected start times >= 0 s, got {a['start'].tolist()}")
    with np.errstate(over="ignore"):
        end = a["start"] + a["duration"]
    if not np.all(np.isfinite(end)):
        raise ValueError(f"start, duration: the moves end at {end.tolist()} s, beyond float64")
    _check_inside("duration", np.where(a["distance"] != 0, end, 0.0), n, fs)
    pieces: list[_Piece | None] = []
    for ch in range(c):
        d, T, t0 = float(a["distance"][ch]), float(a["duration"][ch]), float(a["start"][ch])
        if d == 0.0:
            pieces.append(None)
        elif profile == "poly7":
            pieces.append(_poly7_piece(d, T, t0))
        else:
            h = T / 15
            pieces.append(_snap_piece(d, h, h, h, h, t0))
    return _build(a["initial"], pieces, n, fs, names)


class SnapDurations(NamedTuple):
    """Segment durations (s) of the symmetric 4th-order profile, as
    :func:`snap_limited_durations` returns them; the move lasts 8 t1 + 4 t2 + 2 t3 + t4.

    Parameters
    ----------
    t1 : float
        Snap segment.
    t2 : float
        Constant-jerk segment.
    t3 : float
        Constant-acceleration segment.
    t4 : float
        Constant-velocity segment.

    Examples
    --------
    >>> from milc.reference import SnapDurations
    >>> d = SnapDurations(1e-3, 2e-3, 0.0, 5e-3)
    >>> round(8 * d.t1 + 4 * d.t2 + 2 * d.t3 + d.t4, 12)  # the move's duration, s
    0.021
    """

    t1: float
    t2: float
    t3: float
    t4: float


def snap_limited_durations(
    distance: float, vmax: float, amax: float, jmax: float, smax: float
) -> SnapDurations:
    """Segment durations (t1, t2, t3, t4) of the time-optimal symmetric 4th-order profile.

    Derived as in Lambrechts, Boerlage & Steinbuch (2005), section 3: snap ±ŝ for t1
    (jerk ramps), constant jerk for t2, constant acceleration for t3, constant velocity for
    t4; the move lasts 8 t1 + 4 t2 + 2 t3 + t4. Each duration is the largest the bounds allow
    given the previous ones, with the later segments zero:

        j = ŝ t1,  a = j (t1 + t2),  v = a (2 t1 + t2 + t3),  D = v (2 (2 t1 + t2) + t3 + t4)

        t1 = min(ĵ/ŝ, √(â/ŝ), ∛(v̂/(2ŝ)), ⁴√(D/(8ŝ)))
        t2 = min(â/j − t1, root of v = v̂, root of D(t3 = t4 = 0) = D)
        t3 = min(v̂/a − Tj, root of D(t4 = 0) = D),  Tj = 2 t1 + t2
        t4 = D/v − (2 Tj + t3)

    ``distance`` may be negative (the profile is mirrored); the bounds must be > 0.
    """
    D = abs(as_real("distance", distance))
    v, a, j, s = (as_positive(k, x) for k, x in (("vmax", vmax), ("amax", amax),
                                                ("jmax", jmax), ("smax", smax)))  # fmt: skip
    if D == 0:
        return SnapDurations(0.0, 0.0, 0.0, 0.0)
    t1 = min(j / s, math.sqrt(a / s), (v / (2 * s)) ** (1 / 3), (D / (8 * s)) ** 0.25)
    jj = s * t1
    # t2: acceleration bound; velocity bound (quadratic); distance bound (cubic, monotone).
    c_acc = a / jj - t1
    c_vel = (-3 * t1 + math.sqrt(t1 * t1 + 4 * v / jj)) / 2

    def dist2(t2: float) -> float:
        return float(2 * jj * (t1 + t2) * (2 * t1 + t2) ** 2 - D)

    c_pos = _root_increasing(dist2, 0.0, max(t1, (D / jj) ** (1 / 3)))
    t2 = max(0.0, min(c_acc, c_vel, c_pos))
    acc = jj * (t1 + t2)
    tj = 2 * t1 + t2
    c_vel3 = v / acc - tj
    c_pos3 = (-3 * tj + math.sqrt(tj * tj + 4 * D / acc)) / 2
    t3 = max(0.0, min(c_vel3, c_pos3))
    vel = acc * (tj + t3)
    t4 = max(0.0, D / vel - (2 * tj + t3))
    return SnapDurations(t1, t2, t3, t4)


def _root_increasing(f: Any, lo: float, hi: float) -> float:
    """Root of an increasing function on [lo, ∞) by bracketing and bisection (to machine eps)."""
    if f(lo) >= 0:
        return lo
    while f(hi) < 0:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if f(mid) < 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def snap_limited(
    distance: ArrayLike,
    vmax: ArrayLike,
    amax: ArrayLike,
    jmax: ArrayLike,
    smax: ArrayLike,
    start: ArrayLike,
    n: int,
    fs: float,
    initial: ArrayLike = 0.0,
    discrete: bool = False,
    names: Sequence[str] | None = None,
) -> Reference:
    """Time-optimal symmetric snap-limited (4th-order) rest-to-rest moves, one per channel.

    Piecewise-constant snap in (up to) 15 segments whose durations are solved from the bounds
    ``|v| <= vmax``, ``|a| <= amax``, ``|j| <= jmax``, ``|s| <= smax`` (see
    :func:`snap_limited_durations`, Lambrechts, Boerlage & Steinbuch 2005). Every argument is
    a scalar or one value per channel; times in seconds; a move must end within the trial.

    ``discrete=True`` rounds t1 … t4 up to whole samples (1/fs) and lowers the snap so that
    the distance stays exact (Lambrechts' discrete-time variant): every segment then starts on
    a sample (if ``start`` does) and the bounds still hold, because the peak snap, jerk,
    acceleration and velocity, D/(t1(t1+t2)(Tj+t3)(Ta+t4)), D/((t1+t2)(Tj+t3)(Ta+t4)),
    D/((Tj+t3)(Ta+t4)) and D/(Ta+t4), all decrease when any duration grows.
    """
    if not isinstance(discrete, bool):
        raise TypeError(f"discrete: expected a bool, got {type(discrete).__name__}")
    n = as_positive_int("n", n)
    fs = as_positive("fs", fs)
    c, a = _broadcast(distance=distance, vmax=vmax, amax=amax, jmax=jmax, smax=smax,
                      start=start, initial=initial)  # fmt: skip
    for k in ("vmax", "amax", "jmax", "smax"):
        if np.any(a[k] <= 0):
            raise ValueError(f"{k}: expected bounds > 0, got {a[k].tolist()}")
    if np.any(a["start"] < 0):
        raise ValueError(f"start: expected start times >= 0 s, got {a['start'].tolist()}")
    pieces: list[_Piece | None] = []
    ends = np.array(a["start"], copy=True)
    for ch in range(c):
        d = float(a["distance"][ch])
        if d == 0.0:
            pieces.append(None)
            continue
        t1, t2, t3, t4 = snap_limited_durations(
            d, a["vmax"][ch], a["amax"][ch], a["jmax"][ch], a["smax"][ch]
        )
        if discrete:
            t1, t2, t3, t4 = (math.ceil(x * fs * (1 - 1e-12)) / fs for x in (t1, t2, t3, t4))
        ends[ch] += 8 * t1 + 4 * t2 + 2 * t3 + t4
        pieces.append(_snap_piece(d, t1, t2, t3, t4, float(a["start"][ch])))
    _check_inside("distance", ends, n, fs)
    return _build(a["initial"], pieces, n, fs, names)
