"""Closed-loop throughput: the virtual wire bonder and milc.plants.ClosedLoop, Rust core vs
per-sample NumPy loops.

The wire bonder: both simulate the *same* realistic model (A.1 plus friction, stiffness
polynomial, flexible modes with cross coupling, 0.7-sample input delay, force ripple, motor
mismatch, encoder quantisation and noise) with fixed-step RK4, 2 substeps per sample, and the
same discrete PID + lead + low-pass controllers. The NumPy loop is checked against the Rust
result first (noise and quantisation off), then both are timed with every effect on,
interleaved, best of N each. One core: the Rust simulation is single-threaded.

ClosedLoop (a discrete LTI plant and controller of one's own, optionally a Python force law):
a member of milc.families and the gantry of examples/gantry.py, with and without their
Coulomb friction force law, against the per-sample NumPy loop ClosedLoop.run was before its
loop moved to the plant crate (checked against it first, then timed interleaved, best of N).

Markov parameters of a state-space model (milc.markov_parameters, the process sensitivity of
ClosedLoop): the plant crate against NumPy's blocked powers (the former implementation).

Run: python benches/bench_plant.py [--samples N] [--numpy-samples M] [--loop-samples K]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal

import milc
from milc import families
from milc._operators import state_space
from milc.plants import ClosedLoop
from milc.reference import Reference
from milc.wirebonder import AB383_LIKE, Params, WireBonder

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import gantry  # noqa: E402


def septic(t, t0, dur, dist):
    tau = np.clip((t - t0) / dur, 0.0, 1.0)
    return dist * (35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7)


def reference(wb: WireBonder, n: int) -> np.ndarray:
    """Back-and-forth point-to-point moves (X 3 mm, Y 2 mm, Z 2 mm), 80 ms per cycle."""
    t = np.arange(n) / wb.fs
    tc = np.mod(t, 0.08)
    r = np.zeros((n, 3))
    r[:, 0] = septic(tc, 0.005, 0.025, 3e-3) - septic(tc, 0.045, 0.025, 3e-3)
    r[:, 1] = septic(tc, 0.007, 0.020, 2e-3) - septic(tc, 0.047, 0.020, 2e-3)
    r[:, 2] = wb.equilibrium_z() + septic(tc, 0.010, 0.010, 2e-3) - septic(tc, 0.050, 0.010, 2e-3)
    return r


class NumpyWireBonder:
    """A straightforward NumPy/SciPy implementation of the same realistic closed loop."""

    def __init__(self, p: Params):
        self.p = p
        ts = 1.0 / p.fs
        self.ts = ts
        self.mx, self.my = p.m1 + p.m2 + p.m3, p.m2 + p.m3
        self.inertia = p.i3xx + p.m3 * (p.b32y**2 + p.b32z**2)
        on = lambda sw, v: v if sw else 0.0  # noqa: E731
        self.k = np.array(
            [
                on(p.stiffness_poly_on, p.k_gamma0),
                p.k_gamma,
                on(p.stiffness_poly_on, p.k_gamma2),
                on(p.stiffness_poly_on, p.k_gamma3),
            ]
        )
        self.kv = np.array([p.kvx, p.kvy, p.kvz]) * p.friction_viscous_on
        self.fc = np.array([p.fcx, p.fcy, p.fcz]) * p.friction_coulomb_on
        self.inv_vc = 1.0 / np.array([p.coulomb_v, p.coulomb_v, p.coulomb_w])
        self.flex = p.flexible_on
        self.wm = 2 * np.pi * np.array([p.mode_x, p.mode_y, p.mode_z])
        cross = p.mode_cross if (p.flexible_on and p.cross_coupling_on) else 0.0
        self.bmode = np.full((3, 3), cross)
        np.fill_diagonal(self.bmode, p.mode_rho if p.flexible_on else 0.0)
        self.ripple = p.ripple if p.ripple_on else 0.0
        self.ripple_k = 2 * np.pi / p.ripple_pitch
        self.phase = np.array([0.0, 1.1, 2.3])
        mism = np.array([p.kx_mismatch, p.ky_mismatch, p.kz_mismatch]) * p.motor_mismatch_on
        self.in_gain = 1.0 + mism
        self.sat = np.array([p.fx_max, p.fy_max, p.a * p.fz_max])
        d = p.delay_samples if p.delay_on else 0.0
        self.d_int = int(math.floor(d))
        self.d_frac = d - self.d_int
        # controllers: PI × lead × low-pass per axis, Tustin (scipy.signal.bilinear)
        gains = [1.0 / self.mx, 1.0 / self.my, -p.l / self.inertia]
        self.gain = np.zeros(3)
        self.secs = []  # per section: (n0, n1, n2, d1, d2) arrays over the 3 axes
        per_axis = []
        for bw, g in zip((p.bw_x, p.bw_y, p.bw_z), gains, strict=True):
            wc = 2 * np.pi * bw
            wi, wz, wp, wl = p.int_ratio * wc, wc / p.lead_ratio, wc * p.lead_ratio, p.lp_ratio * wc
            tfs = [
                ([1.0, wi], [1.0, 0.0]),
                ([1 / wz, 1.0], [1 / wp, 1.0]),
                ([wl**2], [1.0, 2 * p.lp_zeta * wl, wl**2]),
            ]
            c0 = np.prod([np.polyval(b, 1j * wc) / np.polyval(a, 1j * wc) for b, a in tfs])
            self.gain[len(per_axis)] = np.sign(g) / (abs(g) / wc**2 * abs(c0))
            sec = []
            for b, a in tfs:
                bz, az = signal.bilinear(b, a, fs=p.fs)
                bz = np.pad(bz / az[0], (0, 3 - len(bz)))
                az = np.pad(az / az[0], (0, 3 - len(az)))
                sec.append((bz, az))
            per_axis.append(sec)
        for s in range(3):
            nn = np.array([per_axis[i][s][0] for i in range(3)])  # (3 axes, 3)
            dd = np.array([per_axis[i][s][1] for i in range(3)])
            self.secs.append((nn[:, 0], nn[:, 1], nn[:, 2], dd[:, 1], dd[:, 2]))

    def spring(self, g):
        k = self.k
        return k[0] + g * (k[1] + g * (k[2] + g * k[3]))

    def hold_torque(self, g):
        p = self.p
        return self.spring(g) - p.m3 * p.g * (p.b32y * math.cos(g) - p.b32z * math.sin(g))

    def factor(self, s):
        pos = np.array([s[0], s[1], -self.p.l * s[2]])
        return self.in_gain * (1.0 + self.ripple * np.sin(self.ripple_k * pos + self.phase))

    def rhs(self, s, u, fac):
        p = self.p
        v = s[3:6]
        x = v * self.inv_vc
        f = u * fac - self.kv * v - self.fc * x / np.sqrt(1.0 + x * x)
        sg, cg = math.sin(s[2]), math.cos(s[2])
        h = p.m3 * (p.b32y * sg + p.b32z * cg)
        c = p.b32y * cg - p.b32z * sg
        ax = f[0] / self.mx
        ry = f[1] - p.m3 * v[2] ** 2 * c
        rz = f[2] + p.m3 * p.g * c - self.spring(s[2])
        det = self.my * self.inertia - h * h
        ay = (self.inertia * ry - h * rz) / det
        ag = (self.my * rz - h * ry) / det
        d = np.empty(12)
        d[0:3] = v
        d[3:6] = ax, ay, ag
        if self.flex:
            drive = self.bmode @ np.array([ax, ay, -p.l * ag])
            d[6:9] = s[9:12]
            d[9:12] = drive - 2 * p.mode_zeta * self.wm * s[9:12] - self.wm**2 * s[6:9]
        else:
            d[6:12] = 0.0
        return d

    def rk4(self, s, u, h):
        fac = self.factor(s)
        k1 = self.rhs(s, u, fac)
        k2 = self.rhs(s + 0.5 * h * k1, u, fac)
        k3 = self.rhs(s + 0.5 * h * k2, u, fac)
        k4 = self.rhs(s + h * k3, u, fac)
        return s + (h / 6.0) * (k1 + 2 * (k2 + k3) + k4)

    def run(self, r, f, seed=0):
        p = self.p
        n = r.shape[0]
        rng = np.random.default_rng(seed)
        s = np.zeros(12)
        s[0], s[1], s[2] = r[0, 0], r[0, 1], -r[0, 2] / p.l
        hold = np.array([0.0, 0.0, self.hold_torque(s[2]) / self.factor(s)[2]])
        # controllers at rest with output hold − f(0)
        state = []
        out = hold - f[0]
        x = np.zeros(3)
        for n0, _n1, n2, _d1, d2 in self.secs:
            state.append([out - n0 * x, n2 * x - d2 * out])
            x = out
        ring = [hold.copy() for _ in range(self.d_int + 2)]
        if self.d_frac > 0:
            n1 = max(1, round(p.substeps * self.d_frac))
            segs = [
                (self.d_frac * self.ts, n1, self.d_int + 1),
                ((1 - self.d_frac) * self.ts, max(1, p.substeps - n1), self.d_int),
            ]
        else:
            segs = [(self.ts, p.substeps, self.d_int)]
        y_out = np.empty((n, 3))
        noise = p.noise_std if p.noise_on else 0.0
        res = p.encoder_res
        for k in range(n):
            y = np.array([s[0] + s[6], s[1] + s[7], -p.l * s[2] + s[8]])
            if noise:
                y = y + noise * rng.standard_normal(3)
            if p.quantization_on:
                y = np.round(y / res) * res
            e = r[k] - y
            x = self.gain * e
            for (n0, n1, n2, d1, d2), st in zip(self.secs, state, strict=True):
                yy = n0 * x + st[0]
                st[0] = n1 * x - d1 * yy + st[1]
                st[1] = n2 * x - d2 * yy
                x = yy
            u = np.clip(x + f[k], -self.sat, self.sat)
            ring.insert(0, u)
            ring.pop()
            for h, ns, age in segs:
                for _ in range(ns):
                    s = self.rk4(s, ring[age], h / ns)
            y_out[k] = y
        return y_out


class NumpyClosedLoop:
    """The per-sample NumPy loop of ClosedLoop.run before it moved to the plant crate: the
    closed loop in z = [x_G, x_C] with inputs r and f + w (w the force law's force)."""

    def __init__(self, G, C, force=None, noise_std=0.0, seed=0):
        Ag, Bg, Cg, _, dt = state_space(G, "G")
        Ac, Bc, Cc, Dc, _ = state_space(C, "C")
        ny, nu, nc = Cg.shape[0], Bg.shape[1], Ac.shape[0]
        self.acl = np.block([[Ag - Bg @ Dc @ Cg, Bg @ Cc], [-Bc @ Cg, Ac]])
        self.br = np.vstack([Bg @ Dc, Bc])
        self.bf = np.vstack([Bg, np.zeros((nc, nu))])
        self.cy = np.hstack([Cg, np.zeros((ny, nc))])
        self.cu = np.hstack([-Dc @ Cg, Cc])
        self.dc = Dc
        self.ny, self.nu, self.dt = ny, nu, 1.0 / (1.0 / float(dt))
        self.force = force
        self.noise = np.broadcast_to(np.asarray(noise_std, dtype=np.float64), (ny,))
        self.seed, self.next_trial = seed, 0

    def run(self, reference, f=None):
        r = np.asarray(reference.pos)
        n = r.shape[0]
        ff = np.zeros((n, self.nu)) if f is None else np.asarray(f, dtype=np.float64)
        rng = np.random.default_rng([self.seed, self.next_trial])
        self.next_trial += 1
        noise = rng.standard_normal((n, self.ny)) * self.noise if np.any(self.noise) else None
        force, dt, t0 = self.force, self.dt, float(reference.t0)
        w = np.zeros(self.nu)
        eye = np.eye(self.acl.shape[0])
        z = np.linalg.solve(eye - self.acl, self.br @ r[0] + self.bf @ (ff[0] + w))
        y_prev = self.cy @ z
        if force is not None:
            w = np.asarray(force(t0, y_prev, np.zeros(self.ny)), dtype=np.float64)
            z = np.linalg.solve(eye - self.acl, self.br @ r[0] + self.bf @ (ff[0] + w))
            y_prev = self.cy @ z
        ny, acl, bf = self.ny, self.acl, self.bf
        out = np.vstack([self.cy, self.cu])
        drive = r @ self.br.T + ff @ bf.T
        u_open = r @ self.dc.T + ff
        ys, us = np.empty((n, ny)), np.empty((n, self.nu))
        zero_v = np.zeros(ny)
        for k in range(n):
            yu = out @ z
            y = yu[:ny] if noise is None else yu[:ny] + noise[k]
            if force is not None:
                v = (y - y_prev) / dt if k else zero_v
                w = np.asarray(force(t0 + k * dt, y, v), dtype=np.float64)
                z = acl @ z + drive[k] + bf @ w
            else:
                z = acl @ z + drive[k]
            ys[k] = y
            us[k] = yu[ny:] + u_open[k] + w
            y_prev = y
        return ys, us


def closed_loop_cases():
    """(name, states, ClosedLoop, its NumPy loop, a reference of n samples) per case."""
    st = families.family(1, seed=0)[0]  # a 4-axis member with modes and notches
    Gg, Cg = gantry.models()
    cases = []
    for force in (False, True):
        law = "Coulomb force law" if force else "linear"
        G, C = st.plant_model(), st.controller()
        nz = G.A.shape[0] + C.A.shape[0]
        cases.append(
            (
                f"families member 0 ({st.nu} axes, {nz} states), {law}",
                ClosedLoop(G, C, force=st.friction if force else None, noise_std=1e-7),
                NumpyClosedLoop(G, C, st.friction if force else None, 1e-7),
                lambda n, st=st: st.reference(n),
            )
        )
        Ag, Ac = state_space(Gg)[0], state_space(Cg)[0]
        cases.append(
            (
                f"gantry (2 axes, {Ag.shape[0] + Ac.shape[0]} states), {law}",
                gantry.gantry(friction=force),
                NumpyClosedLoop(Gg, Cg, gantry.coulomb if force else None, [2e-8, 2e-8], 1),
                lambda n: gantry.setpoint(n, [0.05, 0.03], [0.15, 0.12], [0.05, 0.08]),
            )
        )
    zero = np.zeros(2)

    def no_force(t, y, v):
        return zero

    cases.append(
        (
            "gantry, a force law returning zeros (the callback's cost)",
            ClosedLoop(Gg, Cg, force=no_force, noise_std=[2e-8, 2e-8], seed=1),
            NumpyClosedLoop(Gg, Cg, no_force, [2e-8, 2e-8], 1),
            lambda n: gantry.setpoint(n, [0.05, 0.03], [0.15, 0.12], [0.05, 0.08]),
        )
    )
    return cases


def tile(ref: Reference, n: int) -> Reference:
    """``ref``'s positions repeated to ``n`` samples (a long run of the same moves)."""
    reps = -(-n // ref.n)
    pos = np.tile(ref.pos, (reps, 1))[:n]
    return Reference.from_samples(pos, ref.fs)


def bench_closed_loop(
    samples: int, numpy_samples: int, repeat: int
) -> list[tuple[str, float, float, float]]:
    rows = []
    for name, plant, ref_loop, make_ref in closed_loop_cases():
        base = make_ref(2000)
        # 1. the same loop: ClosedLoop against the NumPy loop (same noise stream)
        y = plant.run(base).y
        y_np, _ = ref_loop.run(base)
        dev = np.abs(y - y_np).max() / np.abs(base.pos - base.pos[0]).max()
        # 2. throughput, interleaved, best of `repeat`
        force = "linear" not in name
        n = samples // 10 if force else samples
        r, rn = tile(base, n), tile(base, numpy_samples)
        best, best_np = math.inf, math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            plant.run(r)
            best = min(best, time.perf_counter() - t0)
            t0 = time.perf_counter()
            ref_loop.run(rn)
            best_np = min(best_np, time.perf_counter() - t0)
        rows.append((name, n / best, numpy_samples / best_np, dev))
    return rows


def numpy_markov(A, B, C, D, n):
    """h(0) = D, h(k) = C A^(k-1) B: powers advanced in blocks of m ≈ √n steps (A^m applied
    to m stacked terms at once), as milc computed it in NumPy before."""
    ny, nu = D.shape
    h = np.zeros((n, ny, nu))
    h[0] = D
    nx = A.shape[0]
    m = max(1, min(n - 1, int(np.sqrt(n)) + 1))
    P = np.empty((m, nx, nu))
    P[0] = B
    for r in range(1, m):
        P[r] = A @ P[r - 1]
    Am = np.linalg.matrix_power(A, m)
    k = 1
    while k < n:
        take = min(m, n - k)
        h[k : k + take] = np.einsum("ab,rbc->rac", C, P[:take])
        k += take
        if k < n:
            P = np.einsum("ab,rbc->rac", Am, P)
    return np.ascontiguousarray(np.transpose(h, (1, 2, 0)))


def bench_markov(repeat: int) -> None:
    print("Markov parameters of a random stable state-space model (dense A), best of", repeat)
    rng = np.random.default_rng(0)
    for nx, nu, n in [(40, 4, 6000), (100, 3, 5000)]:
        A = rng.standard_normal((nx, nx))
        A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
        B, C = rng.standard_normal((nx, nu)), rng.standard_normal((nu, nx))
        D = np.zeros((nu, nu))
        sys_ = signal.StateSpace(A, B, C, D, dt=1e-3)
        best, best_np = math.inf, math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            h = milc.markov_parameters(sys_, n)
            best = min(best, time.perf_counter() - t0)
            t0 = time.perf_counter()
            h_np = numpy_markov(A, B, C, D, n)
            best_np = min(best_np, time.perf_counter() - t0)
        dev = np.abs(h - h_np).max() / np.abs(h_np).max()
        print(
            f"  nx = {nx:3d}, {nu}×{nu}, n = {n}: milc {best * 1e3:7.1f} ms, NumPy "
            f"{best_np * 1e3:7.1f} ms, ratio {best_np / best:4.1f}x (max|Δh|/max|h| {dev:.0e})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000, help="samples for the Rust run")
    ap.add_argument("--numpy-samples", type=int, default=5_000, help="samples for NumPy")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--loop-samples", type=int, default=200_000, help="samples for a linear ClosedLoop run"
    )
    ap.add_argument("--skip-wirebonder", action="store_true")
    args = ap.parse_args()

    if not args.skip_wirebonder:
        bench_wire_bonder(args)
    print("milc.plants.ClosedLoop, one core (force-law runs: a tenth of --loop-samples)")
    print(f"  {'case':58s} {'ClosedLoop':>12s} {'NumPy loop':>12s} {'ratio':>7s}  max|Δy|/stroke")
    for name, rate, rate_np, dev in bench_closed_loop(
        args.loop_samples, args.numpy_samples, args.repeat
    ):
        print(
            f"  {name:58s} {rate / 1e3:9.1f} k/s {rate_np / 1e3:9.1f} k/s {rate / rate_np:6.1f}x"
            f"  {dev:.1e}"
        )
    bench_markov(args.repeat)


def bench_wire_bonder(args: argparse.Namespace) -> None:
    p = AB383_LIKE  # realistic, every effect on, RK4 with p.substeps = 2 substeps
    assert p.substeps == 2
    wb = WireBonder(p, fidelity="realistic")
    ref = NumpyWireBonder(p)

    # 1. same model: compare with noise and quantisation off
    pq = p.replace(noise_on=False, quantization_on=False)
    r = reference(wb, 2000)
    y_rust = WireBonder(pq, fidelity="realistic").run(r).y
    y_np = NumpyWireBonder(pq).run(r, np.zeros_like(r))
    dev = np.abs(y_rust - y_np).max() / np.abs(r - r[0]).max()
    print(f"same model: max |y_rust − y_numpy| / stroke = {dev:.1e} over 2000 samples")
    assert dev < 1e-9, dev

    # 2. throughput: Rust and NumPy runs interleaved (the machine may be shared), best of N
    r = reference(wb, args.samples)
    f = np.zeros_like(r)
    rn = reference(wb, args.numpy_samples)
    fn = np.zeros_like(rn)
    rigid = WireBonder(p, fidelity="rigid")
    best, best_np, best_rigid = math.inf, math.inf, math.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        wb.run(r, f)
        best = min(best, time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref.run(rn, fn)
        best_np = min(best_np, time.perf_counter() - t0)
        t0 = time.perf_counter()
        rigid.run(r, f)
        best_rigid = min(best_rigid, time.perf_counter() - t0)
    rust = args.samples / best
    numpy_rate = args.numpy_samples / best_np
    print("closed-loop simulation, realistic fidelity, RK4 with 2 substeps, one core")
    print(
        f"  milc (Rust)      {rust / 1e6:8.3f} M samples/s  "
        f"({args.samples} samples, best of {args.repeat})"
    )
    print(
        f"  NumPy/SciPy loop {numpy_rate / 1e3:8.3f} k samples/s  "
        f"({args.numpy_samples} samples, best of {args.repeat})"
    )
    print(f"  ratio            {rust / numpy_rate:8.0f} x")
    print(f"  milc, rigid      {args.samples / best_rigid / 1e6:8.3f} M samples/s")


if __name__ == "__main__":
    main()
