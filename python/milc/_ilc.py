"""Learning laws: basis-function ILC (II.7–II.14), standard norm-optimal ILC (II.4–II.6),
and the convergence/excitation analysis (IV.3–IV.12, V.1)."""

from __future__ import annotations

import numbers
import warnings
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._operators import BlockToeplitz
from ._validate import as_float_array

__all__ = ["BasisILC", "ConvergenceAnalysis", "NormOptimalILC", "SolveInfo"]

Solver = Literal["auto", "dense", "cg"]

ConvergenceAnalysis = _milc.ConvergenceAnalysis
SolveInfo = _milc.SolveInfo


def _weight(name: str, w: Any) -> NDArray[np.float64]:
    """A weight as given (scalar, (c,) or (n, c)), converted to a read-only float64 copy; the
    core checks its shape and values."""
    a = np.array(as_float_array(name, w), dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _check_J(J: Any) -> BlockToeplitz:
    if not isinstance(J, BlockToeplitz):
        raise TypeError(f"J: expected a milc.BlockToeplitz, got {type(J).__name__}")
    return J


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

    Numerics: A's columns are scaled to unit diagonal, factored by Cholesky, and when the
    scaled condition number exceeds 1e8 the spectrum and solve come from a QR/SVD of the
    stacked whitened matrix ``[We^½ JΨ; (Wf + WΔf)^½ Ψ]`` instead. A scaled condition
    number >= 1e14 is singular: :class:`milc.ExcitationError` names the dependent columns.
    Objects pickle (the cache is rebuilt on demand).
    """

    __slots__ = ("_J", "_weights", "_core", "_cache")

    def __init__(self, J: BlockToeplitz, We: Any = 1.0, Wf: Any = 0.0, Wdf: Any = 0.0) -> None:
        J = _check_J(J)
        w = (_weight("We", We), _weight("Wf", Wf), _weight("Wdf", Wdf))
        self._core = _milc.BasisILC(J._op, *w)
        self._J = J
        self._weights = w
        self._cache: tuple[Basis, _milc.BasisProblem] | None = None

    @property
    def J(self) -> BlockToeplitz:
        """The model J."""
        return self._J

    @property
    def We(self) -> Any:
        """The error weight as given."""
        return self._weights[0]

    @property
    def Wf(self) -> Any:
        """The feedforward weight as given."""
        return self._weights[1]

    @property
    def Wdf(self) -> Any:
        """The feedforward-change weight WΔf as given."""
        return self._weights[2]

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

    def update(self, theta: ArrayLike, e: ArrayLike, basis: Basis) -> NDArray[np.float64]:
        """θ_{j+1} = Qθ_j + L e_j (II.13–II.14).

        ``theta`` (nθ,) produced the trial's feedforward, ``e`` (n, ny) is its error, and
        ``basis`` is Ψ evaluated on that trial's reference. Computed as
        ``A⁻¹[(JΨ)ᵀWe(JΨθ_j + e_j) + ΨᵀWΔfΨθ_j]``. Nothing changes on bad input.
        """
        if not isinstance(basis, Basis):
            raise TypeError(f"basis: expected a milc.Basis, got {type(basis).__name__}")
        th = basis.check_theta(theta)
        return self._problem(basis).update(np.ascontiguousarray(th), as_float_array("e", e))

    def gains(self, basis: Basis) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(Q, L) of (II.14): Q (nθ, nθ), L (nθ, n·ny) in lifted (channel-major) ordering.

        L is dense (nθ·n·ny values): use :meth:`update` for learning, this for inspection.
        """
        return self._problem(basis).gains()

    def analyze(
        self,
        basis: Basis,
        true_J: BlockToeplitz | None = None,
        sr: ArrayLike | None = None,
        *,
        rtol: float = 1e-8,
    ) -> ConvergenceAnalysis:
        """Convergence and excitation analysis before a trial (IV.6–IV.12, V.1).

        ``true_J`` is the true J0 (default: the model J); ``sr`` (n, ny) is ``S r``, the
        error of a trial without feedforward, for the steady state e∞ (IV.12; with J0 in
        the plant: θ∞ = (I − Q + L J0 Ψ)⁻¹ L S r, e∞ = S r − J0 Ψ θ∞). ``rtol`` is the
        eigenvalue ratio λ/λ_max of the column-scaled A below which columns are reported in
        ``dependent`` (default 1e-8, i.e. a scaled condition number above 1e8). A singular A
        is analysed with its pseudo-inverse (the minimum-norm update) instead of raising.
        """
        prob = self._problem(basis)
        j0 = None if true_J is None else _check_J(true_J)._op
        sr_a = None if sr is None else as_float_array("sr", sr)
        if isinstance(rtol, bool) or not isinstance(rtol, numbers.Real):
            raise TypeError(f"rtol: expected a float, got {type(rtol).__name__}")
        return prob.analyze(j0, sr_a, float(rtol))

    def __reduce__(self) -> tuple[Any, ...]:
        return (BasisILC, (self._J, *(np.array(w) for w in self._weights)))

    def __repr__(self) -> str:
        return f"BasisILC(J={self._J!r})"


class NormOptimalILC:
    """Standard norm-optimal ILC, Ψ = I (II.4–II.6)::

        f_{j+1} = (JᵀWeJ + Wf + WΔf)⁻¹[(JᵀWeJ + WΔf) f_j + JᵀWe e_j]

    solved in increment form ``K Δ = JᵀWe e_j − Wf f_j``, ``K = JᵀWeJ + Wf + WΔf``.

    Parameters
    ----------
    J : BlockToeplitz
    We, Wf, Wdf : float, (c,) or (n, c)
        Diagonal weights, as in :class:`BasisILC`.
    method : {"auto", "dense", "cg"}
        ``"dense"``: K formed from the matrix-free products and factored once by Cholesky
        (cached: every trial solves the same K), refined against the matrix-free residual.
        ``"cg"``: conjugate gradients with the matrix-free J, preconditioned by the
        circulant (per-frequency nu×nu) approximation ``HᴴWeH + Wf + WΔf``; the first solve's
        outlying Ritz vectors are recycled by every later one (deflation, see
        :attr:`SolveInfo.deflation`). On a breakdown (K singular to working precision),
        stagnation, ``maxiter``, or once it has cost about as much as a dense solve, CG falls
        back to the dense solver where K fits the core's memory limit
        (:attr:`SolveInfo.fallback` says why), else raises :class:`ExcitationError` stating
        the residual reached.
        ``"auto"``: dense while n·nu <= 768, CG otherwise.
    tol : float
        Relative residual the solve must reach (the true residual, computed afresh).
    maxiter : int or None
        CG iteration cap (None: 5000).

    The solvers are invariant to the scale of the weights and of the signals (weights of
    1e-170 or 1e200 give the update of weights of 1). A K that is singular (an input sample
    that reaches no weighted output, where Wf + WΔf = 0) raises :class:`ExcitationError`
    naming the channel and sample, for every method. A dense answer that stops above ``tol``
    (K ill-conditioned near working precision) warns. After :meth:`update`, :attr:`info`
    describes the solve.
    """

    __slots__ = ("_J", "_weights", "_method", "_tol", "_maxiter", "_core", "_info")
    _J: BlockToeplitz
    _weights: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    _method: str
    _tol: float
    _maxiter: int | None
    _core: _milc.NormOptimalILC
    _info: SolveInfo | None

    def __init__(
        self,
        J: BlockToeplitz,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        method: Solver = "auto",
        tol: float = 1e-10,
        maxiter: int | None = None,
    ) -> None:
        J = _check_J(J)
        w = (_weight("We", We), _weight("Wf", Wf), _weight("Wdf", Wdf))
        if isinstance(tol, bool) or not isinstance(tol, numbers.Real):
            raise TypeError(f"tol: expected a float, got {type(tol).__name__}")
        self._core = _milc.NormOptimalILC(J._op, *w, method, float(tol), maxiter)
        self._J = J
        self._weights = w
        self._method = method
        self._tol = float(tol)
        self._maxiter = maxiter
        self._info = None

    @property
    def J(self) -> BlockToeplitz:
        """The model J."""
        return self._J

    @property
    def method(self) -> str:
        """The requested solver."""
        return self._method

    @property
    def resolved_method(self) -> str:
        """``"dense"`` or ``"cg"``: what ``method`` means for this problem size."""
        return str(self._core.resolved_method)

    @property
    def recycled_dim(self) -> int:
        """Dimension of the Krylov subspace recycled from the first CG solve (0: none yet)."""
        return int(self._core.recycled_dim)

    @property
    def info(self) -> SolveInfo | None:
        """The last solve's :class:`SolveInfo` (None before the first update)."""
        return self._info

    last_info = info

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} (n, nu) from f_j (n, nu) and e_j (n, ny) (II.6). Sets :attr:`info`."""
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
            NormOptimalILC,
            (
                self._J,
                *(np.array(w) for w in self._weights),
                self._method,
                self._tol,
                self._maxiter,
            ),
        )

    def __repr__(self) -> str:
        return f"NormOptimalILC(J={self._J!r}, method={self._method!r}, tol={self._tol:g})"
