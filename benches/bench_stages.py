"""Standard norm-optimal ILC (II.6) on stage loops of :mod:`milc.families`: milc against a
dense NumPy solve of the same problem, and against CG and SciPy's LSQR on the Markov
parameters alone.

The problem of a real trial length: a stage under PID + lead feedback with a notch at each
lightly damped mode, a measurement delay, coupling and mixed units (N, N·m → m, rad), 5 kHz;
J0 = (I + GC)⁻¹G exact (``Stage.process_sensitivity``, carrying the loop's state space),
We = 1/max|e0|² per axis from the feedback-only error e0 of the stage's rest-to-rest move,
Wf = 1e-4, 1e-6, 1e-8, f_j = 0. The members: the planar stage (x, y, rz; one sample of
delay), the same with two samples, and draws of the family (2–4 axes, delay 0–2).

Per row:

* **milc** (``method="auto"``: the Riccati sweep of the loop's realisation as CG's
  preconditioner): the first update of a fresh learner (the sweep built there), the mean of
  later updates, iterations and residual;
* **dense**: LAPACK's LU solve (``np.linalg.solve``'s dgesv) of K = JᵀWeJ + Wf, K
  prebuilt in NumPy from the definition, both cores — the baseline of the speed-up, up to
  12 000 unknowns — and, per Wf, the Cholesky solve of K whose cost is the reference:
  ``cost rel`` = |cost(f) − cost(f*)| / cost(f*) of the cost (II.4); ``grad`` =
  ‖Jᵀ We (e − J f) − Wf f‖ / ‖Jᵀ We e‖, with J·f and Jᵀ·v by SciPy's ``dlsim`` on the
  loop's state space;
* **cg (Markov only)** (``--cg``): the spectral-factor CG on J's Markov parameters without
  its realisation and without the dense fallback (``maxiter`` 5000): iterations and the
  residual it reaches — the solver these loops had before;
* **lsqr** (``--lsqr``): SciPy's LSQR on the stacked [We^½ J; Wf^½] with the matrix-free J
  (2000 iterations).

    python benches/bench_stages.py                        # N = 3000 and 6500
    python benches/bench_stages.py --n 3000 --cg --lsqr   # one length, with the others
    python benches/bench_stages.py --dense-max 0    # no dense references
    python benches/bench_stages.py --n 6500 --ref-wf 1e-8  # one dense reference a member

Dense references need 2·(nu·N)²·8 bytes at once (6 GB for 19 500 unknowns): by default
they are formed up to 20 000 unknowns (the 3-axis members at N = 6500).

Targets: N = 6500 in <= 5 s with the cost within 1e-9 of the dense reference and
grad <= 1e-6; N = 3000 >= 20× faster than the dense solve, same run.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np
import scipy.linalg
import scipy.signal
import scipy.sparse.linalg

import milc
from milc import families

WFS = (1e-4, 1e-6, 1e-8)
LATER = 3
#: Unknowns up to which the LU solve (the speed-up's baseline) is timed.
SOLVE_MAX = 12_000


def members() -> dict[str, families.Stage]:
    out = {
        "planar (delay 1)": families.planar_stage(),
        "planar, delay 2": families.planar_stage(delay=2),
    }
    for k, st in enumerate(families.family(3, seed=24)):
        out[f"draw {k}: {len(st.axes)} axes, delay {st.delay}, {len(st.modes)} modes"] = st
    return out


def problem(stage: families.Stage, n: int):
    J = stage.process_sensitivity(n)
    e0 = stage.plant(friction=False).run(stage.reference(n)).e
    return J, e0, 1.0 / np.abs(e0).max(axis=0) ** 2


def time_milc(J, e0, we, wf) -> dict:
    nu, n = J.nu, J.n
    nilc = milc.NormOptimalILC(J, We=we, Wf=wf)
    t = time.perf_counter()
    f = nilc.update(np.zeros((n, nu)), e0)
    first = time.perf_counter() - t
    info_first = nilc.info
    later = []
    for k in range(LATER):
        t = time.perf_counter()
        nilc.update(np.zeros((n, nu)), (1.0 + 0.1 * k) * e0)
        later.append(time.perf_counter() - t)
    return dict(f=f, first=first, later=float(np.mean(later)), info=info_first, last=nilc.info)


def cg_markov_only(J, e0, we, wf) -> milc.SolveInfo:
    bare = milc.BlockToeplitz(J.markov, J.n)
    nilc = milc.NormOptimalILC(bare, We=we, Wf=wf, method="cg", max_dense_bytes=0)
    try:
        nilc.update(np.zeros((J.n, J.nu)), e0)
    except milc.ExcitationError as exc:
        msg = str(exc)
        res = float(msg.split("relative residual ")[1].split()[0])
        its = int(msg.split(" iterations")[0].rsplit(" ", 1)[1])
        return milc.SolveInfo("cg", its, res, False, 0, msg)
    return nilc.info


def lsqr(J, e0, we, wf, iters: int = 2000) -> tuple[float, int, float]:
    """SciPy's LSQR on [We^½ J; Wf^½ I] f = [We^½ e; 0]: time, iterations, normal-equation
    residual ‖Jᵀ We (e − J f) − Wf f‖ / ‖Jᵀ We e‖."""
    n, nu, ny = J.n, J.nu, J.ny
    sw = np.repeat(np.sqrt(we), n)
    sf = np.sqrt(wf)
    op = scipy.sparse.linalg.LinearOperator(
        (ny * n + nu * n, nu * n),
        matvec=lambda x: np.concatenate([sw * J.matvec(np.ravel(x)), sf * np.ravel(x)]),
        rmatvec=lambda y: J.rmatvec(sw * np.ravel(y)[: ny * n]) + sf * np.ravel(y)[ny * n :],
        dtype=np.float64,
    )
    rhs = np.concatenate([sw * milc.lift(e0), np.zeros(nu * n)])
    t = time.perf_counter()
    out = scipy.sparse.linalg.lsqr(op, rhs, atol=0.0, btol=0.0, iter_lim=iters)
    dt = time.perf_counter() - t
    x = out[0]
    b = J.rmatvec(sw * sw * milc.lift(e0))
    g = J.rmatvec(sw * sw * (milc.lift(e0) - J.matvec(x))) - wf * x
    return dt, int(out[2]), float(np.linalg.norm(g) / np.linalg.norm(b))


def normal_matrix(J, we) -> np.ndarray:
    """K₀ = JᵀWeJ (We constant in time) of a causal J, in NumPy from the definition
    ``K₀[c·n + s, d·n + r] = Σ_i w_i Σ_{t<n} h_ic(t − s) h_id(t − r)``: each block is the sum
    along its diagonals, from the bottom right, of ``Σ_i w_i u_ic u_idᵀ`` with
    ``u(s) = h(n − 1 − s)`` (O(nu²·n²) work; JᵀWeJ as a dense product costs 2·ny·nu²·n³)."""
    n, nu = J.n, J.nu
    h = np.zeros((J.ny, nu, n))
    h[:, :, : min(n, J.markov.shape[2])] = J.markov[:, :, :n]
    u = h[:, :, ::-1]
    K = np.empty((nu * n, nu * n))
    for c in range(nu):
        for d in range(nu):
            B = np.einsum("i,is,ir->sr", we, u[:, c], u[:, d])
            for row in range(n - 2, -1, -1):
                B[row, :-1] += B[row + 1, 1:]
            K[c * n : (c + 1) * n, d * n : (d + 1) * n] = B
    return K


def simulate(J, x: np.ndarray, adjoint: bool = False) -> np.ndarray:
    """J·x (or Jᵀ·x) of lifted x by SciPy's time-domain recursion on J's realisation."""
    A, B, C, D = J.realization
    if adjoint:
        sys = scipy.signal.dlti(A.T, C.T, B.T, D.T, dt=1.0)
        u = milc.unlift(x, J.ny)[::-1]
        return milc.lift(scipy.signal.dlsim(sys, u)[1][::-1])
    u = milc.unlift(x, J.nu)
    return milc.lift(scipy.signal.dlsim(scipy.signal.dlti(A, B, C, D, dt=1.0), u)[1])


def dense_reference(J, e0, we, wfs, time_solve: bool) -> dict:
    """The dense problem: K₀ = JᵀWeJ formed once (:func:`normal_matrix`), the time of
    LAPACK's LU solve (dgesv, as ``np.linalg.solve``, without its copy of K) of K = K₀ + Wf,
    and per Wf the Cholesky solution f*."""
    w = np.repeat(we, J.n)
    e = milc.lift(e0)
    b = simulate(J, w * e, adjoint=True)
    G = normal_matrix(J, we)
    out: dict = dict(w=w, e=e, b=b, f={})
    K = np.empty_like(G)
    if time_solve:
        np.copyto(K, G)
        K.flat[:: K.shape[0] + 1] += WFS[-1]
        t = time.perf_counter()
        scipy.linalg.solve(K, b, overwrite_a=True, check_finite=False)
        out["t_solve"] = time.perf_counter() - t
    for wf in wfs:
        np.copyto(K, G)
        K.flat[:: K.shape[0] + 1] += wf
        c = scipy.linalg.cho_factor(K, overwrite_a=True, check_finite=False)
        out["f"][wf] = scipy.linalg.cho_solve(c, b)
    return out


def judge(J, ref: dict, wf: float, x: np.ndarray) -> tuple[float, float]:
    """The cost (II.4) ‖e − Jf‖²_We + Wf‖f‖² and ‖Jᵀ We (e − J f) − Wf f‖ / ‖Jᵀ We e‖ of the
    lifted f = x (J·f by :func:`simulate`)."""
    w, e, b = ref["w"], ref["e"], ref["b"]
    r = e - simulate(J, x)
    cost = float(r @ (w * r) + wf * (x @ x))
    g = simulate(J, w * r, adjoint=True) - wf * x
    return cost, float(np.linalg.norm(g) / np.linalg.norm(b))


def run(n: int, dense_max: int, ref_wfs: tuple[float, ...], with_cg: bool, with_lsqr: bool) -> None:
    """Rows for trial length n; dense references (for the Wf in ``ref_wfs``) for members of
    at most ``dense_max`` unknowns, the LU solve timed up to ``SOLVE_MAX``."""
    print(f"\n## N = {n}, load {os.getloadavg()[0]:.1f}")
    print(
        "| member | unknowns | states | Wf | milc first | later | it. | residual | "
        "cost rel | grad | dense solve | speed-up | cg (Markov only): it., residual |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, st in members().items():
        J, e0, we = problem(st, n)
        runs = {wf: time_milc(J, e0, we, wf) for wf in WFS}
        dense = J.nu * n <= dense_max
        ref = dense_reference(J, e0, we, ref_wfs, J.nu * n <= SOLVE_MAX) if dense else None
        for wf in WFS:
            r = runs[wf]
            cg = (
                f"{c.iterations}, {c.residual:.1e}"
                if (c := with_cg and cg_markov_only(J, e0, we, wf))
                else "–"
            )
            if ref is not None and wf in ref["f"]:
                cost, grad = judge(J, ref, wf, milc.lift(r["f"]))
                cost_ref, _ = judge(J, ref, wf, ref["f"][wf])
                acc = f"{abs(cost - cost_ref) / cost_ref:.1e} | {grad:.1e}"
                t = ref.get("t_solve")
                solve = f"{t:.1f} s | {t / r['first']:.0f}×" if t else "– | –"
            else:
                acc, solve = "– | –", "– | –"
            print(
                f"| {name} | {J.nu * n} | {J.realization[0].shape[0]} | {wf:.0e} | "
                f"{r['first'] * 1e3:.0f} ms | {r['later'] * 1e3:.0f} ms | "
                f"{r['info'].iterations} | {r['info'].residual:.1e} | {acc} | {solve} | "
                f"{cg} |"
            )
        if with_lsqr:
            dt, its, g = lsqr(J, e0, we, WFS[-1])
            print(f"  lsqr (SciPy), Wf = {WFS[-1]:.0e}: {its} iterations, {dt:.1f} s, grad {g:.1e}")
        del ref


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, action="append", help="trial lengths (default 3000, 6500)")
    ap.add_argument(
        "--dense-max",
        type=int,
        default=20_000,
        help="dense references up to this many unknowns (default 20 000: 3 axes at N = 6500)",
    )
    ap.add_argument(
        "--ref-wf", type=float, action="append", help="Wf with a dense reference (default all)"
    )
    ap.add_argument("--cg", action="store_true")
    ap.add_argument("--lsqr", action="store_true")
    args = ap.parse_args()
    print(f"# milc {milc.__version__}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    warnings.simplefilter("ignore", RuntimeWarning)
    for n in args.n or [3000, 6500]:
        run(n, args.dense_max, tuple(args.ref_wf or WFS), args.cg, args.lsqr)


if __name__ == "__main__":
    main()
