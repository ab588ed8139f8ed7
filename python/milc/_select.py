"""Automatic basis selection from trial data: a candidate library of builder terms and a
group-sparse forward–backward greedy selector on the lifted problem (II.8, II.13–II.14, V.1).

Each candidate is one column of Ψ, a *group* of terms on one or more rows that enter (and
leave) the basis together. The selector fits the measured error of a few trials with the
learnt feedforward, adds the candidate that most lowers the weighted residual (orthogonal
matching pursuit on the whitened ``We^½ JΨ``), removes the columns a later one has made
redundant, and judges every state on held-out setpoints. The path runs in the core
(``milc_core::select``); this module evaluates the candidates and names the result.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _milc
from ._builder import BasisSpec
from ._ilc import _check_J, _weight
from ._operators import BlockToeplitz
from ._theta import Theta
from ._trials import TrialHistory
from ._validate import as_float, as_float_array, as_int, as_names, as_positive
from .reference import Reference

__all__ = ["Selection", "SelectionStep", "candidate_library", "select_basis"]

#: Derivative orders of every axis a candidate library offers (``pos`` is a stiffness term).
_ORDERS = tuple(o for o in _milc.ORDERS if o != "pos")


def candidate_library(
    channels: Sequence[str],
    rows: Sequence[str] | None = None,
    *,
    powers: Sequence[int] = (1, 2, 3),
    snap: bool = True,
    friction: bool = True,
    cross: bool = True,
    acc_pos: bool = True,
    offset: bool = True,
    periodic: Mapping[str, float] | None = None,
    shift: float = 0.0,
) -> BasisSpec:
    """A candidate set of builder terms for :func:`select_basis`, as one :class:`BasisSpec`.

    Parameters
    ----------
    channels : sequence of str
        The reference's channel names (``x, y, z``, …); the terms use ``pos_x``, ``vel_x``, ….
    rows : sequence of str, optional
        The input rows of Ψ, one per channel in the same order (default: the channels). Row
        k is the input that drives channel k (its own axis).
    powers : sequence of int
        Exponents p >= 1 of the position terms ``pos_c^p`` of every axis on every row
        (stiffness, position-dependent forces).
    snap : bool
        Include ``snap_c`` (the 4th derivative) besides ``vel_c``, ``acc_c``, ``jerk_c``.
    friction : bool
        Include ``sign(vel_k)`` on each row k (Coulomb friction of its own axis).
    cross : bool
        Include products ``pos_a*pos_b`` (a < b) of positions on every row.
    acc_pos : bool
        Include products ``acc_a*pos_b`` of every axis pair (a = b too) on every row: an
        inertia coupling that depends on the position, a force constant that varies with the
        stroke.
    offset : bool
        Include a constant on each row (gravity, a bias force).
    periodic : mapping of str to float, optional
        Pitches p > 0 of position-periodic forces, by channel: for each channel c given,
        ``sin(2*pi*pos_c/p)`` and ``cos(2*pi*pos_c/p)`` on every row (motor cogging or force
        ripple whose pitch is known from the actuator, amplitude and phase unknown). p is in
        the units of the reference's positions.
    shift : float
        Time shift in samples of the spec (:attr:`BasisSpec.shift`).

    Returns
    -------
    BasisSpec
        One column per candidate, named ``"row:term"``.

    Raises
    ------
    ValueError
        Repeated or empty names, a row count that differs from the channel count, a
        power < 1, a ``periodic`` channel that is not one of ``channels`` or a pitch that is
        not a finite number > 0.
    TypeError
        A name that is not a string, a power that is not an integer, ``periodic`` not a
        mapping or a pitch that is not a real number.

    Notes
    -----
    On every row: the derivatives ``vel, acc, jerk (, snap)`` of every axis (mass, damping,
    cross-axis inertia coupling), ``pos_c^p`` for every axis and power, then the optional
    groups. With c channels and the defaults that is c·(4c + 3c + c(c−1)/2 + c² + 2)
    candidates (105 for three axes); ``periodic`` adds 2 per channel given on each row. Any
    phase φ of a periodic force a·sin(2π·pos/p + φ) is a combination of the sine and the
    cosine (a·cos φ and a·sin φ), so the pair expresses it linearly in θ (II.8).

    Examples
    --------
    >>> import milc
    >>> lib = milc.candidate_library(["x", "y"], powers=(1,), snap=False, cross=False,
    ...                              acc_pos=False)
    >>> lib.ntheta, lib.names[:4]
    (20, ('x:vel_x', 'x:acc_x', 'x:jerk_x', 'x:vel_y'))

    A periodic force of pitch 0.8 mm on z (cogging): its sine and cosine on every row.

    >>> lib = milc.candidate_library(["z"], periodic={"z": 8e-4})
    >>> [nm for nm in lib.names if "pi" in nm]
    ['z:sin(2*pi*pos_z/0.0008)', 'z:cos(2*pi*pos_z/0.0008)']
    """
    ch = as_names("channels", channels)
    rw = ch if rows is None else as_names("rows", rows, len(ch))
    pw = []
    for k, p in enumerate(powers):
        pw.append(as_int(f"powers[{k}]", p, 1))
    orders = _ORDERS if snap else tuple(o for o in _ORDERS if o != "snap")
    waves = _periodic_terms(ch, periodic)
    terms: list[tuple[str, str]] = []
    for k, row in enumerate(rw):
        own: list[str] = [f"{o}_{c}" for c in ch for o in orders]
        own += [f"pos_{c}" if p == 1 else f"pos_{c}^{p}" for c in ch for p in pw]
        if cross:
            own += [f"pos_{a}*pos_{b}" for i, a in enumerate(ch) for b in ch[i + 1 :]]
        if acc_pos:
            own += [f"acc_{a}*pos_{b}" for a in ch for b in ch]
        own += waves
        if friction:
            own.append(f"sign(vel_{ch[k]})")
        if offset:
            own.append("1")
        terms += [(row, t) for t in own]
    return BasisSpec(
        rows=rw,
        columns=tuple((f"{r}:{t}", ((r, t),)) for r, t in terms),
        constants=(),  # pi is built in
        shift=shift,
        channels=ch,
    )


def _periodic_terms(channels: tuple[str, ...], periodic: Any) -> list[str]:
    """The terms ``sin(2*pi*pos_c/p)``, ``cos(2*pi*pos_c/p)`` of ``periodic`` (checked)."""
    if periodic is None:
        return []
    if not isinstance(periodic, Mapping):
        raise TypeError(
            f"periodic: expected a mapping of channel to pitch, got {type(periodic).__name__}"
        )
    out = []
    for c, p in periodic.items():
        if c not in channels:
            raise ValueError(f"periodic: unknown channel {c!r}; channels are {list(channels)}")
        pitch = as_positive(f"periodic[{c!r}]", p)
        out += [f"{fn}(2*pi*pos_{c}/{pitch!r})" for fn in ("sin", "cos")]
    return out


@dataclass(frozen=True)
class SelectionStep:
    """One forward step of :func:`select_basis`, with the backward steps that followed it.

    The parameters are also the attributes.

    Parameters
    ----------
    name : str
        The candidate added.
    terms : tuple of (row, term)
        Its terms (the group that entered the basis together).
    train_error : float
        Weighted residual ‖We^½(e₀ − JΨθ)‖ (with the Wf rows) of the fit on the training
        trials after the step (and its removals).
    validation_error : float
        Weighted error ‖We^½(e₀ − JΨθ)‖ predicted on the held-out trials with that θ.
    reduction : float
        How much this step lowered the validation error (negative: it raised it).
    cond : float
        Condition number of the column-scaled A = Ψᵀ(JᵀWeJ + Wf)Ψ (V.1) of the basis after
        the step.
    dependent : tuple of str
        Candidates left out at this step because, on the training trials, they are (to
        ``rtol``) in the span of the columns already chosen.
    kept : bool
        Whether the step is on the path to the selected basis (the steps up to the state
        selected; a column one of them added may have left again, see ``removed``).
    removed : tuple of str
        Columns removed after this step's addition, in order: each had become redundant (its
        removal raises the training residual by less than half of what this step gained).

    Examples
    --------
    Usually found in :attr:`Selection.steps`; built by hand here:

    >>> import milc
    >>> step = milc.SelectionStep("m", (("x", "acc_x"),), 0.1, 0.12, 0.88, 1.0, (), True)
    >>> step.name, step.kept, step.removed
    ('m', True, ())
    """

    name: str
    terms: tuple[tuple[str, str], ...]
    train_error: float
    validation_error: float
    reduction: float
    cond: float
    dependent: tuple[str, ...]
    kept: bool
    removed: tuple[str, ...] = ()


@dataclass(frozen=True)
class Selection:
    """The result of :func:`select_basis` (immutable).

    The parameters are also the attributes.

    Parameters
    ----------
    spec : BasisSpec
        The selected basis, in the order its columns entered: evaluate it on any reference
        (:meth:`BasisSpec.evaluate`) for :class:`BasisILC`, :func:`run_trials` or a campaign.
    theta : Theta
        Its parameters fitted on the training trials.
    steps : tuple of SelectionStep
        Every step taken, the kept ones first (they lead to the selected basis); the last ones
        (``kept=False``) are those that did not improve the validation error enough.
    baseline : float
        Validation error of the feedforward-free trial (no basis).
    unexcited : tuple of str
        Candidates identically zero on the training trials (never eligible).
    candidates : int
        Number of candidates offered.

    Examples
    --------
    Usually returned by :func:`select_basis`; built by hand here:

    >>> import milc
    >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}}})
    >>> steps = (milc.SelectionStep("m", (("x", "acc_x"),), 0.1, 0.12, 0.88, 1.0, (), True),
    ...          milc.SelectionStep("b", (("x", "vel_x"),), 0.09, 0.13, -0.01, 3.0, (), False))
    >>> sel = milc.Selection(spec, milc.Theta([2.0], ["m"]), steps, 1.0, (), 2)
    >>> sel
    Selection(names=['m'], validation=0.12, baseline=1, candidates=2)
    """

    spec: BasisSpec
    theta: Theta
    steps: tuple[SelectionStep, ...]
    baseline: float
    unexcited: tuple[str, ...]
    candidates: int

    @property
    def names(self) -> tuple[str, ...]:
        """The selected columns, in the order chosen.

        Examples
        --------
        >>> import milc
        >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}}})
        >>> steps = (milc.SelectionStep("m", (("x", "acc_x"),), 0.1, 0.12, 0.88, 1.0, (), True),
        ...          milc.SelectionStep("b", (("x", "vel_x"),), 0.09, 0.13, -0.01, 3.0, (), False))
        >>> sel = milc.Selection(spec, milc.Theta([2.0], ["m"]), steps, 1.0, (), 2)
        >>> sel.names
        ('m',)
        """
        return self.spec.names

    def table(self) -> str:
        """The steps as a text table.

        Returns
        -------
        str
            One line per step: candidate, θ, validation error and its reduction, cond(A),
            number of dependent candidates, kept or not; a column that leaves is listed
            below the step that removed it, with a ``−``. The first line under the header
            is the baseline (no basis).

        Examples
        --------
        >>> import milc
        >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}}})
        >>> steps = (milc.SelectionStep("m", (("x", "acc_x"),), 0.1, 0.12, 0.88, 1.0, (), True),
        ...          milc.SelectionStep("b", (("x", "vel_x"),), 0.09, 0.13, -0.01, 3.0, (), False))
        >>> sel = milc.Selection(spec, milc.Theta([2.0], ["m"]), steps, 1.0, (), 2)
        >>> print(sel.table())
        candidate                    theta  validation   reduction   cond(A)  dep  kept
        (none)                                       1
        m                                2        0.12        0.88         1    0  yes
        b                                         0.13       -0.01         3    0  no
        """
        th = dict(zip(self.theta.names, np.asarray(self.theta.values).tolist(), strict=True))
        # θ beside the step whose addition is in the selected basis (a column that left and
        # came back is listed twice)
        last = {s.name: i for i, s in enumerate(self.steps) if s.kept}
        w = max([22, *(len(s.name) for s in self.steps)])
        w = max([w, *(len(r) + 2 for s in self.steps for r in s.removed)])
        lines = [
            f"{'candidate':<{w}} {'theta':>11} {'validation':>11} {'reduction':>11} "
            f"{'cond(A)':>9} {'dep':>4}  kept",
            f"{'(none)':<{w}} {'':>11} {self.baseline:11.4g} {'':>11} {'':>9} {'':>4}",
        ]
        for i, s in enumerate(self.steps):
            t = f"{th[s.name]:11.4g}" if s.name in th and last[s.name] == i else f"{'':>11}"
            lines.append(
                f"{s.name:<{w}} {t} {s.validation_error:11.4g} {s.reduction:11.4g} "
                f"{s.cond:9.3g} {len(s.dependent):4d}  {'yes' if s.kept else 'no'}"
            )
            lines += [f"{'− ' + r:<{w}}" for r in s.removed]
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"Selection(names={list(self.names)}, validation={self.validation_error:.4g}, "
            f"baseline={self.baseline:.4g}, candidates={self.candidates})"
        )

    @property
    def validation_error(self) -> float:
        """Validation error of the selected basis (the baseline when nothing was kept).

        Examples
        --------
        >>> import milc
        >>> spec = milc.BasisSpec.from_dict({"columns": {"m": {"x": "acc_x"}}})
        >>> steps = (milc.SelectionStep("m", (("x", "acc_x"),), 0.1, 0.12, 0.88, 1.0, (), True),
        ...          milc.SelectionStep("b", (("x", "vel_x"),), 0.09, 0.13, -0.01, 3.0, (), False))
        >>> sel = milc.Selection(spec, milc.Theta([2.0], ["m"]), steps, 1.0, (), 2)
        >>> sel.validation_error
        0.12
        """
        kept = [s for s in self.steps if s.kept]
        return kept[-1].validation_error if kept else self.baseline


def _trials(what: str, data: Any) -> list[tuple[Reference, Any, Any]]:
    if isinstance(data, TrialHistory):
        return [(data.references[j], data.f[j], data.e[j]) for j in range(data.trials)]
    if isinstance(data, (str, bytes)) or not isinstance(data, Sequence):
        raise TypeError(
            f"{what}: expected a milc.TrialHistory or a sequence of (reference, f, e), "
            f"got {type(data).__name__}"
        )
    out = []
    for j, t in enumerate(data):
        if not isinstance(t, Sequence) or len(t) != 3:
            raise TypeError(f"{what}[{j}]: expected a tuple (reference, f, e)")
        out.append((t[0], t[1], t[2]))
    return out


def _evaluated(
    what: str, J: BlockToeplitz, cand: BasisSpec, data: Any
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]:
    """Per trial the candidates evaluated on its reference (lifted, (K, nu, n)), f and e as
    float64 arrays (their shapes and values are checked by the core)."""
    out = []
    for j, (ref, f, e) in enumerate(_trials(what, data)):
        if not isinstance(ref, Reference):
            raise TypeError(
                f"{what}[{j}]: expected a milc.reference.Reference, got {type(ref).__name__}"
            )
        if ref.n != J.n:
            raise ValueError(f"{what}[{j}]: reference has n = {ref.n}, J has n = {J.n}")
        psi = cand.evaluate(ref)._lifted
        out.append((psi, as_float_array(f"{what}[{j}].f", f), as_float_array(f"{what}[{j}].e", e)))
    return out


def select_basis(
    J: BlockToeplitz,
    candidates: BasisSpec,
    train: Any,
    validate: Any,
    *,
    We: Any = 1.0,
    Wf: Any = 0.0,
    max_terms: int | None = None,
    tol: float = _milc.SELECTION_TOL,
    patience: int = _milc.SELECTION_PATIENCE,
    rtol: float = _milc.DEPENDENT_RTOL,
) -> Selection:
    """Choose a small basis from ``candidates`` by forward–backward greedy group-sparse
    selection on trial data.

    Parameters
    ----------
    J : BlockToeplitz
        The model of J0 (IV.1–IV.2), ny outputs, nu inputs (nu = the candidates' rows).
    candidates : BasisSpec
        The candidate columns (e.g. :func:`candidate_library`); each column is a group of
        terms that enters the basis whole.
    train, validate : TrialHistory or sequence of (reference, f, e)
        Measured trials: the reference, the feedforward f (n, nu) applied and the error e
        (n, ny) measured. ``train`` fits θ; ``validate`` should hold *other* setpoints: each
        state is judged by the error it predicts there (extrapolation, not fit).
    We, Wf : float, (c,) or (n, c)
        The ILC weights of (II.4) on the error (c = ny) and the feedforward (c = nu), >= 0.
    max_terms : int, optional
        At most this many columns (default: all candidates).
    tol : float
        In [0, 1). Every column must lower the validation error by this fraction to pay for
        itself (a state's validation error is divided by (1 − tol)^columns); a forward step
        improves the fit when it lowers the training residual by more than this fraction.
    patience : int
        The path ends after this many forward steps in a row that improve neither.
    rtol : float
        A candidate whose component orthogonal to the chosen columns has a relative norm
        below ``sqrt(rtol)`` is dependent (λ/λ_max < rtol of the scaled A, as in
        :class:`BasisILC`) and is skipped.

    Returns
    -------
    Selection
        The selected :class:`BasisSpec` (the state of least penalised validation error), θ,
        and the table of steps.

    Raises
    ------
    TypeError
        ``J`` not a :class:`BlockToeplitz`, ``candidates`` not a :class:`BasisSpec`, trials
        not (reference, f, e).
    ValueError
        No trials, shapes that do not match J, rows of the candidates ≠ nu, bad weights or
        settings, no candidate excited by the training trials, or none that lowers the
        validation error by the fraction ``tol``.

    Notes
    -----
    With e₀ = e + J f the error a trial would have without feedforward (the model's
    prediction, exact when J = J0), the fit of basis S is θ_S = argmin ‖We^½(e₀ − JΨ_Sθ)‖² +
    ‖Wf^½Ψ_Sθ‖², the converged θ of the ILC with WΔf = 0 (II.13–II.14) on those trials, and
    A_SS = Ψ_Sᵀ(JᵀWeJ + Wf)Ψ_S (V.1) its normal matrix. The path is the adaptive
    forward–backward greedy algorithm (FoBa; T. Zhang, IEEE Trans. Inf. Theory 57(7), 2011):

    - *forward*: add the candidate k that most lowers the training residual, by δ = (g̃_kᵀ r)²
      / ‖g̃_k‖² with r the residual and g̃_k the whitened column ``[We^½JΨ_k; Wf^½Ψ_k]``
      orthogonalised against the chosen ones (orthogonal matching pursuit);
    - *backward*: then remove, one at a time, each column j whose removal raises the training
      loss by less than δ/2 (Δ_j = θ_j² / (A_SS⁻¹)_jj): a column that entered early as a proxy
      for terms that came later leaves once they are in.

    The validation trials choose among the path's states: the basis is the state S of least
    penalised validation error v_S / (1 − tol)^|S|, which must be below the error without
    feedforward (each column pays for itself; small gains of several spurious columns do not
    add up to a new best). The path ends after ``patience`` forward steps in a row that lower
    neither the training residual by the fraction ``tol`` nor that least penalised error, at
    ``max_terms``, when no independent candidate is left, when the training residual
    vanishes, or after 2K forward steps (K candidates). A step that raises the validation
    error does not end the path while it still fits: a term often helps only once the terms
    it pairs with are in. JΨ_k costs one product with J per candidate and trial; a step is
    O(K·M) (M stacked rows) plus work in the size of the basis; no N×N matrix is formed.

    Examples
    --------
    A mass-damper whose error a mass and a friction term explain: the selector finds them.

    >>> import numpy as np, milc
    >>> from milc import reference as R
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 400)
    >>> lib = milc.candidate_library(["x"])
    >>> def trial(d):
    ...     r = R.point_to_point(d, 0.02, 0.005, 400, 1e4)
    ...     f_true = lib.evaluate(r).select(["x:acc_x", "x:sign(vel_x)"]).feedforward([2.0, 0.3])
    ...     return r, np.zeros((400, 1)), J.apply(f_true)
    >>> sel = milc.select_basis(J, lib, [trial(0.01), trial(-0.02)], [trial(0.015)])
    >>> sel.names
    ('x:acc_x', 'x:sign(vel_x)')
    >>> np.round(sel.theta.values, 6)
    array([2. , 0.3])
    """
    J = _check_J(J)
    if not isinstance(candidates, BasisSpec):
        raise TypeError(f"candidates: expected a milc.BasisSpec, got {type(candidates).__name__}")
    if len(candidates.rows) != J.nu:
        raise ValueError(
            f"candidates: {len(candidates.rows)} rows {list(candidates.rows)}, J has nu = {J.nu}"
        )
    tol, rtol = as_float("tol", tol), as_float("rtol", rtol)
    path = _milc.select_basis(
        J._op,
        list(candidates.names),
        _evaluated("train", J, candidates, train),
        _evaluated("validate", J, candidates, validate),
        _weight("We", We),
        _weight("Wf", Wf),
        max_terms,
        float(tol),
        patience,
        float(rtol),
    )
    names, cols = candidates.names, candidates.columns
    steps = []
    prev = path.baseline
    for i, k in enumerate(path.added):
        ve = path.validation_error[i]
        steps.append(
            SelectionStep(
                name=names[k],
                terms=cols[k][1],
                train_error=path.train_error[i],
                validation_error=ve,
                reduction=prev - ve,
                cond=path.cond[i],
                dependent=tuple(names[d] for d in path.dependent[i]),
                kept=i < path.best,
                removed=tuple(names[d] for d in path.removed[i]),
            )
        )
        prev = ve
    spec = BasisSpec(
        rows=candidates.rows,
        columns=tuple(cols[k] for k in path.selected),
        definitions=candidates.definitions,
        constants=candidates.constants,
        shift=candidates.shift,
        channels=candidates.channels,
    )
    return Selection(
        spec=spec,
        theta=Theta(path.theta, spec.names),
        steps=tuple(steps),
        baseline=path.baseline,
        unexcited=tuple(names[k] for k in path.unexcited),
        candidates=candidates.ntheta,
    )
