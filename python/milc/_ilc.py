"""Learning laws: basis-function ILC (II.7–II.14), standard norm-optimal ILC (II.4–II.6),
and the convergence/excitation analysis (IV.3–IV.12, V.1)."""

from __future__ import annotations

import warnings
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._fleet import FleetPrior
from ._operators import BlockToeplitz
from ._theta import Theta, align
from ._validate import as_float, as_float_array, as_iterations, frozen

__all__ = ["BasisILC", "ConvergenceAnalysis", "Gains", "NormOptimalILC", "SolveInfo"]

Solver = Literal["auto", "dense", "cg", "riccati"]
Unexcited = Literal["freeze", "raise"]

ConvergenceAnalysis = _milc.ConvergenceAnalysis
SolveInfo = _milc.SolveInfo


def _weight(name: str, w: Any) -> NDArray[np.float64]:
    """A weight as given (scalar, (c,) or (n, c)), converted to a read-only float64 copy; the
    core checks its shape and values."""
    return frozen(as_float_array(name, w))


def _check_J(J: Any) -> BlockToeplitz:
    if not isinstance(J, BlockToeplitz):
        raise TypeError(f"J: expected a milc.BlockToeplitz, got {type(J).__name__}")
    return J


class Gains(NamedTuple):
    """The learning matrices of a basis law, θ_{j+1} = Q θ_j + L e_j (II.14).

    Parameters
    ----------
    Q : numpy.ndarray, shape (nθ, nθ)
        The gain on θ_j.
    L : numpy.ndarray, shape (nθ, n·ny)
        The gain on the lifted (channel-major) error e_j.

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
    >>> basis = milc.Basis(np.ones((20, 1, 1)), ["c"])
    >>> g = milc.BasisILC(J).gains(basis)
    >>> g.Q.shape, g.L.shape
    ((1, 1), (1, 20))
    """

    #: (nθ, nθ)
    Q: NDArray[np.float64]
    #: (nθ, n·ny), lifted (channel-major) error ordering
    L: NDArray[np.float64]


class BasisILC:
    """Norm-optimal ILC with basis functions, f_j = Ψθ_j (II.7–II.14).

    The update ``θ_{j+1} = Qθ_j + L e_j`` (II.13) with (II.14)::

        A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ          (V.1)
        Q = A⁻¹Ψᵀ(JᵀWeJ + WΔf)Ψ,   L = A⁻¹ΨᵀJᵀWe

    is computed matrix-free: ``JΨ`` costs nθ products with the operator J and is cached
    while the basis is unchanged (the last basis is kept; an equal basis also hits the
    cache), then only nθ×nθ work remains. L is never formed unless :meth:`gains` asks.

    Parameters
    ----------
    J : BlockToeplitz
        The model of the process sensitivity J0 (IV.1–IV.2), ny outputs, nu inputs.
    We, Wf, Wdf : float, (c,) or (n, c)
        Diagonal weights of (II.4) on the error (c = ny), the feedforward and its change
        (c = nu): a scalar, one value per channel, or one per sample and channel. >= 0.
    unexcited : {"freeze", "raise"}
        What an update does with the directions of θ the trial does not excite — basis
        columns that are identically zero on the task (an axis that does not move), and the
        near-null directions of A (nearly dependent columns): ``"freeze"`` (default) keeps
        them and updates the rest (a :class:`milc.ExcitationWarning` names them, once per
        learner and set of directions); ``"raise"`` is the paper's law, for which a singular A
        is an :class:`milc.ExcitationError`.
    rtol : float
        The eigenvalue ratio λ/λ_max of the column-scaled A at or below which a direction is
        not excited (default ``milc._milc.DEPENDENT_RTOL``, 1e-8, the tolerance of
        :attr:`ConvergenceAnalysis.dependent`).
    prior : FleetPrior, optional
        A prior N(θ̄, Σ) of θ, e.g. what a fleet of sibling machines learnt
        (:class:`milc.FleetPrior`): every update then minimises the cost (II.4) plus
        ``prior_weight·(θ − θ̄)ᵀΣ⁻¹(θ − θ̄)`` — A gains ``prior_weight·Σ⁻¹`` and the right-hand
        side ``prior_weight·Σ⁻¹θ̄``, solved in the core inside the same equilibrated system —
        and :func:`milc.run_trials` starts from θ̄. Directions a task does not excite
        (a zero column, nearly dependent columns) are held at the prior's conditional mean
        given the excited ones; :meth:`analyze` accounts for the term (θ∞ is the fixed point
        of the affine law). Its names must be the basis' columns (any order).
    prior_weight : float
        The weight of the prior's term (finite, >= 0; 0: start from θ̄, learn as without).

    Notes
    -----
    The restricted law (``"freeze"``): with D the column scaling, A_s = D A D = V Λ Vᵀ,
    V_keep the eigenvectors with λ > rtol·λ_max and b_j = (JΨ)ᵀWe(JΨθ_j + e_j) + ΨᵀWΔfΨθ_j,

        θ_{j+1} = θ_j + D V_keep Λ_keep⁻¹ V_keepᵀ D (b_j − Aθ_j)

    the minimiser of the cost (II.4) over the θ that differ from θ_j only in excited
    directions (θ = θ_j + D V_keep δ makes the cost ½δᵀΛ_keep δ − δᵀV_keepᵀD(b_j − Aθ_j) +
    const). The θ of zero columns, and the components of D⁻¹θ along the other eigenvectors,
    keep their values exactly. With every direction excited (V_keep = V) it is
    θ_j + A⁻¹(b_j − Aθ_j) = A⁻¹b_j, exactly (II.13)–(II.14).

    Numerics: the columns of Ψ are first scaled by powers of two to a largest magnitude in
    [0.5, 1) and the weights by one common power of two (exact: θ is then independent of the
    columns' units and the weights' scale, and nothing overflows on the way; a θ, gain or
    figure float64 cannot hold is a ValueError naming it). A's columns are then scaled to
    unit diagonal, factored by Cholesky, and when the
    scaled condition number exceeds 1e8 the spectrum and solve come from a QR/SVD of the
    stacked whitened matrix ``[We^½ JΨ; (Wf + WΔf)^½ Ψ]`` instead. With ``"raise"`` a scaled
    condition number >= 1e14 is singular: :class:`milc.ExcitationError` names the columns and
    says, for each cause, what helps. Objects pickle (the cache is rebuilt on demand).

    Examples
    --------
    On a first-order lag J, an error that a known θ would cancel is learnt in one update
    (Wf tiny, WΔf = 0):

    >>> import numpy as np, milc
    >>> from milc import reference as R
    >>> r = R.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    >>> basis = milc.BasisBuilder(r).add("m", x="acc_x").add("kv", x="vel_x").build()
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 100)
    >>> learner = milc.BasisILC(J, We=1.0, Wf=1e-12)
    >>> e = J.apply(basis.feedforward([2.0, 0.1]))  # the error of trial 0 (f = 0)
    >>> learner.update(np.zeros(2), e, basis)
    array([2. , 0.1])
    >>> learner.analyze(basis).converges  # (IV.9), here with J0 = J
    True
    """

    is_basis_learner = True

    __slots__ = (
        "_J",
        "_weights",
        "_core",
        "_cache",
        "_unexcited",
        "_rtol",
        "_warned",
        "_prior",
        "_prior_weight",
    )
    _J: BlockToeplitz
    _weights: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    _core: _milc.BasisILC
    _cache: tuple[Basis, _milc.BasisProblem] | None
    _unexcited: str
    _rtol: float
    _warned: set[tuple[tuple[str, ...], ...]]
    _prior: FleetPrior | None
    _prior_weight: float

    def __init__(
        self,
        J: BlockToeplitz,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        *,
        unexcited: Unexcited = "freeze",
        rtol: float = _milc.DEPENDENT_RTOL,
        prior: FleetPrior | None = None,
        prior_weight: float = 1.0,
    ) -> None:
        J = _check_J(J)
        w = (_weight("We", We), _weight("Wf", Wf), _weight("Wdf", Wdf))
        rt = as_float("rtol", rtol)
        if prior is not None and not isinstance(prior, FleetPrior):
            raise TypeError(f"prior: expected a milc.FleetPrior, got {type(prior).__name__}")
        pw = as_float("prior_weight", prior_weight)
        core_prior = None if prior is None else prior._core
        self._core = _milc.BasisILC(J._op, *w, unexcited, rt, core_prior, pw)
        self._prior = prior
        self._prior_weight = float(prior_weight)
        self._J = J
        self._weights = w
        self._unexcited = unexcited
        self._rtol = float(rtol)
        self._cache = None
        self._warned = set()

    @property
    def J(self) -> BlockToeplitz:
        """The model J.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.BasisILC(J).J is J
        True
        """
        return self._J

    @property
    def We(self) -> Any:
        """The error weight We, as a read-only float64 array of the shape given.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.BasisILC(J, We=[2.0]).We
        array([2.])
        """
        return self._weights[0]

    @property
    def Wf(self) -> Any:
        """The feedforward weight Wf, as a read-only float64 array of the shape given.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.BasisILC(J, Wf=1e-6).Wf
        array([1.e-06])
        """
        return self._weights[1]

    @property
    def Wdf(self) -> Any:
        """The feedforward-change weight WΔf, as a read-only float64 array of the shape given.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.BasisILC(J, Wdf=0.5).Wdf
        array([0.5])
        """
        return self._weights[2]

    @property
    def prior(self) -> FleetPrior | None:
        """The prior of θ, if any (learning starts from its mean)."""
        return self._prior

    @property
    def prior_weight(self) -> float:
        """The weight of the prior's term."""
        return self._prior_weight

    @property
    def unexcited(self) -> str:
        """``"freeze"`` or ``"raise"``: what updates do with unexcited directions.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.BasisILC(J).unexcited
        'freeze'
        """
        return self._unexcited

    def _problem(self, basis: Basis) -> _milc.BasisProblem:
        if not isinstance(basis, Basis):
            raise TypeError(f"basis: expected a milc.Basis, got {type(basis).__name__}")
        if (basis.n, basis.nu) != (self._J.n, self._J.nu):
            raise ValueError(
                f"basis: expected (n, nu) = ({self._J.n}, {self._J.nu}) to match J, "
                f"got ({basis.n}, {basis.nu})"
            )
        cache = self._cache
        if cache is not None and (cache[0] is basis or cache[0] == basis):
            return cache[1]
        prob = self._core.prepare(basis._lifted, list(basis.names))
        self._cache = (basis, prob)
        return prob

    def frozen(self, basis: Basis) -> list[list[str]]:
        """The groups of columns whose directions an update on ``basis`` keeps with
        ``unexcited="freeze"``.

        Parameters
        ----------
        basis : milc.Basis
            Ψ on the trial's reference, of J's (n, nu).

        Returns
        -------
        list of list of str
            Zero columns alone, then groups of nearly dependent columns (eigenvalue ratio of
            the scaled A at most ``rtol``, V.1); empty when the task excites every direction.

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            A basis of another (n, nu) than J's.

        Examples
        --------
        A column that is zero on this task (an axis that does not move):

        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> cols = np.stack([np.linspace(0.0, 1.0, 20), np.zeros(20)], axis=1)[:, None, :]
        >>> milc.BasisILC(J).frozen(milc.Basis(cols, ["k", "idle"]))
        [['idle']]
        """
        found = self._problem(basis).frozen()
        return [] if found is None else found[0]

    def update(self, theta: Any, e: ArrayLike, basis: Basis) -> Any:
        """θ_{j+1} from θ_j (II.13–II.14, or the restricted law of ``unexcited="freeze"``).

        Computed as ``A⁻¹[(JΨ)ᵀWe(JΨθ_j + e_j) + ΨᵀWΔfΨθ_j]``. Nothing changes on bad input.

        Parameters
        ----------
        theta : array_like (nθ,), milc.Theta or mapping of str to float
            θ_j, which produced the trial's feedforward: an array in the basis' column
            order, or named values matched to the basis by name.
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).
        basis : milc.Basis
            Ψ evaluated on that trial's reference, of J's (n, nu).

        Returns
        -------
        numpy.ndarray (nθ,) or milc.Theta
            θ_{j+1}, in the form ``theta`` came in (a Theta for named input).

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            θ or ``e`` of another shape or names, or values that are not finite.
        milc.ExcitationError
            With ``unexcited="raise"``: A is singular (the message names the columns).

        Warns
        -----
        milc.ExcitationWarning
            With ``unexcited="freeze"``: directions are kept (once per set of directions).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> basis = milc.Basis(np.linspace(0.0, 1.0, 20).reshape(20, 1, 1), ["k"])
        >>> e = J.apply(basis.feedforward([3.0]))  # the error a θ of 3 cancels
        >>> milc.BasisILC(J, Wf=1e-12).update({"k": 0.0}, e, basis)
        Theta({'k': 3})
        """
        if not isinstance(basis, Basis):
            raise TypeError(f"basis: expected a milc.Basis, got {type(basis).__name__}")
        th, named = align(theta, basis.names)
        prob = self._problem(basis)
        found = prob.frozen()
        if found is not None:
            key = tuple(tuple(g) for g in found[0])
            if key not in self._warned:
                self._warned.add(key)
                warnings.warn(found[1], _milc.ExcitationWarning, stacklevel=2)
        out = prob.update(np.ascontiguousarray(th), as_float_array("e", e))
        return Theta(out, basis.names) if named else out

    def gains(self, basis: Basis) -> Gains:
        """(Q, L) of (II.14), for inspection: use :meth:`update` for learning.

        Parameters
        ----------
        basis : milc.Basis
            Ψ on the trial's reference, of J's (n, nu).

        Returns
        -------
        Gains
            ``Q`` (nθ, nθ) and ``L`` (nθ, n·ny) in lifted (channel-major) ordering; L is
            dense (nθ·n·ny values).

        Raises
        ------
        TypeError
            ``basis`` is not a :class:`milc.Basis`.
        ValueError
            A basis of another (n, nu) than J's.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> basis = milc.Basis(np.linspace(0.0, 1.0, 20).reshape(20, 1, 1), ["k"])
        >>> Q, L = milc.BasisILC(J, Wdf=1.0).gains(basis)
        >>> Q.shape, L.shape, bool(0.0 < Q[0, 0] < 1.0)
        ((1, 1), (1, 20), True)
        """
        return Gains(*self._problem(basis).gains())

    def analyze(
        self,
        basis: Basis,
        true_J: BlockToeplitz | None = None,
        sr: ArrayLike | None = None,
        *,
        rtol: float | None = None,
    ) -> ConvergenceAnalysis:
        """Convergence and excitation analysis before a trial (IV.6–IV.12, V.1).

        ``true_J`` is the true J0 (default: the model J). ``sr`` (n, ny) is ``S r``, the
        error of a trial without feedforward, for the steady state e∞ (IV.12; with J0 in the
        plant: θ∞ = (I − Q + L J0 Ψ)⁻¹ L S r, e∞ = S r − J0 Ψ θ∞). ``rtol`` (default: the
        learner's) is the eigenvalue ratio λ/λ_max of the column-scaled A below which
        columns are reported in ``dependent``. A singular A is analysed with its
        pseudo-inverse (the minimum-norm update) instead of raising.

        With ``unexcited="freeze"`` the analysis is of the restricted law: ``frozen`` names
        the directions an update keeps, the convergence figures are those of the excited
        directions (the frozen ones are invariant: T acts as the identity on them and they
        do not feed the rest), and θ∞ keeps the frozen directions at 0 (θ0 = 0; at θ̄ with
        a prior, where learning starts). With a prior the law is affine, θ_{j+1} = Qθ_j +
        L e_j + c, and θ∞ its fixed point; Q, L and the convergence figures are those of the
        normal matrix with the prior's term.

        When e∞ holds: the forecast assumes the error is linear in f — e = S r − J0 f with
        the J0 given — so no stick-slip or other friction that changes with the feedforward,
        no saturation, no input-dependent nonlinearity; where friction dominates a slowly
        moving axis the measured converged error can be far below or above it. ``sr`` from
        measurements: the error of a trial with f = 0 (feedback only), averaged over a few
        trials to lower the noise; it must be the same task (reference) as the forecast's.

        Parameters
        ----------
        basis : milc.Basis
            Ψ on the task's reference, of J's (n, nu).
        true_J : BlockToeplitz, optional
            The true J0 the learner runs on (default: the model J).
        sr : array_like, shape (n, ny), optional
            ``S r``, the error of a trial without feedforward, for e∞ (IV.12).
        rtol : float, optional
            Eigenvalue ratio for ``dependent`` (default: the learner's).

        Returns
        -------
        ConvergenceAnalysis
            Spectral radius and norm of T = Q − L J0 Ψ (IV.6–IV.9), conditioning and
            dependent columns of A (V.1), θ∞ and, with ``sr``, e∞ (IV.10–IV.12).

        Raises
        ------
        TypeError
            ``basis`` not a :class:`milc.Basis`, ``true_J`` not a :class:`BlockToeplitz`, or
            ``rtol`` not a float.
        ValueError
            Shapes that differ from J's, or values that are not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> basis = milc.Basis(np.linspace(0.0, 1.0, 20).reshape(20, 1, 1), ["k"])
        >>> a = milc.BasisILC(J, Wf=1e-12).analyze(basis, milc.BlockToeplitz([1.2, 0.5], 20))
        >>> a.converges, a.spectral_radius < 0.3  # a 20 % gain error
        (True, True)
        """
        prob = self._problem(basis)
        j0 = None if true_J is None else _check_J(true_J)._op
        sr_a = None if sr is None else as_float_array("sr", sr)
        return prob.analyze(j0, sr_a, None if rtol is None else as_float("rtol", rtol))

    def __reduce__(self) -> tuple[Any, ...]:
        return (
            _rebuild_basis_ilc,
            (
                self._J,
                *(np.array(w) for w in self._weights),
                self._unexcited,
                self._rtol,
                self._prior,
                self._prior_weight,
            ),
        )

    def __repr__(self) -> str:
        return f"BasisILC(J={self._J!r}, unexcited={self._unexcited!r})"


def _rebuild_basis_ilc(
    J: BlockToeplitz,
    We: Any,
    Wf: Any,
    Wdf: Any,
    unexcited: Unexcited,
    rtol: float,
    prior: FleetPrior | None = None,
    prior_weight: float = 1.0,
) -> BasisILC:
    return BasisILC(
        J, We, Wf, Wdf, unexcited=unexcited, rtol=rtol, prior=prior, prior_weight=prior_weight
    )


class NormOptimalILC:
    """Standard norm-optimal ILC, Ψ = I (II.4–II.6)::

        f_{j+1} = (JᵀWeJ + Wf + WΔf)⁻¹[(JᵀWeJ + WΔf) f_j + JᵀWe e_j]

    solved in increment form ``K Δ = JᵀWe e_j − Wf f_j``, ``K = JᵀWeJ + Wf + WΔf``.

    Parameters
    ----------
    J : BlockToeplitz
    We, Wf, Wdf : float, (c,) or (n, c)
        Diagonal weights, as in :class:`BasisILC`.
    method : {"auto", "dense", "cg", "riccati"}
        ``"riccati"`` (J with a state-space realisation, :attr:`BlockToeplitz.realization`:
        J from ``ClosedLoop.process_sensitivity`` or :meth:`BlockToeplitz.from_lti`): the
        exact K⁻¹ of the realisation by one Riccati sweep over the trial (O(n·nx³) once,
        O(n·nx²) a solve), as the preconditioner of CG on J's own K — one or two iterations
        whatever the conditioning of K (delays, notches, integral action, Wf = 1e-8).
        ``"dense"``: K formed from the matrix-free products and factored once by Cholesky
        (cached: every trial solves the same K), refined against the matrix-free residual.
        ``"cg"``: conjugate gradients with the matrix-free J, preconditioned by
        ``T(V)T(V)ᵀ`` with ``V = L⁻¹`` the causal minimum-phase spectral factor of
        ``Φ = HᴴWeH + Wf + WΔf = LᴴL`` (Wilson's iteration; the circulant inverse of Φ where
        that fails), so that machines whose modes ring longer than the trial converge in tens
        of iterations, not one per plant state; the first solve's
        outlying Ritz vectors are recycled by every later one (deflation, see
        :attr:`SolveInfo.deflation`). On a breakdown (K singular to working precision),
        stagnation, ``maxiter``, or once it has cost about as much as its fallback, CG falls
        back to the Riccati solver where J has a realisation, else to the dense solver where
        K fits ``max_dense_bytes`` (:attr:`SolveInfo.fallback` says why), else raises
        :class:`ExcitationError` stating the residual reached and how to proceed.
        ``"auto"``: Riccati where J has a realisation whose sweep costs at most about 500
        CG iterations, else dense while n·nu <= 768, else CG.
    tol : float
        Relative residual the solve must reach (the true residual, computed afresh).
    maxiter : int or None
        CG iteration cap, at most 10 000 (milc's bound on every iteration count; None: the
        core's default, ``milc._milc.SOLVER_MAXITER``).
    max_dense_bytes : int or None
        Largest dense K, (n·nu)²·8 bytes, the dense solver may build (None: the memory
        available when it is needed, ``MemAvailable``).

    Notes
    -----
    The solvers are invariant to the scale of the weights and of the signals (weights of
    1e-170 or 1e200 give the update of weights of 1). A K that is singular (an input sample
    that reaches no weighted output, where Wf + WΔf = 0) raises :class:`ExcitationError`
    naming the channel and sample, for every method. A dense answer that stops above ``tol``
    (K ill-conditioned near working precision) warns. After :meth:`update`, :attr:`info`
    describes the solve; :meth:`analyze` tells before the first trial whether (and how) the
    updates will solve.

    Examples
    --------
    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 200)
    >>> ilc = milc.NormOptimalILC(J, We=1.0, Wf=1e-6)
    >>> e = np.sin(np.linspace(0, 6, 200))[:, None]
    >>> f = ilc.update(np.zeros((200, 1)), e)  # (II.6)
    >>> f.shape, ilc.info.converged
    ((200, 1), True)
    """

    is_basis_learner = False

    __slots__ = (
        "_J",
        "_weights",
        "_method",
        "_tol",
        "_maxiter",
        "_max_dense_bytes",
        "_core",
        "_info",
    )
    _J: BlockToeplitz
    _weights: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    _method: str
    _tol: float
    _maxiter: int | None
    _max_dense_bytes: int | None
    _core: _milc.NormOptimalILC
    _info: SolveInfo | None

    def __init__(
        self,
        J: BlockToeplitz,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        method: Solver = "auto",
        tol: float = _milc.SOLVER_TOL,
        maxiter: int | None = None,
        *,
        max_dense_bytes: int | None = None,
    ) -> None:
        J = _check_J(J)
        w = (_weight("We", We), _weight("Wf", Wf), _weight("Wdf", Wdf))
        tol = as_float("tol", tol)
        if maxiter is not None:
            maxiter = as_iterations("maxiter", maxiter)
        self._core = _milc.NormOptimalILC(
            J._op, *w, method, float(tol), maxiter, J.realization, max_dense_bytes
        )
        self._J = J
        self._weights = w
        self._method = method
        self._tol = float(tol)
        self._maxiter = maxiter
        self._max_dense_bytes = max_dense_bytes
        self._info = None

    @property
    def J(self) -> BlockToeplitz:
        """The model J.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.NormOptimalILC(J).J is J
        True
        """
        return self._J

    @property
    def method(self) -> str:
        """The requested solver: ``"auto"``, ``"dense"``, ``"cg"`` or ``"riccati"``.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.NormOptimalILC(J).method
        'auto'
        """
        return self._method

    @property
    def resolved_method(self) -> str:
        """``"dense"``, ``"cg"`` or ``"riccati"``: what ``method`` means for this problem.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.NormOptimalILC(J, Wf=1e-6).resolved_method  # small, no realisation
        'dense'
        """
        return str(self._core.resolved_method)

    def analyze(self) -> SolveInfo:
        """Whether, and how, the updates will solve, before the first trial.

        One update from f = 0 for a fixed pseudo-random error e (white, on every output) by
        the solver the updates use, fallbacks included. What it builds — the Riccati sweep,
        the preconditioner and the Krylov space later solves recycle, or the dense factor —
        is kept, so the first update costs what later ones do.

        Returns
        -------
        SolveInfo
            The probe update's: the solver that answered, its iterations, residual and
            fallback.

        Raises
        ------
        ExcitationError
            When no solver can: K singular, or CG cannot reach ``tol`` and the dense K does
            not fit ``max_dense_bytes`` (the message says what was reached and how to
            proceed: a realisation of J, a larger ``max_dense_bytes``, Wf or tol).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), 2000)
        >>> milc.NormOptimalILC(J, We=1.0, Wf=1e-6).analyze().converged
        True
        """
        return self._core.probe()

    @property
    def recycled_dim(self) -> int:
        """Dimension of the Krylov subspace recycled from the first CG solve (0: none yet).

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> milc.NormOptimalILC(J, Wf=1e-6, method="dense").recycled_dim
        0
        """
        return int(self._core.recycled_dim)

    @property
    def info(self) -> SolveInfo | None:
        """The last solve's :class:`SolveInfo` (None before the first update).

        ``last_info`` is the same property.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> ilc = milc.NormOptimalILC(J, Wf=1e-6)
        >>> ilc.info is None
        True
        >>> _ = ilc.update(np.zeros((20, 1)), np.ones((20, 1)))
        >>> ilc.info.method, ilc.info.converged
        ('dense', True)
        """
        return self._info

    last_info = info

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} from f_j and e_j (II.6); sets :attr:`info`.

        Parameters
        ----------
        f : array_like, shape (n, nu)
            The feedforward f_j of the trial (input units).
        e : array_like, shape (n, ny)
            The trial's error e_j (output units).

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            f_{j+1}.

        Raises
        ------
        ValueError
            Shapes other than J's, or values that are not finite.
        milc.ExcitationError
            K singular, or no solver reaches ``tol`` (see :meth:`analyze`).

        Warns
        -----
        RuntimeWarning
            A solve that stopped above ``tol``.

        Examples
        --------
        With Wf = WΔf = 0 and an invertible J the update cancels the error at once:

        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 20)
        >>> e = J.apply(np.ones((20, 1)))
        >>> f = milc.NormOptimalILC(J).update(np.zeros((20, 1)), e)
        >>> bool(np.allclose(f, 1.0))
        True
        """
        out, info = self._core.update(as_float_array("f", f), as_float_array("e", e))
        self._info = info
        if not info.converged:
            warnings.warn(
                f"NormOptimalILC: the {info.method} solve stopped at relative residual "
                f"{info.residual:.3e} > tol = {self._tol:.1e}"
                + (f" ({info.fallback})" if info.fallback else ""),
                RuntimeWarning,
                stacklevel=2,
            )
        return out

    def __reduce__(self) -> tuple[Any, ...]:
        return (
            _rebuild_norm_optimal,
            (
                self._J,
                *(np.array(w) for w in self._weights),
                self._method,
                self._tol,
                self._maxiter,
                self._max_dense_bytes,
            ),
        )

    def __repr__(self) -> str:
        return f"NormOptimalILC(J={self._J!r}, method={self._method!r}, tol={self._tol:g})"


def _rebuild_norm_optimal(
    J: BlockToeplitz,
    We: Any,
    Wf: Any,
    Wdf: Any,
    method: Solver,
    tol: float,
    maxiter: int | None,
    max_dense_bytes: int | None = None,
) -> NormOptimalILC:
    return NormOptimalILC(J, We, Wf, Wdf, method, tol, maxiter, max_dense_bytes=max_dense_bytes)
