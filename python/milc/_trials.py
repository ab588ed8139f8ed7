"""The trial loop: plant, basis and learning law tied together (paper II.7–II.14, Section III)."""

from __future__ import annotations

import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._basis import Basis
from ._theta import Theta, align
from ._validate import as_float_array, as_int, as_iterations, as_signal

__all__ = ["BasisLearner", "SignalLearner", "TrialHistory", "run_trials"]


@dataclass(frozen=True)
class TrialHistory:
    """What :func:`run_trials` recorded, trial by trial.

    ``theta`` (trials+1, nθ): θ_0 … θ_trials, the last one learnt from the last trial (basis
    learners only, else ``None``); ``names`` the θ names (basis learners). ``f`` (trials, n,
    nu) the feedforward applied, ``e`` and ``y`` (trials, n, ny) errors and outputs;
    ``max_abs_error`` and ``rms_error`` (trials, ny) per axis. ``references`` the trial
    references; ``f_next`` the feedforward the learner proposes for the next trial
    (norm-optimal learners only, else ``None``). A history attached to an exception
    (``exc.history``) holds the trials completed before it; there ``theta`` has one row per
    trial when the failing step was the update after the last one.

    Parameters
    ----------
    theta : numpy.ndarray (trials+1, nθ) or None
        θ_0 … θ_trials (basis learners only).
    names : tuple of str or None
        The θ names (basis learners only).
    f : numpy.ndarray, shape (trials, n, nu)
        The feedforward applied in each trial.
    e : numpy.ndarray, shape (trials, n, ny)
        The errors.
    y : numpy.ndarray (trials, n, ny) or None
        The outputs.
    max_abs_error, rms_error : numpy.ndarray, shape (trials, ny)
        Per trial and axis.
    references : tuple of milc.reference.Reference
        The trial references.
    f_next : numpy.ndarray (n, nu) or None
        The feedforward proposed for the next trial (signal learners only).

    Examples
    --------
    >>> import types, numpy as np, milc
    >>> r = milc.reference.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    >>> basis = milc.BasisBuilder(r).add("m", x="acc_x").build()
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 100)
    >>> class Lag:  # a linear plant whose error is J(Ψ·2 − f)
    ...     fs, ny, nu = 1000.0, 1, 1
    ...     def run(self, reference, f):
    ...         e = J.apply(basis.feedforward([2.0]) - f)
    ...         return types.SimpleNamespace(y=reference.pos - e, e=e)
    >>> hist = milc.run_trials(Lag(), milc.BasisILC(J, Wf=1e-12), lambda ref: basis, [r] * 2,
    ...                        progress=False)
    >>> hist.trials, hist.named_theta()
    (2, Theta({'m': 2}))
    """

    theta: NDArray[np.float64] | None
    names: tuple[str, ...] | None
    f: NDArray[np.float64]
    e: NDArray[np.float64]
    y: NDArray[np.float64] | None
    max_abs_error: NDArray[np.float64]
    rms_error: NDArray[np.float64]
    references: tuple[Any, ...]
    f_next: NDArray[np.float64] | None = None

    @property
    def trials(self) -> int:
        """Number of trials run.

        Examples
        --------
        >>> import numpy as np, milc
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1000.0)
        >>> z = np.zeros((3, 20, 1))
        >>> hist = milc.TrialHistory(np.array([[0.0], [1.5], [2.0]]), ("m",), z[:2], z[:2], None,
        ...                          np.zeros((2, 1)), np.zeros((2, 1)), (r, r))
        >>> hist.trials
        2
        """
        return int(self.e.shape[0])

    def named_theta(self, j: int = -1) -> Theta:
        """θ_j with its names.

        Parameters
        ----------
        j : int
            The index into :attr:`theta`, 0 … trials (negative from the end; default: the
            last, learnt from the last trial).

        Returns
        -------
        milc.Theta

        Raises
        ------
        ValueError
            A history of a signal learner (no θ), or ``j`` out of range.

        Examples
        --------
        >>> import numpy as np, milc
        >>> r = milc.reference.point_to_point(0.01, 0.01, 0.002, 20, 1000.0)
        >>> z = np.zeros((3, 20, 1))
        >>> hist = milc.TrialHistory(np.array([[0.0], [1.5], [2.0]]), ("m",), z[:2], z[:2], None,
        ...                          np.zeros((2, 1)), np.zeros((2, 1)), (r, r))
        >>> hist.named_theta(), hist.named_theta(1)
        (Theta({'m': 2}), Theta({'m': 1.5}))
        """
        if self.theta is None or self.names is None:
            raise ValueError("named_theta: only for basis learners")
        k = len(self.theta)
        return Theta(self.theta[as_int("j", j, -k, k - 1)], self.names)


@runtime_checkable
class BasisLearner(Protocol):
    """A learning law on basis parameters (II.7–II.14): θ_{j+1} = ``update(θ_j, e_j, Ψ_j)``.

    :class:`milc.BasisILC`, :class:`milc.ConstrainedBasisILC` and
    :class:`milc.RationalBasisILC` are basis learners. A learner that also has
    ``names(basis)`` and ``feedforward(theta, basis)`` parametrises f itself.

    Parameters
    ----------
    *args, **kwargs
        Not used: a protocol is not instantiated.

    Examples
    --------
    >>> import milc
    >>> isinstance(milc.BasisILC(milc.BlockToeplitz([1.0], 4)), milc.BasisLearner)
    True
    """

    is_basis_learner: ClassVar[Literal[True]]

    def update(self, theta: Any, e: Any, basis: Basis, /) -> Any:
        """θ_{j+1} from θ_j, the trial's error e_j and Ψ on the trial's reference.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            θ_j, which produced the trial's feedforward.
        e : array_like, shape (n, ny)
            The trial's error.
        basis : milc.Basis
            Ψ on the trial's reference.

        Returns
        -------
        numpy.ndarray (nθ,) or milc.Theta
            θ_{j+1}, in the form ``theta`` came in.

        Examples
        --------
        >>> import numpy as np, milc
        >>> learner: milc.BasisLearner = milc.BasisILC(milc.BlockToeplitz([1.0], 4))
        >>> learner.update([0.0], np.ones((4, 1)), milc.Basis(np.ones((4, 1, 1)), ["c"]))
        array([1.])
        """
        ...


@runtime_checkable
class SignalLearner(Protocol):
    """A learning law on the lifted feedforward signal (II.4–II.6): f_{j+1} =
    ``update(f_j, e_j)``, both (n, channels).

    :class:`milc.NormOptimalILC`, :class:`milc.FilterILC`, :class:`milc.GradientILC` and
    :class:`milc.ConstrainedNormOptimalILC` are signal learners.

    Parameters
    ----------
    *args, **kwargs
        Not used: a protocol is not instantiated.

    Examples
    --------
    >>> import milc
    >>> isinstance(milc.FilterILC(None, 0.5), milc.SignalLearner)
    True
    """

    is_basis_learner: ClassVar[Literal[False]]

    def update(self, f: Any, e: Any, /) -> Any:
        """f_{j+1} from the trial's feedforward f_j and error e_j.

        Parameters
        ----------
        f : array_like, shape (n, nu)
            The feedforward f_j applied.
        e : array_like, shape (n, ny)
            The trial's error.

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f_{j+1}.

        Examples
        --------
        >>> import numpy as np, milc
        >>> learner: milc.SignalLearner = milc.FilterILC(None, 0.5)
        >>> learner.update(np.zeros((3, 1)), np.ones((3, 1))).ravel()
        array([0.5, 0.5, 0.5])
        """
        ...


def _is_basis_learner(learner: Any) -> bool:
    """Which protocol ``learner`` declares: its ``is_basis_learner`` (True:
    :class:`BasisLearner`, False: :class:`SignalLearner`); TypeError naming what to declare
    for a learner that declares neither or has no ``update``."""
    flag = getattr(learner, "is_basis_learner", None)
    if not isinstance(flag, bool):
        raise TypeError(
            f"learner: {type(learner).__name__} declares no protocol: set the class attribute "
            "is_basis_learner = True (milc.BasisLearner, update(theta, e, basis)) or False "
            f"(milc.SignalLearner, update(f, e)), got is_basis_learner = {flag!r}"
        )
    if not callable(getattr(learner, "update", None)):
        raise TypeError(f"learner: {type(learner).__name__} has no update method")
    return flag


def _signal(name: str, x: Any, n: int) -> NDArray[np.float64]:
    """A finite (n, c) signal with any number of channels c."""
    a = as_float_array(name, x)
    return as_signal(name, a, n, a.shape[1] if a.ndim == 2 else 1)


def run_trials(
    plant: Any,
    learner: Any,
    basis_for: Callable[[Any], Basis] | None,
    references: Sequence[Any] | Callable[[int], Any],
    theta0: ArrayLike | None = None,
    progress: bool = True,
    trials: int | None = None,
) -> TrialHistory:
    """Run ILC trials: trial 0 with θ0 (default: the mean of the learner's ``prior`` where it
    has one, else zeros: feedback only), then learn.

    Basis learner (``learner.update(theta, e, basis)``, e.g. ``milc.BasisILC``), with
    Ψ_j = ``basis_for(r_j)``::

        f_j = Ψ_j θ_j,   e_j = plant.run(r_j, f_j).e,   θ_{j+1} = update(θ_j, e_j, Ψ_j)

    so θ_{j+1} is applied through the basis of the *next* reference, f_{j+1} = Ψ_{j+1}θ_{j+1}
    (II.7–II.14). A learner with ``names(basis)`` and ``feedforward(theta, basis)`` (e.g.
    :class:`milc.RationalBasisILC`) parametrises f itself: θ has its names, f_j its
    ``feedforward(θ_j, Ψ_j)``. Norm-optimal learner (``learner.update(f, e)``, e.g.
    ``milc.NormOptimalILC``; ``basis_for`` unused): f_0 = 0, f_{j+1} = update(f_j, e_j)
    (II.6). A learner says which it is by ``is_basis_learner = True`` (:class:`BasisLearner`)
    or ``False`` (:class:`SignalLearner`); one that declares neither is a TypeError.

    θ is kept in the column order of the first trial's basis and matched by name when a later
    basis orders its columns differently (a basis with other names is an error).

    Parameters
    ----------
    plant : Plant
        ``plant.run(reference, f)`` returns an object with ``.e`` (n, ny) and optionally
        ``.y``; the feedforward of a norm-optimal learner has ``plant.nu`` channels if the
        plant says so, else as many as the reference has.
    learner : object
        A basis learner (``update(theta, e, basis)``) or a norm-optimal one (``update(f, e)``).
    basis_for : callable or None
        ``reference -> Basis`` for a basis learner; unused (None) for a norm-optimal one.
    references : sequence or callable
        One reference per trial, or a callable ``trial -> reference`` (then ``trials`` is
        required).
    theta0 : array_like, optional
        θ of trial 0 (default zeros: feedback only).
    progress : bool, default True
        Show a tqdm bar with the max error per axis.
    trials : int, optional
        The number of trials when ``references`` is a callable.

    Returns
    -------
    TrialHistory
        Errors, feedforwards, θ and their names, trial by trial.

    Raises
    ------
    TypeError
        If ``learner`` declares neither protocol (no boolean ``is_basis_learner``) or has no
        ``update``.
    Exception
        Whatever a trial, the basis or the learner raised; no work is lost: the exception
        carries the trials completed so far as ``exc.history`` (a :class:`TrialHistory`).

    Examples
    --------
    Four trials of Ψ1 basis ILC on the rigid virtual wire bonder: trial 0 is feedback only.

    >>> import numpy as np, milc
    >>> from milc import wirebonder as W
    >>> wb = W.WireBonder()
    >>> r = W.paper_task(wb, 1000)
    >>> We, Wf, _ = W.paper_weights(wb, r)
    >>> learner = milc.BasisILC(wb.process_sensitivity(1000), We=We, Wf=Wf)
    >>> h = milc.run_trials(wb, learner, lambda ref: W.basis("psi1", ref, shift=0.5), [r] * 4,
    ...                     progress=False)
    >>> (h.max_abs_error[0] * 1e6).round(1)  # µm per axis, trial 0 (feedback only)
    array([ 71. ,  63.3, 112.8])
    >>> (h.max_abs_error[-1] * 1e6).round(2)  # after three updates
    array([0.04, 0.03, 0.06])
    >>> round(h.named_theta()["m1+m2+m3"], 3)  # the X mass, kg
    2.249
    """
    ref_at: Callable[[int], Any]
    if callable(references):
        if trials is None:
            raise ValueError("trials: required when references is a callable")
        n_trials = as_iterations("trials", trials)
        ref_at = references
    else:
        if not isinstance(references, Sequence):
            raise TypeError(
                "references: expected a list of references (one per trial) or a callable "
                f"trial -> reference, got {type(references).__name__}"
            )
        refs = list(references)
        if not refs:
            raise ValueError("references: expected at least one reference")
        if trials is not None and trials != len(refs):
            raise ValueError(f"trials: {trials} given but references has {len(refs)} entries")
        n_trials = len(refs)

        ref_at = refs.__getitem__

    basis_mode = _is_basis_learner(learner)
    if basis_mode and basis_for is None:
        raise ValueError("basis_for: required for a basis learner (update(theta, e, basis))")
    if not basis_mode and theta0 is not None:
        raise ValueError("theta0: only for basis learners; a norm-optimal learner starts at f = 0")

    from tqdm import tqdm

    bar = tqdm(total=n_trials, disable=not progress, desc="ILC trials", unit="trial")
    thetas: list[NDArray[np.float64]] = []
    names: tuple[str, ...] | None = None
    fs: list[NDArray[np.float64]] = []
    es: list[NDArray[np.float64]] = []
    ys: list[NDArray[np.float64]] | None = []
    used: list[Any] = []
    theta: NDArray[np.float64] | None = None
    f: NDArray[np.float64] | None = None
    n: int | None = None

    def record() -> TrialHistory:
        e_all = np.stack(es) if es else np.zeros((0, 0, 0))
        return TrialHistory(
            theta=np.stack(thetas) if basis_mode and thetas else None,
            names=names,
            f=np.stack(fs) if fs else np.zeros((0, 0, 0)),
            e=e_all,
            y=np.stack(ys) if ys else None,
            max_abs_error=np.max(np.abs(e_all), axis=1) if es else np.zeros((0, 0)),
            rms_error=np.sqrt(np.mean(e_all**2, axis=1)) if es else np.zeros((0, 0)),
            references=tuple(used[: len(es)]),
            f_next=None if basis_mode else f,
        )

    try:
        for j in range(n_trials):
            r = ref_at(j)
            used.append(r)
            if basis_mode:
                assert basis_for is not None
                psi = basis_for(r)
                if not isinstance(psi, Basis):
                    raise TypeError(
                        f"basis_for: expected a milc.Basis, got {type(psi).__name__} (trial {j})"
                    )
                # a learner with its own parametrisation (rational bases) names θ and makes f
                own = callable(getattr(learner, "feedforward", None))
                psi_names = learner.names(psi) if own else psi.names
                if theta is None:
                    names = psi_names
                    # a learner with a prior starts from its mean
                    prior = getattr(learner, "prior", None)
                    start = theta0 if theta0 is not None or prior is None else prior.mean
                    theta = (
                        np.zeros(len(psi_names))
                        if start is None
                        else np.array(align(start, psi_names, "theta0")[0], dtype=np.float64)
                    )
                    thetas.append(theta)
                elif psi_names != names:
                    if sorted(psi_names) != sorted(names or ()):
                        raise ValueError(
                            f"basis_for: trial {j} gives columns {list(psi_names)}, trial 0 "
                            f"gave {list(names or ())}"
                        )
                current = theta if psi_names == names else Theta(theta, names or ())
                f = learner.feedforward(current, psi) if own else psi.feedforward(current)
            elif f is None:
                nu = getattr(plant, "nu", None)
                if not isinstance(nu, numbers.Integral):
                    nu = int(getattr(r, "channels", 0)) or None
                if nu is None:
                    raise ValueError("plant: cannot tell the number of inputs (give plant.nu)")
                f = np.zeros((int(r.n), int(nu)))
            assert f is not None
            if n is None:
                n = f.shape[0]
            elif f.shape[0] != n:
                raise ValueError(f"references: trial {j} has {f.shape[0]} samples, trial 0 had {n}")
            res = plant.run(r, f)
            e = _signal(f"plant.run(...).e (trial {j})", res.e, n)
            y = getattr(res, "y", None)
            if ys is not None and y is not None:
                ys.append(_signal(f"plant.run(...).y (trial {j})", y, n))
            else:
                ys = None
            fs.append(np.array(f, dtype=np.float64))
            es.append(np.array(e))
            if basis_mode:
                new = learner.update(current, e, psi)
                if isinstance(new, Theta):
                    new = new.reordered(names or ())
                theta = np.asarray(new, dtype=np.float64)
                if theta.shape != thetas[0].shape or not np.all(np.isfinite(theta)):
                    raise ValueError(
                        f"learner.update: trial {j} returned theta of shape {theta.shape}"
                        + ("" if theta.shape != thetas[0].shape else " with non-finite values")
                    )
                thetas.append(theta)
            else:
                f = _signal(f"learner.update (trial {j})", learner.update(f, e), n)
            emax = np.max(np.abs(e), axis=0)
            bar.set_postfix_str("max|e| " + " ".join(f"{v:.3g}" for v in emax))
            bar.update(1)
    except BaseException as exc:
        exc.history = record()  # type: ignore[attr-defined]
        raise
    finally:
        bar.close()
    return record()
