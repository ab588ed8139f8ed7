"""Learning laws: basis-function ILC (II.7–II.14), standard norm-optimal ILC (II.4–II.6),
and the convergence/excitation analysis (IV.3–IV.12, V.1)."""

from __future__ import annotations

import numbers
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._basis import Basis
from ._errors import ExcitationError
from ._operators import BlockToeplitz
from ._validate import as_float_array, as_positive_int, as_signal

__all__ = ["BasisILC", "ConvergenceAnalysis", "NormOptimalILC", "SolveInfo"]

Solver = Literal["auto", "dense", "cg"]
_SOLVERS = ("auto", "dense", "cg")


def _lift(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.ascontiguousarray(x.T).reshape(-1)


def _as_weight(name: str, w: Any, n: int, c: int) -> tuple[NDArray[np.float64], Any]:
    """A diagonal weight: scalar, per channel (c,), or per sample (n, c).

    Returns the flat values for the core (1, c or c·n values, lifted) and a read-only copy of
    the weight as given (for pickling).
    """
    a = as_float_array(name, w)
    if a.ndim == 0 or a.shape == (1,):
        flat = a.reshape(1)
    elif a.shape == (c,):
        flat = a
    elif a.shape == (n, c):
        flat = _lift(a)
    else:
        raise ValueError(
            f"{name}: expected a scalar, shape ({c},) (per channel) or ({n}, {c}) "
            f"(per sample), got shape {a.shape}"
        )
    bad = ~np.isfinite(a)
    neg = np.isfinite(a) & (a < 0)
    for mask, what in ((bad, "not finite"), (neg, "negative")):
        if mask.any():
            idx = tuple(int(i) for i in np.argwhere(mask)[0]) if a.ndim else ()
            if a.ndim == 2:
                where = f" at sample {idx[0]}, channel {idx[1]}"
            elif a.ndim == 1 and a.shape != (1,):
                where = f" at channel {idx[0]}"
            else:
                where = ""
            raise ValueError(
                f"{name}: weights must be finite and >= 0, got {what} value "
                f"{float(a[idx])!r}{where}"
            )
    kept = np.array(a, dtype=np.float64, copy=True)
    kept.setflags(write=False)
    return np.ascontiguousarray(flat, dtype=np.float64), kept


def _check_J(J: Any) -> BlockToeplitz:
    if not isinstance(J, BlockToeplitz):
        raise TypeError(f"J: expected a milc.BlockToeplitz, got {type(J).__name__}")
    return J


def _named(exc: ExcitationError, basis: Basis) -> ExcitationError:
    groups = [[basis.names[int(k)] for k in g] for g in exc.groups]
    msg = (
        "A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1) is singular: the task does not excite these basis "
        f"columns independently: {groups} (add Wf > 0, change the reference, or drop "
        f"columns). Core: {exc}"
    )
    return ExcitationError(msg, groups)


@dataclass(frozen=True)
class ConvergenceAnalysis:
    """Result of :meth:`BasisILC.analyze` (IV.6–IV.12, V.1).

    Attributes
    ----------
    convergence_matrix : (nθ, nθ)
        ``Q − L J0 Ψ`` (IV.6), the trial-to-trial map of θ for the true ``J0``.
    convergence_norm : float
        ``σ̄(Q − L J0 Ψ)`` in the A-norm ``‖θ‖²_A = θᵀAθ = ‖JΨθ‖²_We + ‖Ψθ‖²_(Wf+WΔf)``
        (the weighted size of what θ does); θ converges monotonically in that norm if < 1
        (IV.9–IV.10). Unlike a 2-norm of raw θ, which mixes kg, N·s/m and N·m/rad³, it does
        not depend on the units of θ. ``convergence_matrix`` is in raw units.
    spectral_radius : float
        ``ρ(Q − L J0 Ψ)``; θ converges (possibly not monotonically) iff < 1.
    converges : bool
        ``convergence_norm < 1`` (IV.9–IV.10).
    positive_definite : bool
        ``A ≻ 0`` (IV.11) numerically: the column-scaled condition number of A is below
        ``1e14``. With ``J0 = J`` this guarantees convergence.
    singular_values : (nθ,)
        Singular values of A = Ψᵀ(JᵀWeJ + Wf + WΔf)Ψ (V.1), descending, unscaled.
    cond : float
        ``σ_max(A)/σ_min(A)`` (V.1), unscaled (as in the paper's Table V.1).
    scaled_cond : float
        Condition number of A after scaling its columns to unit diagonal.
    rank : int
        Numerical rank of A after column scaling (tolerance: scaled cond 1e14).
    dependent : list of lists of str
        Groups of nearly dependent basis columns, by name (eigenvalues of the scaled A below
        ``rtol``·λ_max, see :meth:`BasisILC.analyze`).
    e_inf : (n, ny) or None
        Steady-state error (IV.12) for the given ``S r``; None without ``sr`` (or when
        ``I − Q + L J0 Ψ`` is singular).
    theta_inf : (nθ,) or None
        The limit θ∞ = (I − Q + L J0 Ψ)⁻¹ L S r.
    method : str
        How A was factored: ``"cholesky"`` or ``"qr-svd"`` (ill-conditioned fallback).
    """

    convergence_matrix: NDArray[np.float64]
    convergence_norm: float
    spectral_radius: float
    converges: bool
    positive_definite: bool
    singular_values: NDArray[np.float64]
    cond: float
    scaled_cond: float
    rank: int
    dependent: list[list[str]]
    e_inf: NDArray[np.float64] | None
    theta_inf: NDArray[np.float64] | None
    method: str


@dataclass(frozen=True)
class SolveInfo:
    """What the last :meth:`NormOptimalILC.update` solve did.

    ``method`` is ``"dense"`` or ``"cg"``, ``iterations`` the CG iterations (0 for dense),
    ``residual`` the true relative residual ``‖b − KΔ‖/‖b‖`` of the increment system, and
    ``converged`` whether it reached ``tol``.
    """

    method: str
    iterations: int
    residual: float
    converged: bool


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

    def __init__(self, J: BlockToeplitz, We: Any = 1.0, Wf: Any = 0.0, Wdf: Any = 0.0):
        J = _check_J(J)
        we, we_k = _as_weight("We", We, J.n, J.ny)
        wf, wf_k = _as_weight("Wf", Wf, J.n, J.nu)
        wdf, wdf_k = _as_weight("Wdf", Wdf, J.n, J.nu)
        self._J = J
        self._weights = (we_k, wf_k, wdf_k)
        self._core = _milc.BasisILC(J._op, we, wf, wdf)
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
        prob = self._core.prepare(basis._lifted)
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
        ea = as_signal("e", e, self._J.n, self._J.ny)
        prob = self._problem(basis)
        try:
            return prob.update(np.ascontiguousarray(th), _lift(ea))
        except ExcitationError as exc:
            raise _named(exc, basis) from None

    def gains(self, basis: Basis) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(Q, L) of (II.14): Q (nθ, nθ), L (nθ, n·ny) in lifted (channel-major) ordering.

        L is dense (nθ·n·ny values): use :meth:`update` for learning, this for inspection.
        """
        prob = self._problem(basis)
        try:
            q, lg = prob.gains()
        except ExcitationError as exc:
            raise _named(exc, basis) from None
        k = basis.ntheta
        return q.reshape(k, k), lg.reshape(k, -1)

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
        j0 = None
        if true_J is not None:
            j0 = _check_J(true_J)._op
        sr_l = None
        if sr is not None:
            sr_l = _lift(as_signal("sr", sr, self._J.n, self._J.ny))
        if isinstance(rtol, bool) or not isinstance(rtol, numbers.Real):
            raise TypeError(f"rtol: expected a float, got {type(rtol).__name__}")
        d = prob.analyze(j0, sr_l, float(rtol))
        k = basis.ntheta
        e_inf = d["e_inf"]
        return ConvergenceAnalysis(
            convergence_matrix=d["convergence_matrix"].reshape(k, k),
            convergence_norm=float(d["convergence_norm"]),
            spectral_radius=float(d["spectral_radius"]),
            converges=bool(d["converges"]),
            positive_definite=bool(d["positive_definite"]),
            singular_values=d["singular_values"],
            cond=float(d["cond"]),
            scaled_cond=float(d["scaled_cond"]),
            rank=int(d["rank"]),
            dependent=[[basis.names[int(i)] for i in g] for g in d["dependent"]],
            e_inf=None if e_inf is None else e_inf.reshape(self._J.ny, self._J.n).T,
            theta_inf=d["theta_inf"],
            method=str(d["method"]),
        )

    def __reduce__(self):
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
        ``"dense"``: K formed from the dense J and factored once by Cholesky (cached).
        ``"cg"``: conjugate gradients with the matrix-free J, preconditioned by the
        circulant (per-frequency nu×nu) approximation ``HᴴWeH + Wf + WΔf``.
        ``"auto"``: dense while n·nu <= 768, CG otherwise.
    tol : float
        Relative residual at which CG stops (the true residual is checked).
    maxiter : int or None
        CG iteration cap (None: 5000). A solve that stops above ``tol`` warns.

    After :meth:`update`, :attr:`info` describes the solve (method, iterations, residual).
    """

    __slots__ = ("_J", "_weights", "_method", "_tol", "_maxiter", "_core", "_info")

    def __init__(
        self,
        J: BlockToeplitz,
        We: Any = 1.0,
        Wf: Any = 0.0,
        Wdf: Any = 0.0,
        method: Solver = "auto",
        tol: float = 1e-10,
        maxiter: int | None = None,
    ):
        J = _check_J(J)
        we, we_k = _as_weight("We", We, J.n, J.ny)
        wf, wf_k = _as_weight("Wf", Wf, J.n, J.nu)
        wdf, wdf_k = _as_weight("Wdf", Wdf, J.n, J.nu)
        if method not in _SOLVERS:
            raise ValueError(f"method: expected one of {_SOLVERS}, got {method!r}")
        if isinstance(tol, bool) or not isinstance(tol, numbers.Real):
            raise TypeError(f"tol: expected a float, got {type(tol).__name__}")
        if not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"tol: expected a finite value > 0, got {tol!r}")
        if maxiter is not None:
            maxiter = as_positive_int("maxiter", maxiter)
        self._J = J
        self._weights = (we_k, wf_k, wdf_k)
        self._method = method
        self._tol = float(tol)
        self._maxiter = maxiter
        self._core = _milc.NormOptimalILC(J._op, we, wf, wdf, method, float(tol), maxiter)
        self._info: SolveInfo | None = None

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
    def info(self) -> SolveInfo | None:
        """The last solve's :class:`SolveInfo` (None before the first update)."""
        return self._info

    last_info = info

    def update(self, f: ArrayLike, e: ArrayLike) -> NDArray[np.float64]:
        """f_{j+1} (n, nu) from f_j (n, nu) and e_j (n, ny) (II.6). Sets :attr:`info`."""
        n, nu, ny = self._J.n, self._J.nu, self._J.ny
        fa = as_signal("f", f, n, nu)
        ea = as_signal("e", e, n, ny)
        out, (method, iterations, residual, converged) = self._core.update(_lift(fa), _lift(ea))
        self._info = SolveInfo(str(method), int(iterations), float(residual), bool(converged))
        if not converged:
            warnings.warn(
                f"NormOptimalILC: the {method} solve stopped at relative residual "
                f"{residual:.3e} > tol = {self._tol:.1e} after {iterations} iterations",
                RuntimeWarning,
                stacklevel=2,
            )
        return out.reshape(nu, n).T

    def __reduce__(self):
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
