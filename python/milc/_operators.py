"""Lifted signals and the matrix-free block-Toeplitz operator J (paper IV.1–IV.2)."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _milc
from ._validate import (
    as_float_array,
    as_positive,
    as_positive_int,
    check_finite,
    check_size,
    frozen,
)

__all__ = ["BlockToeplitz", "lift", "markov_parameters", "state_space", "unlift"]

Method = Literal["auto", "fft", "direct"]
#: A state-space realisation (A, B, C, D) of J: h(0) = D, h(k) = C A^(k−1) B.
_Matrix = NDArray[np.float64]
Realization = tuple[_Matrix, _Matrix, _Matrix, _Matrix]


def lift(x: ArrayLike) -> NDArray[np.float64]:
    """Lift a signal of shape (N, c) to a channel-major vector of length N·c (II.2, III.8).

    ``lift(x)[ch*N + t] == x[t, ch]``, i.e. ``x.T.reshape(-1)``.

    Parameters
    ----------
    x : array_like, shape (N, c)
        A signal: N samples of c channels.

    Returns
    -------
    numpy.ndarray, shape (N·c,)
        The lifted vector, channel after channel.

    Raises
    ------
    ValueError
        ``x`` not two-dimensional or not finite.

    Examples
    --------
    >>> import numpy as np, milc
    >>> x = np.arange(6.0).reshape(3, 2)  # 3 samples of 2 channels
    >>> milc.lift(x)
    array([0., 2., 4., 1., 3., 5.])
    >>> milc.unlift(milc.lift(x), 2)
    array([[0., 1.],
           [2., 3.],
           [4., 5.]])
    """
    a = as_float_array("x", x)
    if a.ndim != 2:
        raise ValueError(f"x: expected a signal of shape (N, c), got shape {a.shape}")
    return np.ascontiguousarray(a.T).reshape(-1)


def unlift(v: ArrayLike, c: int) -> NDArray[np.float64]:
    """Inverse of :func:`lift`: a lifted vector of length N·c back to shape (N, c).

    Parameters
    ----------
    v : array_like, shape (N·c,)
        A channel-major lifted vector.
    c : int
        The number of channels.

    Returns
    -------
    numpy.ndarray, shape (N, c)
        The signal, ``unlift(v, c)[t, ch] == v[ch*N + t]``.

    Raises
    ------
    ValueError
        ``v`` not one-dimensional, its length not a multiple of ``c``, or ``c`` < 1.

    Examples
    --------
    >>> import numpy as np, milc
    >>> milc.unlift(np.array([0.0, 2.0, 4.0, 1.0, 3.0, 5.0]), 2)
    array([[0., 1.],
           [2., 3.],
           [4., 5.]])
    """
    a = as_float_array("v", v)
    c = as_positive_int("c", c)
    if a.ndim != 1:
        raise ValueError(f"v: expected a 1-D lifted vector, got shape {a.shape}")
    if a.shape[0] % c:
        raise ValueError(f"v: length {a.shape[0]} is not a multiple of c = {c}")
    return np.asarray(a.reshape(c, -1).T)


def _as_markov(markov: Any) -> NDArray[np.float64]:
    m = as_float_array("markov", markov)
    if m.ndim == 1:
        m = m.reshape(1, 1, -1)
    if m.ndim != 3:
        raise ValueError(
            f"markov: expected shape (ny, nu, L), or (L,) for SISO, got shape {m.shape}"
        )
    return np.ascontiguousarray(m)


def _rebuild(
    markov: NDArray[np.float64],
    n: int,
    start: int,
    method: str,
    realization: Realization | None = None,
) -> BlockToeplitz:
    return BlockToeplitz(markov, n, start, method=method, realization=realization)  # type: ignore[arg-type]


def _as_realization(op: _milc.BlockToeplitz, realization: Any, check: bool) -> Realization:
    """(A, B, C, D) as read-only 2-D float arrays; with ``check``, verified against ``op``'s
    Markov parameters by the core."""
    if not isinstance(realization, (tuple, list)) or len(realization) != 4:
        raise TypeError(
            "realization: expected a tuple (A, B, C, D) of 2-D arrays, got "
            f"{type(realization).__name__}"
        )
    mats = []
    for name, m in zip("ABCD", realization, strict=True):
        a = as_float_array(f"realization {name}", m)
        if a.ndim != 2:
            raise ValueError(f"realization {name}: expected a 2-D array, got shape {a.shape}")
        mats.append(frozen(np.array(a, dtype=np.float64, order="C")))
    out: Realization = (mats[0], mats[1], mats[2], mats[3])
    if check:
        _milc.check_realization(op, out)
    return out


class BlockToeplitz:
    """The lifted process-sensitivity operator J of a trial of ``n`` samples (IV.1–IV.2).

    ``J[i*n + t, j*n + s] = h_ij(t - s)`` with ``markov[i, j, k] = h_ij(start + k)``: a
    truncated finite-time convolution with zero initial and final conditions; ``start < 0``
    gives non-causal coefficients. J is never stored: products use cached FFT spectra of each
    block (or direct convolution for short responses; ``method="auto"`` picks by a measured
    crossover). Blocks that are zero cost nothing.

    Parameters
    ----------
    markov : array (ny, nu, L), or (L,) for SISO
        Markov parameters (impulse-response coefficients) in python-control's
        (outputs, inputs, time) order.
    n : int
        Trial length in samples, >= 1.
    start : int
        Lag of ``markov[:, :, 0]``; ``start <= 0`` allows non-causal responses.
    method : {"auto", "fft", "direct"}
        Product engine.
    realization : tuple (A, B, C, D), optional
        A state-space realisation of J (``h(0) = D``, ``h(k) = C A^(k−1) B``, ``start = 0``),
        checked against the Markov parameters. :class:`milc.NormOptimalILC` then solves
        exactly with a Riccati sweep (``method="riccati"``). J from
        :meth:`from_lti` and ``ClosedLoop.process_sensitivity`` carries one.

    Notes
    -----
    Operators are immutable, pickle, and can be shared between threads; the GIL is released
    during products.

    Examples
    --------
    A causal SISO response h(0..2) on a trial of 4 samples, and a non-causal one with
    coefficients at lags -1, 0, 1:

    >>> import numpy as np, milc
    >>> J = milc.BlockToeplitz([1.0, 0.5, 0.25], 4)
    >>> J
    BlockToeplitz(ny=1, nu=1, n=4, start=0, L=3, method='direct')
    >>> J.apply(np.ones((4, 1))).ravel()
    array([1.  , 1.5 , 1.75, 1.75])
    >>> milc.BlockToeplitz([0.5, 1.0, 0.5], 4, start=-1).to_dense()
    array([[1. , 0.5, 0. , 0. ],
           [0.5, 1. , 0.5, 0. ],
           [0. , 0.5, 1. , 0.5],
           [0. , 0. , 0.5, 1. ]])

    The transpose is applied matrix-free too: ``<J u, v> = <u, Jᵀ v>``.

    >>> u, v = np.random.default_rng(0).standard_normal((2, 4, 1))
    >>> bool(np.isclose(np.vdot(J.apply(u), v), np.vdot(u, J.apply_transpose(v))))
    True
    """

    __slots__ = ("_op", "_markov", "_requested", "_realization")

    def __init__(
        self,
        markov: ArrayLike,
        n: int,
        start: int = 0,
        *,
        method: Method = "auto",
        realization: Any = None,
    ):
        self._op = _milc.BlockToeplitz(_as_markov(markov), n, start, method)
        self._markov = frozen(self._op.markov())
        self._requested: str = method
        self._realization: Realization | None = (
            None if realization is None else _as_realization(self._op, realization, True)
        )

    @classmethod
    def _wrap(
        cls, op: _milc.BlockToeplitz, requested: str, realization: Realization | None = None
    ) -> BlockToeplitz:
        obj = cls.__new__(cls)
        obj._op = op
        obj._markov = frozen(op.markov())
        obj._requested = requested
        obj._realization = realization
        return obj

    @classmethod
    def _from_state_space(
        cls, A: Any, B: Any, C: Any, D: Any, n: int, method: Method = "auto"
    ) -> BlockToeplitz:
        """J of n samples from (A, B, C, D), carrying them as its realisation (consistent by
        construction, so not checked again)."""
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
        op = _milc.BlockToeplitz(_ss_markov(A, B, C, D, n), n, 0, method)
        return cls._wrap(op, method, _as_realization(op, (A, B, C, D), False))

    # -- properties ----------------------------------------------------------------------
    @property
    def ny(self) -> int:
        """Number of output channels.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.BlockToeplitz(np.ones((2, 3, 1)), 4).ny
        2
        """
        return int(self._op.ny)

    @property
    def nu(self) -> int:
        """Number of input channels.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.BlockToeplitz(np.ones((2, 3, 1)), 4).nu
        3
        """
        return int(self._op.nu)

    @property
    def n(self) -> int:
        """Trial length in samples.

        Examples
        --------
        >>> import milc
        >>> milc.BlockToeplitz([1.0, 0.5], 4).n
        4
        """
        return int(self._op.n)

    @property
    def start(self) -> int:
        """Lag of the first Markov parameter (<= 0 for non-causal responses).

        Examples
        --------
        >>> import milc
        >>> milc.BlockToeplitz([0.5, 1.0, 0.5], 4, start=-1).start
        -1
        """
        return int(self._op.start)

    @property
    def markov(self) -> NDArray[np.float64]:
        """The Markov parameters (ny, nu, L), read-only.

        Examples
        --------
        >>> import milc
        >>> milc.BlockToeplitz([1.0, 0.5], 4).markov
        array([[[1. , 0.5]]])
        """
        return np.asarray(self._markov.view())

    @property
    def method(self) -> str:
        """The product engine in use: ``"fft"`` or ``"direct"``.

        Examples
        --------
        >>> import milc
        >>> milc.BlockToeplitz([1.0, 0.5], 4, method="fft").method
        'fft'
        """
        return str(self._op.method)

    @property
    def shape(self) -> tuple[int, int]:
        """Shape of the lifted matrix, (n·ny, n·nu).

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.BlockToeplitz(np.ones((2, 3, 1)), 4).shape
        (8, 12)
        """
        return (self.n * self.ny, self.n * self.nu)

    @property
    def nonzero_blocks(self) -> int:
        """Number of blocks that are not identically zero.

        Examples
        --------
        >>> import numpy as np, milc
        >>> milc.BlockToeplitz(np.eye(2).reshape(2, 2, 1), 4).nonzero_blocks
        2
        """
        return int(self._op.nonzero_blocks)

    @property
    def realization(self) -> Realization | None:
        """The state-space realisation (A, B, C, D) J carries (read-only arrays), or None.

        Examples
        --------
        >>> import scipy.signal, milc
        >>> J = milc.BlockToeplitz.from_lti(scipy.signal.dlti([1.0], [1.0, -0.5], dt=1e-3), 4)
        >>> [m.shape for m in J.realization]
        [(1, 1), (1, 1), (1, 1), (1, 1)]
        >>> milc.BlockToeplitz([1.0], 4).realization is None
        True
        """
        return self._realization

    # -- products ------------------------------------------------------------------------
    def apply(self, u: ArrayLike) -> NDArray[np.float64]:
        """``y = J u`` for a signal ``u`` of shape (n, nu) (IV.1–IV.2, matrix-free).

        Parameters
        ----------
        u : array_like, shape (n, nu)
            An input signal over the trial, e.g. a feedforward f.

        Returns
        -------
        numpy.ndarray, shape (n, ny)
            The output ``J u``: the error change of a feedforward change is ``−J Δf``.

        Raises
        ------
        ValueError
            ``u`` of another shape, or not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 4), 4)  # h(0..2) = 0.5, 0.25, 0.125
        >>> J.apply(np.array([[1.0], [0.0], [0.0], [0.0]])).ravel()
        array([0.5  , 0.25 , 0.125, 0.   ])
        """
        return self._op.apply(as_float_array("u", u))

    def apply_transpose(self, e: ArrayLike) -> NDArray[np.float64]:
        """``x = Jᵀ e`` for a signal ``e`` of shape (n, ny) (the adjoint of :meth:`apply`).

        Parameters
        ----------
        e : array_like, shape (n, ny)
            An output signal over the trial, e.g. an error.

        Returns
        -------
        numpy.ndarray, shape (n, nu)
            ``Jᵀ e``, the gradient direction of ½‖e‖² with respect to f.

        Raises
        ------
        ValueError
            ``e`` of another shape, or not finite.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz(0.5 ** np.arange(1, 4), 4)
        >>> J.apply_transpose(np.array([[0.0], [0.0], [0.0], [1.0]])).ravel()
        array([0.   , 0.125, 0.25 , 0.5  ])
        """
        return self._op.apply_transpose(as_float_array("e", e))

    def matvec(self, v: ArrayLike) -> NDArray[np.float64]:
        """``J v`` on a lifted vector (channel-major, II.2): :meth:`apply` on ``unlift(v)``.

        Parameters
        ----------
        v : array_like, shape (n·nu,)
            A lifted input, ``[u_0(0..n-1), u_1(0..n-1), …]``.

        Returns
        -------
        numpy.ndarray, shape (n·ny,)
            The lifted output ``J v``.

        Raises
        ------
        ValueError
            ``v`` of another shape, or not finite.

        Examples
        --------
        >>> import milc
        >>> J = milc.BlockToeplitz([1.0, 0.5], 3)
        >>> J.matvec([1.0, 0.0, 0.0])
        array([1. , 0.5, 0. ])
        >>> J @ [1.0, 0.0, 0.0]  # the same product
        array([1. , 0.5, 0. ])
        """
        a = as_float_array("v", v)
        if a.shape != (self.n * self.nu,):
            raise ValueError(f"v: expected shape ({self.n * self.nu},), got {a.shape}")
        return np.asarray(self.apply(a.reshape(self.nu, self.n).T).T.reshape(-1))

    def rmatvec(self, w: ArrayLike) -> NDArray[np.float64]:
        """``Jᵀ w`` on a lifted vector (channel-major): :meth:`apply_transpose` lifted.

        Parameters
        ----------
        w : array_like, shape (n·ny,)
            A lifted output, e.g. a lifted error.

        Returns
        -------
        numpy.ndarray, shape (n·nu,)
            The lifted ``Jᵀ w``.

        Raises
        ------
        ValueError
            ``w`` of another shape, or not finite.

        Examples
        --------
        >>> import milc
        >>> milc.BlockToeplitz([1.0, 0.5], 3).rmatvec([0.0, 0.0, 1.0])
        array([0. , 0.5, 1. ])
        """
        a = as_float_array("w", w)
        if a.shape != (self.n * self.ny,):
            raise ValueError(f"w: expected shape ({self.n * self.ny},), got {a.shape}")
        return np.asarray(self.apply_transpose(a.reshape(self.ny, self.n).T).T.reshape(-1))

    def __matmul__(self, v: ArrayLike) -> NDArray[np.float64]:
        return self.matvec(v)

    def aslinearoperator(self) -> Any:
        """A :class:`scipy.sparse.linalg.LinearOperator` on lifted vectors: SciPy's solvers
        (``svds``, ``lsqr``, ``gmres``, …) work on J matrix-free.

        Returns
        -------
        scipy.sparse.linalg.LinearOperator
            Of shape (n·ny, n·nu), float64; its ``matvec``/``rmatvec`` are :meth:`matvec` and
            :meth:`rmatvec`, taking vectors of shape (n·nu,) or (n·nu, 1), as SciPy passes both.

        Examples
        --------
        >>> import numpy as np, scipy.sparse.linalg, milc
        >>> A = milc.BlockToeplitz([1.0, 0.5], 3).aslinearoperator()
        >>> A.shape
        (3, 3)
        >>> x = scipy.sparse.linalg.lsqr(A, np.array([1.0, 0.5, 0.0]), atol=1e-12, btol=1e-12)[0]
        >>> np.round(x, 6) + 0.0
        array([1., 0., 0.])
        """
        from scipy.sparse.linalg import LinearOperator

        def matvec(v: ArrayLike) -> NDArray[np.float64]:
            return self.matvec(np.ravel(v))

        def rmatvec(w: ArrayLike) -> NDArray[np.float64]:
            return self.rmatvec(np.ravel(w))

        return LinearOperator(self.shape, matvec=matvec, rmatvec=rmatvec, dtype=np.float64)

    def frequency_response(self, freqs: ArrayLike, fs: float) -> NDArray[np.complex128]:
        """The DTFT of the Markov parameters, H(e^{jω}) = Σ_k h(start + k) e^{−jω(start + k)}
        with ω = 2π·f/fs: the response of the infinite-time convolution behind J.

        Parameters
        ----------
        freqs : array_like, shape (nf,)
            Frequencies in Hz (finite).
        fs : float
            Sample rate in Hz (> 0).

        Returns
        -------
        ndarray, complex, shape (nf, ny, nu)

        Raises
        ------
        milc.NonFiniteError
            A non-finite frequency or ``fs``.
        milc.InvalidArgumentError
            ``fs <= 0``.

        Examples
        --------
        >>> import milc
        >>> J = milc.BlockToeplitz([0.5, 0.5], 8)
        >>> H = J.frequency_response([0.0, 250.0], 1000.0)
        >>> H.shape, complex(H[0, 0, 0])
        ((2, 1, 1), (1+0j))
        """
        f = as_float_array("freqs", freqs).reshape(-1)
        check_finite("freqs", f)
        rate = as_positive("fs", fs)
        lags = self.start + np.arange(self._markov.shape[2])
        phase = np.exp(-2j * np.pi * np.outer(f, lags) / rate)  # (nf, L)
        return np.asarray(np.einsum("fk,ijk->fij", phase, self._markov), dtype=np.complex128)

    def to_dense(self) -> NDArray[np.float64]:
        """The dense lifted matrix in the ordering of (IV.2), for small n.

        Returns
        -------
        numpy.ndarray, shape (n·ny, n·nu)
            ``J[i*n + t, j*n + s] = h_ij(t - s)``.

        Raises
        ------
        milc.MemoryBudgetError
            The matrix would not fit the memory budget (the message states the bytes); a
            ``MemoryError``.

        Examples
        --------
        >>> import milc
        >>> milc.BlockToeplitz([1.0, 0.5], 3).to_dense()
        array([[1. , 0. , 0. ],
               [0.5, 1. , 0. ],
               [0. , 0.5, 1. ]])
        """
        return self._op.to_dense()

    def block_diagonal(self) -> BlockToeplitz:
        """J with the coupling blocks (i != j) set to zero (paper IV-A).

        Returns
        -------
        BlockToeplitz
            The decoupled operator, of the same shape and method.

        Examples
        --------
        >>> import numpy as np, milc
        >>> J = milc.BlockToeplitz(np.ones((2, 2, 1)), 3)
        >>> J.nonzero_blocks, J.block_diagonal().nonzero_blocks
        (4, 2)
        """
        return BlockToeplitz._wrap(self._op.block_diagonal(), self._requested)

    # -- construction from models ---------------------------------------------------------
    @classmethod
    def from_lti(cls, sys: Any, n: int, *, method: Method = "auto") -> BlockToeplitz:
        """J from a discrete-time LTI model, with L = n Markov parameters h(0..n-1).

        Accepts :class:`scipy.signal.dlti` (TransferFunction, StateSpace, ZerosPolesGain) and
        python-control ``TransferFunction``/``StateSpace``, SISO and MIMO. J carries the
        model's state space as its :attr:`realization` (not for a python-control MIMO
        transfer function, whose realisation needs its optional slycot).

        Parameters
        ----------
        sys : scipy.signal.dlti, control.TransferFunction or control.StateSpace
            A discrete-time model with ny outputs and nu inputs.
        n : int
            Trial length in samples, >= 1.
        method : {"auto", "fft", "direct"}
            Product engine.

        Returns
        -------
        BlockToeplitz
            J of shape (n·ny, n·nu) with ``start = 0``.

        Raises
        ------
        ValueError
            A continuous-time model (discretise it first, e.g. ``control.c2d``), ``n`` < 1, or
            an impulse response that is not finite.
        TypeError
            A model of another kind.

        Examples
        --------
        >>> import scipy.signal, milc
        >>> J = milc.BlockToeplitz.from_lti(scipy.signal.dlti([1.0], [1.0, -0.5], dt=1e-3), 4)
        >>> J.markov
        array([[[0.  , 1.  , 0.5 , 0.25]]])
        """
        n = as_positive_int("n", n)
        if _is_control_tf(sys):
            # exact term by term; a SISO one carries its realisation (a MIMO one would need
            # python-control's optional slycot)
            markov = markov_parameters(sys, n)
            siso = (sys.noutputs, sys.ninputs) == (1, 1)
            real = state_space(sys)[:4] if siso else None
            return cls(markov, n, 0, method=method, realization=real)
        _check_discrete(sys, "sys")
        A, B, C, D, _ = state_space(sys)
        return cls._from_state_space(A, B, C, D, n, method)

    @classmethod
    def from_frf(
        cls,
        freqs: ArrayLike,
        H: ArrayLike,
        n: int,
        fs: float,
        f_max: float | None = None,
        *,
        taper: float = 0.25,
        n_noncausal: int | None = None,
        block_diagonal: bool = False,
        method: Method = "auto",
    ) -> BlockToeplitz:
        """J from a measured FRF by inverse FFT with a tapered cutoff (paper App. C).

        Non-causal coefficients land at negative lags; lags beyond the trial are dropped. See
        :func:`milc.ident.impulse_response` for the details and the time-limitedness warning.

        Parameters
        ----------
        freqs : array_like, shape (nf,)
            Frequencies in Hz, a uniform grid from 0 up to at most fs/2.
        H : array_like, complex, shape (ny, nu, nf)
            The FRF in python-control's layout (e.g. ``FRF.on_grid()`` of :mod:`milc.ident`).
        n : int
            Trial length in samples, >= 1.
        fs : float
            Sample rate in Hz.
        f_max : float, optional
            Cutoff in Hz of the taper; None uses the paper's fs/4.
        taper : float
            Width of the cosine taper as a fraction of ``f_max``.
        n_noncausal : int, optional
            Number of non-causal lags estimated; None uses M/8 with M = fs/df the window
            length (df the grid spacing).
        block_diagonal : bool
            Drop the coupling blocks (i != j), as :meth:`block_diagonal`.
        method : {"auto", "fft", "direct"}
            Product engine.

        Returns
        -------
        BlockToeplitz
            J of shape (n·ny, n·nu), ``start <= 0``.

        Raises
        ------
        ValueError
            A grid that is not uniform from 0, ``H`` of another shape, or values that are not
            finite (see :func:`milc.ident.impulse_response`).

        Examples
        --------
        A pure gain of 2 measured on 0..500 Hz at 1 kHz:

        >>> import numpy as np, milc
        >>> freqs = np.linspace(0.0, 500.0, 65)
        >>> J = milc.BlockToeplitz.from_frf(freqs, np.full((1, 1, 65), 2.0 + 0j), 16, 1000.0)
        >>> J.shape, bool(abs(J.frequency_response([0.0], 1000.0)[0, 0, 0] - 2.0) < 0.1)
        ((16, 16), True)
        """
        from .ident import impulse_response

        n = as_positive_int("n", n)
        markov, start = impulse_response(
            freqs, H, fs, f_max=f_max, taper=taper, n_noncausal=n_noncausal
        )
        lo = max(start, 1 - n)
        hi = min(start + markov.shape[2] - 1, n - 1)
        markov = markov[:, :, lo - start : hi - start + 1]
        J = cls(markov, n, lo, method=method)
        return J.block_diagonal() if block_diagonal else J

    # -- protocol ------------------------------------------------------------------------
    def __reduce__(self) -> tuple[Any, ...]:
        real = None if self._realization is None else tuple(np.array(m) for m in self._realization)
        return (_rebuild, (np.array(self._markov), self.n, self.start, self._requested, real))

    def __repr__(self) -> str:
        return (
            f"BlockToeplitz(ny={self.ny}, nu={self.nu}, n={self.n}, start={self.start}, "
            f"L={self._markov.shape[2]}, method={self.method!r})"
        )


def _tf_markov(num: Any, den: Any, n: int, where: str) -> NDArray[np.float64]:
    """The first ``n`` samples of the impulse response of ``num/den`` (powers of z, highest
    first), through the core's filter cascade (``milc_core::filter``; stable or not)."""
    b = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    a = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if a.size == 0:
        raise ValueError(f"sys: the denominator of {where} is zero")
    if b.size == 0:
        return np.zeros(n)
    if b.size > a.size:
        raise ValueError(
            f"sys: {where} is improper (numerator degree {b.size - 1} > denominator degree "
            f"{a.size - 1}); a non-causal model needs explicit markov with start < 0"
        )
    b = np.concatenate([np.zeros(a.size - b.size), b])
    impulse = np.zeros((n, 1))
    impulse[0] = 1.0
    return _milc.filter_cascade([(b.tolist(), a.tolist())], impulse)[:, 0]


def _is_control_tf(sys: Any) -> bool:
    if not type(sys).__module__.startswith("control"):
        return False
    import control

    return isinstance(sys, control.TransferFunction)


def _check_discrete(sys: Any, what: str) -> None:
    """TypeError for a model milc does not read, ValueError for a continuous-time one."""
    mod = type(sys).__module__
    if mod.startswith("scipy.signal"):
        import scipy.signal as sig

        if not isinstance(sys, sig.dlti):
            raise ValueError(
                f"{what}: expected a discrete-time system, got continuous-time "
                f"{type(sys).__name__} (discretise it first, e.g. with sys.to_discrete(dt))"
            )
        return
    if mod.startswith("control"):
        import control

        if not isinstance(sys, control.LTI):
            raise TypeError(f"{what}: expected an LTI system, got {type(sys).__name__}")
        if not sys.isdtime(strict=True):
            raise ValueError(
                f"{what}: expected a discrete-time system, got continuous-time "
                f"{type(sys).__name__} (discretise it first, e.g. with control.c2d(sys, dt))"
            )
        return
    raise TypeError(
        f"{what}: expected a scipy.signal.dlti or a python-control TransferFunction/StateSpace,"
        f" got {type(sys).__name__}"
    )


def state_space(sys: Any, what: str = "sys") -> tuple[NDArray[np.float64], ...]:
    """(A, B, C, D, dt) of a discrete-time LTI model (SciPy ``dlti`` or python-control);
    python-control converts transfer functions (MIMO ones need its optional slycot: give
    MIMO models as state space)."""
    _check_discrete(sys, what)
    if type(sys).__module__.startswith("scipy.signal"):
        ss = sys.to_ss()
        mats = (ss.A, ss.B, ss.C, ss.D)
        dt = ss.dt
    else:
        import control

        mats = control.ssdata(sys if isinstance(sys, control.StateSpace) else control.ss(sys))
        dt = sys.dt
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in mats)
    return A, B, C, D, np.asarray(float(dt))


def markov_parameters(sys: Any, n: int) -> NDArray[np.float64]:
    """Markov parameters h(0..n-1) of a discrete-time LTI model, shape (ny, nu, n).

    These are the true coefficients (python-control's ``impulse_response(sys).outputs * dt``).

    Parameters
    ----------
    sys : control.StateSpace, control.TransferFunction or scipy.signal.dlti
        A discrete-time model with ny outputs and nu inputs.
    n : int
        The number of coefficients, h(0) … h(n − 1).

    Returns
    -------
    numpy.ndarray, shape (ny, nu, n)
        ``markov[i, j, k] = h_ij(k)``, the layout :class:`BlockToeplitz` takes.

    Raises
    ------
    ValueError
        A continuous-time model, ``n`` < 1, or coefficients that are not finite.

    Examples
    --------
    >>> import scipy.signal, milc
    >>> milc.markov_parameters(scipy.signal.dlti([1.0], [1.0, -0.5], dt=1e-3), 5)
    array([[[0.   , 1.   , 0.5  , 0.25 , 0.125]]])
    """
    n = as_positive_int("n", n)
    _check_discrete(sys, "sys")
    if type(sys).__module__.startswith("control"):
        import control

        if isinstance(sys, control.TransferFunction):
            # term by term: exact, and no MIMO realisation needed
            num = getattr(sys, "num_list", sys.num)
            den = getattr(sys, "den_list", sys.den)
            ny, nu = sys.noutputs, sys.ninputs
            check_size("markov", (2, ny, nu, n))
            h = np.zeros((ny, nu, n))
            for i in range(ny):
                for j in range(nu):
                    h[i, j] = _tf_markov(num[i][j], den[i][j], n, f"output {i}, input {j}")
            return _finite_markov(h)
    A, B, C, D, _ = state_space(sys)
    return _ss_markov(A, B, C, D, n)


def _ss_markov(A: Any, B: Any, C: Any, D: Any, n: int) -> NDArray[np.float64]:
    """h(0) = D, h(k) = C A^(k−1) B (ny, nu, n), in the core, within the memory budget (the
    parameters and an operator's copy of them)."""
    check_size("markov", (2, *np.shape(D), n))
    return _finite_markov(_milc.ss_markov(A, B, C, D, n))


def _finite_markov(h: NDArray[np.float64]) -> NDArray[np.float64]:
    if not np.all(np.isfinite(h)):
        raise ValueError("sys: the impulse response is not finite (is the model unstable?)")
    return h
