"""A fleet's learnt θ as a prior for the next machine and a health check of each machine."""

from __future__ import annotations

import functools
import math
import numbers
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._theta import Theta, align
from ._validate import as_float_array, frozen

__all__ = ["FleetPrior", "HealthCheck"]

#: The ``"format"`` of a fleet-prior file, and the newest version this milc writes and reads.
PRIOR_FILE = "milc-fleet-prior"
PRIOR_FILE_VERSION = 2
#: The default false-alarm rate of :meth:`FleetPrior.check`.
FALSE_ALARM = 0.01

#: A campaign file's current θ and its basis' spec hash: set by :mod:`milc._campaign`, which
#: builds on this module (so this module does not import it).
_campaign_reader: Callable[[Path], tuple[Theta, str, bool]] | None = None


def _fraction(what: str, v: Any, lo_open: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise TypeError(f"{what}: expected a float, got {type(v).__name__}")
    x = float(v)
    if not (0 < x < 1 if lo_open else 0 <= x <= 1):
        bound = "0 < value < 1" if lo_open else "0 <= value <= 1"
        raise ValueError(f"{what}: expected {bound}, got {v!r}")
    return x


@dataclass(frozen=True)
class HealthCheck:
    """The result of :meth:`FleetPrior.check`: one machine's θ against its fleet.

    Parameters
    ----------
    z : Theta
        Per-parameter standard scores ``(θ_k − θ̄_k)/σ_k`` (σ_k = √Σ_kk).
    distance2 : float
        The squared Mahalanobis distance ``(θ − θ̄)ᵀΣ⁻¹(θ − θ̄)``.
    threshold : float
        The limit on ``distance2`` at the rate ``1 − √(1 − false_alarm)`` (see ``law``).
    false_alarm : float
        The false-alarm rate chosen: the distance test and the ``|z|`` test share it (Šidák),
        so a healthy machine fails either with probability at most ``false_alarm``.
    z_threshold : float
        The limit on every ``|z|`` at the rate ``1 − √(1 − false_alarm)`` shared among the nθ
        parameters (Šidák).
    outliers : tuple of str
        The parameters that make an outlier, largest ``|z|`` first: those beyond
        ``z_threshold``, or the largest one when only the distance exceeds its threshold.
        Empty for a healthy machine.
    law : str
        The law ``threshold`` is a quantile of: ``"chi2"`` (Σ taken as known) or
        ``"F (leave-one-out)"`` (calibrated on the fleet, :attr:`FleetPrior.calibration`).

    Examples
    --------
    >>> import milc
    >>> prior = milc.FleetPrior(milc.Theta([1.0, 0.1], ["m", "kv"]), [[1e-4, 0], [0, 1e-4]])
    >>> res = prior.check(milc.Theta([1.0, 0.2], ["m", "kv"]))
    >>> res.healthy, res.outliers, res.law
    (False, ('kv',), 'chi2')
    """

    z: Theta
    distance2: float
    threshold: float
    false_alarm: float
    z_threshold: float
    outliers: tuple[str, ...]
    law: str = "chi2"

    @property
    def healthy(self) -> bool:
        """``distance2 <= threshold`` and no ``|z|`` beyond ``z_threshold``."""
        return not self.outliers

    def summary(self) -> str:
        """One line per parameter beyond the threshold, or ``healthy``.

        Returns
        -------
        str
            ``healthy: …`` or ``outlier: …`` with the distance, its threshold and the rate,
            then one line ``name: z = …`` per parameter named.

        Examples
        --------
        >>> import milc
        >>> prior = milc.FleetPrior(milc.Theta([0.0], ["kv"]), [[1.0]])
        >>> print(prior.check(milc.Theta([9.0], ["kv"])).summary())  # doctest: +ELLIPSIS
        outlier: Mahalanobis d² = 81 (threshold ... at a false-alarm rate of 0.01)
          kv: z = +9
        """
        head = (
            f"Mahalanobis d² = {self.distance2:.4g} (threshold {self.threshold:.4g} at a "
            f"false-alarm rate of {self.false_alarm:g})"
        )
        if self.healthy:
            return f"healthy: {head}"
        lines = [f"outlier: {head}"]
        lines += [f"  {n}: z = {self.z[n]:+.3g}" for n in self.outliers]
        return "\n".join(lines)


def _calibrates(machines: int, k: int) -> bool:
    """Whether a fleet of ``machines`` estimating nθ = ``k`` parameters can calibrate the
    check: Hotelling's law needs m − nθ > 0 degrees of freedom, leaving one out needs more
    than the core's ``MIN_SAMPLES`` machines."""
    return machines > k and machines > _milc.MIN_SAMPLES


@functools.lru_cache(maxsize=64)
def _limits(alpha: float, k: int, m: int, calibration: float | None) -> tuple[float, float, str]:
    """:meth:`FleetPrior.thresholds` for α, nθ = k, m machines and a calibration (a prior's
    limits depend on nothing else: every check of one prior shares them)."""
    from scipy import stats

    a = -math.expm1(0.5 * math.log1p(-alpha))  # 1 − √(1 − α), accurate for small α
    per = -math.expm1(math.log1p(-a) / k)  # 1 − (1 − a)^(1/k)
    if calibration is not None:
        # c·k·F⁻¹(1 − a) with c·k·median(F) = the calibration: the k cancels
        nu = m - k
        d2 = calibration * float(stats.f.isf(a, k, nu)) / float(stats.f.median(k, nu))
        law = "F (leave-one-out)"
    else:
        d2, law = float(stats.chi2.isf(a, k)), "chi2"
    if m > 1:
        zt = math.sqrt(1 + 1 / m) * float(stats.t.isf(per / 2, m - 1))
    else:
        zt = float(stats.norm.isf(per / 2))
    return d2, zt, law


class FleetPrior:
    """A Gaussian prior N(θ̄, Σ) on named basis parameters, estimated from many machines.

    The learnt θ of a fleet of one machine type form a distribution: its centre and spread
    are the prior of the next machine's learning (``milc.BasisILC(..., prior=prior)``) and
    the yardstick of a machine's health (:meth:`check`).

    Parameters
    ----------
    mean : Theta
        The centre θ̄ with its names.
    cov : (nθ, nθ) array
        The covariance Σ in ``mean``'s order: symmetric positive definite.
    spec_hash : str, optional
        The :func:`milc.spec_hash` of the basis θ belongs to (None: unknown).
    machines : int
        How many machines the estimate is from (0: given, not estimated).
    shrinkage : float or None
        The shrinkage λ of the estimate (None: given, not estimated).
    calibration : float or None
        The median of the fleet's leave-one-out d² (:meth:`from_thetas`), which calibrates
        the check's threshold (None: the χ² law, Σ taken as known).

    Raises
    ------
    ValueError
        ``cov`` of the wrong shape, not finite, not symmetric or not positive definite (the
        message names the parameter where it can).

    Notes
    -----
    :meth:`from_thetas` estimates robustly, so that a few faulty machines do not move it: a
    first centre is the per-parameter median, σ_k = 1.4826·MAD_k, and Σ = S((1 − λ)R + λI)S
    with S = diag(σ) and R the correlation of the standard scores winsorised at ±2.5; the fixed
    shrinkage λ (default 0.2) toward the diagonal keeps Σ well conditioned with few
    machines; one reweighting step then takes the mean and covariance of the machines
    inside the 97.5 % ellipsoid. All of it is computed in the core, as is the calibration
    (the d² of each machine against the estimate from the others).

    Examples
    --------
    >>> import numpy as np, milc
    >>> rng = np.random.default_rng(0)
    >>> thetas = [milc.Theta([1.0, 0.1] + 0.01 * rng.standard_normal(2), ["m", "kv"])
    ...           for _ in range(30)]
    >>> prior = milc.FleetPrior.from_thetas(thetas)
    >>> prior.check(milc.Theta([1.0, 0.1], ["m", "kv"])).healthy
    True
    >>> prior.check(milc.Theta([1.0, 0.3], ["m", "kv"])).outliers
    ('kv',)
    """

    __slots__ = ("_core", "_spec_hash", "_machines", "_shrinkage", "_calibration")
    _core: _milc.FleetPrior
    _spec_hash: str | None
    _machines: int
    _shrinkage: float | None
    _calibration: float | None

    def __init__(
        self,
        mean: Theta,
        cov: ArrayLike,
        *,
        spec_hash: str | None = None,
        machines: int = 0,
        shrinkage: float | None = None,
        calibration: float | None = None,
    ) -> None:
        if not isinstance(mean, Theta):
            raise TypeError(f"mean: expected a milc.Theta, got {type(mean).__name__}")
        c = np.array(as_float_array("cov", cov), dtype=np.float64)
        if c.ndim != 2:
            raise ValueError(f"cov: expected shape ({len(mean)}, {len(mean)}), got {c.shape}")
        core = _milc.FleetPrior(list(mean.names), np.array(mean.values), c)
        self._init(core, spec_hash, machines, shrinkage, calibration)

    def _init(
        self, core: _milc.FleetPrior, spec_hash: Any, machines: Any, shrinkage: Any, cal: Any
    ) -> None:
        if spec_hash is not None and not isinstance(spec_hash, str):
            raise TypeError(f"spec_hash: expected a str or None, got {type(spec_hash).__name__}")
        if isinstance(machines, bool) or not isinstance(machines, numbers.Integral):
            raise TypeError(f"machines: expected an int, got {type(machines).__name__}")
        if machines < 0:
            raise ValueError(f"machines: expected >= 0, got {machines}")
        self._core = core
        self._spec_hash = spec_hash
        self._machines = int(machines)
        self._shrinkage = None if shrinkage is None else _fraction("shrinkage", shrinkage, False)
        if cal is not None:
            if isinstance(cal, bool) or not isinstance(cal, numbers.Real):
                raise TypeError(f"calibration: expected a float or None, got {type(cal).__name__}")
            cal = float(cal)
            if not (math.isfinite(cal) and cal > 0):
                raise ValueError(f"calibration: expected a finite value > 0, got {cal!r}")
            if not _calibrates(self._machines, len(core.names)):
                raise ValueError(
                    f"calibration: needs more machines than parameters ({len(core.names)}) "
                    f"and than {_milc.MIN_SAMPLES}, got machines={self._machines}"
                )
        self._calibration = None if cal is None else float(cal)

    @classmethod
    def _of(
        cls, core: _milc.FleetPrior, spec_hash: Any, machines: int, shr: Any, cal: Any
    ) -> FleetPrior:
        out = cls.__new__(cls)
        out._init(core, spec_hash, machines, shr, cal)
        return out

    # -- estimation ----------------------------------------------------------------------
    @classmethod
    def from_thetas(
        cls,
        thetas: Sequence[Theta],
        *,
        shrinkage: float = _milc.DEFAULT_SHRINKAGE,
        spec_hash: str | None = None,
    ) -> FleetPrior:
        """The robust estimate from the learnt θ of several machines.

        Parameters
        ----------
        thetas : sequence of Theta
            One per machine (at least 3), all with the same names (any order: matched to the
            first's by name).
        shrinkage : float
            λ in [0, 1]: the correlation is shrunk toward the identity by this fraction.
        spec_hash : str, optional
            The basis' :func:`milc.spec_hash`, stored with the prior.

        Returns
        -------
        FleetPrior
            With :attr:`calibration` when there are more machines than parameters: the
            median d² of each machine against the estimate from the others.

        Raises
        ------
        TypeError
            An element that is not a :class:`milc.Theta`.
        ValueError
            Fewer than 3 machines, names that differ between machines, a parameter with no
            spread (more than half the machines share its value).

        Examples
        --------
        >>> import numpy as np, milc
        >>> rng = np.random.default_rng(0)
        >>> fleet = [milc.Theta(rng.normal([1.0, 0.1], 0.01), ["m", "kv"]) for _ in range(20)]
        >>> prior = milc.FleetPrior.from_thetas(fleet)
        >>> prior.machines, prior.calibration is not None
        (20, True)
        """
        items = list(thetas)
        for i, t in enumerate(items):
            if not isinstance(t, Theta):
                raise TypeError(f"thetas[{i}]: expected a milc.Theta, got {type(t).__name__}")
        if not items:
            raise ValueError(f"thetas: expected at least {_milc.MIN_SAMPLES} machines, got 0")
        names = items[0].names
        rows = [align(t, names, f"thetas[{i}]")[0] for i, t in enumerate(items)]
        lam = _fraction("shrinkage", shrinkage, False)
        x = np.array(rows, dtype=np.float64)
        core = _milc.FleetPrior.from_samples(list(names), x, lam)
        cal = None
        if _calibrates(len(items), len(names)):
            cal = float(np.median(_milc.FleetPrior.leave_one_out(list(names), x, lam)))
        return cls._of(core, spec_hash, len(items), lam, cal)

    @classmethod
    def from_campaigns(
        cls,
        paths: Sequence[str | os.PathLike[str]],
        *,
        shrinkage: float = _milc.DEFAULT_SHRINKAGE,
    ) -> FleetPrior:
        """The estimate from the current θ of several campaign files (one per machine).

        Every campaign must learn the same basis: their :func:`milc.spec_hash` are compared,
        and the prior carries it. Each θ is read in the fleet's units
        (:attr:`milc.Campaign.fleet_theta`: times the machine's commissioning factors where
        it has them); every campaign must have factors, or none.

        Parameters
        ----------
        paths : sequence of path
            Campaign files, one per machine (:class:`milc.Campaign`).
        shrinkage : float
            As in :meth:`from_thetas`.

        Returns
        -------
        FleetPrior
            :meth:`from_thetas` of their current θ in the fleet's units, with their basis'
            hash.

        Raises
        ------
        ValueError
            Campaigns of different bases, or some with commissioning factors and some
            without (naming the first that differs), fewer than 3.
        milc.CampaignFileError
            A file that is not a readable campaign.

        Examples
        --------
        >>> import milc
        >>> # milc.FleetPrior.from_campaigns(["m01.milc", "m02.milc", "m03.milc"])
        """
        if _campaign_reader is None:  # pragma: no cover (milc imports milc._campaign)
            raise RuntimeError("milc._campaign is not imported")
        files = [Path(p) for p in paths]
        thetas: list[Theta] = []
        first: tuple[Path, str, bool] | None = None
        for p in files:
            theta, h, scaled = _campaign_reader(p)
            if first is None:
                first = (p, h, scaled)
            elif h != first[1]:
                raise ValueError(
                    f"{p}: learns the basis with hash {h}, not that of {first[0]} ({first[1]}): "
                    "a prior is of one basis"
                )
            elif scaled != first[2]:
                has = {True: "has commissioning factors", False: "has none"}
                raise ValueError(
                    f"{p}: {has[scaled]}, {first[0]} {has[first[2]]}: a prior's θ are in one "
                    "kind of units"
                )
            thetas.append(theta)
        return cls.from_thetas(
            thetas, shrinkage=shrinkage, spec_hash=None if first is None else first[1]
        )

    # -- properties ----------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names."""
        return tuple(self._core.names)

    @property
    def mean(self) -> Theta:
        """The centre θ̄ (robust: the mean of the inliers, when estimated)."""
        return Theta(self._core.mean, self.names)

    @property
    def cov(self) -> NDArray[np.float64]:
        """The covariance Σ, (nθ, nθ) in :attr:`names` order (read-only)."""
        return frozen(self._core.cov)

    @property
    def std(self) -> Theta:
        """The per-parameter spread σ_k = √Σ_kk."""
        return Theta(np.sqrt(np.diag(self._core.cov)), self.names)

    @property
    def spec_hash(self) -> str | None:
        """The basis' :func:`milc.spec_hash` (None: unknown)."""
        return self._spec_hash

    @property
    def machines(self) -> int:
        """How many machines the estimate is from (0: given directly)."""
        return self._machines

    @property
    def shrinkage(self) -> float | None:
        """The shrinkage λ of the estimate (None: given directly)."""
        return self._shrinkage

    @property
    def calibration(self) -> float | None:
        """The median leave-one-out d² of the fleet (None: the check uses the χ² law)."""
        return self._calibration

    def check_spec_hash(self, digest: str, what: str = "prior") -> None:
        """Refuse a basis other than the prior's.

        Parameters
        ----------
        digest : str
            The :func:`milc.spec_hash` of the basis to learn or check.
        what : str
            How the error message names the prior.

        Raises
        ------
        ValueError
            The prior has a basis hash and it is not ``digest``.

        Examples
        --------
        >>> import milc
        >>> prior = milc.FleetPrior(milc.Theta([1.0], ["m"]), [[1.0]], spec_hash="0" * 16)
        >>> prior.check_spec_hash("0" * 16)
        """
        if self._spec_hash is not None and self._spec_hash != digest:
            raise ValueError(
                f"{what}: a prior of the basis with hash {self._spec_hash}, not of this one "
                f"({digest})"
            )

    def scaled(self, factor: Any) -> FleetPrior:
        """The prior of the parameters scaled one by one: of ``factor ⊙ θ``.

        The centre becomes ``factor_k·θ̄_k`` and the covariance ``factor_k·factor_l·Σ_kl``;
        the z-scores and the d² of ``factor ⊙ θ`` against the result are those of ``θ``
        against this prior, so its calibration, machines, shrinkage and basis hash carry
        over. This is how a prior in units common to the fleet (e.g. per newton: each
        machine's θ times the motor-constant factor measured at commissioning of the axis
        whose force the column feeds) becomes the prior of one machine in its own units:
        ``prior.scaled(1 / s)`` with that machine's factors ``s``, to learn with
        (``milc.BasisILC(..., prior=...)``) and to check its θ against.

        Parameters
        ----------
        factor : Theta, mapping name → value, or (nθ,) array
            One factor per parameter, finite and > 0 (an array in :attr:`names` order; a
            ``Theta`` or a mapping naming every parameter).

        Returns
        -------
        FleetPrior
            The prior of ``factor ⊙ θ``.

        Raises
        ------
        ValueError
            A factor of the wrong shape, names that are not the prior's, a factor that is
            not finite or not > 0 (naming the parameter).
        TypeError
            A factor that is not real numbers.

        Examples
        --------
        >>> import milc
        >>> prior = milc.FleetPrior(milc.Theta([2.0, 0.1], ["m", "kv"]), [[1e-2, 0], [0, 1e-4]])
        >>> half = prior.scaled({"m": 0.5, "kv": 0.5})
        >>> half.mean
        Theta({'m': 1, 'kv': 0.05})
        >>> bool(half.check({"m": 1.0, "kv": 0.06}).distance2
        ...      == prior.check({"m": 2.0, "kv": 0.12}).distance2)
        True
        """
        s, _ = align(factor, self.names, "factor")
        for name, v in zip(self.names, s, strict=True):
            if not v > 0:
                raise ValueError(f"factor: expected values > 0, got {float(v)!r} for {name!r}")
        mean = s * self._core.mean
        cov = self._core.cov * np.outer(s, s)  # symmetric: s_k·s_l = s_l·s_k exactly
        core = _milc.FleetPrior(list(self.names), mean, cov)
        return FleetPrior._of(core, self._spec_hash, self._machines, self._shrinkage,
                              self._calibration)  # fmt: skip

    # -- the health check ----------------------------------------------------------------
    def thresholds(self, false_alarm: float = FALSE_ALARM) -> tuple[float, float, str]:
        """The check's limits on d² and on each ``|z|`` at a false-alarm rate.

        The two tests share the rate (Šidák): each is at ``a = 1 − √(1 − α)``, the ``|z|``
        test at ``1 − (1 − a)^(1/nθ)`` per parameter, so that a healthy machine fails either
        with probability at most α. The limit on d² is, with a :attr:`calibration` from m
        machines, ``c·nθ·F⁻¹(1 − a; nθ, ν)``, ν = m − nθ, the law of Hotelling's T² for a
        new machine with Σ estimated, its scale ``c`` set so that its median is the fleet's
        median leave-one-out d² (which accounts for the shrinkage and the reweighting);
        without one, the χ² quantile with nθ degrees of freedom (Σ known). The ``|z|``
        limit is Student's t with m − 1 degrees of freedom times √(1 + 1/m) from m > 1
        machines, the normal quantile for a prior given directly.

        Parameters
        ----------
        false_alarm : float
            α, 0 < α < 1.

        Returns
        -------
        (float, float, str)
            The limit on d², the limit on ``|z|`` and the law of the first (see
            :attr:`HealthCheck.law`).

        Raises
        ------
        ValueError
            α outside (0, 1).

        Examples
        --------
        >>> import milc
        >>> prior = milc.FleetPrior(milc.Theta([1.0, 2.0], ["m", "kv"]), [[1.0, 0], [0, 1.0]])
        >>> d2, z, law = prior.thresholds(0.05)
        >>> round(d2, 2), round(z, 2), law
        (7.35, 2.49, 'chi2')
        """
        alpha = _fraction("false_alarm", false_alarm)
        return _limits(alpha, len(self.names), self._machines, self._calibration)

    def check(self, theta: Any, *, false_alarm: float = FALSE_ALARM) -> HealthCheck:
        """One machine's θ against the fleet: z-scores and the Mahalanobis distance.

        Parameters
        ----------
        theta : Theta or mapping name → value
            The machine's learnt θ (matched by name).
        false_alarm : float
            The rate at which a healthy machine is flagged (0 < α < 1), shared by the
            distance and the ``|z|`` tests (:meth:`thresholds`).

        Returns
        -------
        HealthCheck

        Raises
        ------
        ValueError
            Names that are not the prior's, a non-finite value, α outside (0, 1).

        Examples
        --------
        >>> import milc
        >>> prior = milc.FleetPrior(milc.Theta([1.0, 0.1], ["m", "kv"]), [[1e-4, 0], [0, 1e-4]])
        >>> prior.check({"m": 1.005, "kv": 0.1}).healthy
        True
        """
        thr, zt, law = self.thresholds(false_alarm)
        values, _ = align(theta, self.names)
        z, d2 = self._core.check(np.ascontiguousarray(values, dtype=np.float64))
        order = np.argsort(-np.abs(z), kind="stable")
        out = [self.names[i] for i in order if abs(z[i]) > zt]
        if not out and d2 > thr:
            out = [self.names[int(order[0])]]
        a = float(false_alarm)
        return HealthCheck(Theta(z, self.names), float(d2), thr, a, zt, tuple(out), law)

    # -- files ---------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the prior as a fleet-prior file (JSON, written atomically).

        The file is one JSON object: ``"format": "milc-fleet-prior"``, ``"version": 2``,
        ``"milc"`` (the writer's version), ``"spec_hash"`` (16 hex digits or null),
        ``"names"``, ``"mean"`` (θ̄ in order), ``"cov"`` (Σ as a list of rows), ``"machines"``,
        ``"estimator"`` (``{"centre": "median", "spread": "1.4826·MAD", "correlation":
        "winsorised at ±2.5", "shrinkage": λ}``, or null for a prior given directly),
        ``"calibration"`` (``{"leave_one_out_median_d2": c}`` or null; version 2) and
        ``"sha256"``, the SHA-256 of the object's canonical JSON (sorted keys, no spaces)
        without that field. Numbers round-trip float64 exactly. Version 1 files (no
        ``"calibration"``) are read as priors without one.

        Parameters
        ----------
        path : path
            The file to write (replaced atomically).

        Raises
        ------
        OSError
            The file cannot be written.

        Examples
        --------
        >>> import milc, tempfile, pathlib
        >>> prior = milc.FleetPrior(milc.Theta([1.0], ["m"]), [[0.01]])
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "fleet.prior"
        >>> prior.save(path)
        >>> milc.FleetPrior.load(path) == prior
        True
        """
        from ._store import write_json_file

        est = None
        if self._shrinkage is not None:
            est = {
                "centre": "median",
                "spread": "1.4826·MAD",
                "correlation": f"winsorised at ±{_milc.HUBER_CLIP:g}",
                "shrinkage": self._shrinkage,
            }
        body: dict[str, Any] = {
            "format": PRIOR_FILE,
            "version": PRIOR_FILE_VERSION,
            "milc": _milc.__version__,
            "spec_hash": self._spec_hash,
            "names": list(self.names),
            "mean": [float(v) for v in self._core.mean],
            "cov": [[float(v) for v in row] for row in self._core.cov],
            "machines": self._machines,
            "estimator": est,
            "calibration": None
            if self._calibration is None
            else {"leave_one_out_median_d2": self._calibration},
        }
        write_json_file(path, body)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> FleetPrior:
        """Read a fleet-prior file (:meth:`save`; versions 1 and 2).

        Parameters
        ----------
        path : path
            The file.

        Returns
        -------
        FleetPrior

        Raises
        ------
        ValueError
            Not a fleet-prior file (naming what is wrong: not JSON, another format, a newer
            version, a checksum mismatch, a malformed field, a covariance that is not
            positive definite).

        Examples
        --------
        >>> import milc
        >>> # prior = milc.FleetPrior.load("fleet.prior")
        """
        from ._store import read_json_file

        p = Path(path)
        body = read_json_file(p, "prior file", PRIOR_FILE, PRIOR_FILE_VERSION)
        try:
            names = [str(n) for n in body["names"]]
            mean = np.array(body["mean"], dtype=np.float64)
            cov = np.array(body["cov"], dtype=np.float64)
            machines = body.get("machines", 0)
            est = body.get("estimator")
            shr = None if est is None else est["shrinkage"]
            cal = body.get("calibration")
            cal = None if cal is None else cal["leave_one_out_median_d2"]
            digest = body.get("spec_hash")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"prior file {p}: malformed ({exc!r})") from None
        try:
            return cls(
                Theta(mean, names),
                cov,
                spec_hash=digest,
                machines=machines,
                shrinkage=shr,
                calibration=cal,
            )
        except (TypeError, ValueError) as exc:
            raise ValueError(f"prior file {p}: {exc}") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FleetPrior):
            return NotImplemented
        return (
            self.names == other.names
            and np.array_equal(self._core.mean, other._core.mean)
            and np.array_equal(self._core.cov, other._core.cov)
            and (self._spec_hash, self._machines, self._shrinkage, self._calibration)
            == (other._spec_hash, other._machines, other._shrinkage, other._calibration)
        )

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, ...]:
        return (
            _rebuild,
            (
                self.mean,
                np.array(self._core.cov),
                self._spec_hash,
                self._machines,
                self._shrinkage,
                self._calibration,
            ),
        )

    def __repr__(self) -> str:
        src = f"{self._machines} machines" if self._machines else "given"
        return f"FleetPrior(ntheta={len(self.names)}, {src}, spec_hash={self._spec_hash!r})"


def _rebuild(
    mean: Theta,
    cov: NDArray[np.float64],
    digest: str | None,
    m: int,
    shr: float | None,
    cal: float | None = None,
) -> FleetPrior:
    return FleetPrior(mean, cov, spec_hash=digest, machines=m, shrinkage=shr, calibration=cal)
