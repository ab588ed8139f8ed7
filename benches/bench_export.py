"""Timing of the generated real-time code (milc.export): ns per sample of the C and the Rust
feedforward for Ψ3 (12 θ, 3 inputs) and a 40-column spec, with milc's own batched evaluation
(``spec.evaluate(reference) @ θ``) per sample in the same run for scale.

The C is compiled with ``cc -std=c99 -O2``, the Rust with ``rustc -O``; each harness calls the
feedforward once per sample over a 10 000-sample move (its derivatives precomputed, as a
setpoint generator would hand them over), 100 times, best of 5, and sums every output (the C
function is in its own translation unit, as in a controller; the Rust one is inlined, its
input hidden from the optimiser with ``black_box``).

Run: python benches/bench_export.py
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import milc
from milc import reference as R
from milc import wirebonder as W

N, REPEAT, BEST = 10_000, 100, 5

C_MAIN = """#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{p}.h"

static double now(void)
{{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}}

int main(int argc, char **argv)
{{
    FILE *fh = fopen(argv[argc - 1], "rb");
    static double buf[{P}_NTHETA + {n} * {P}_NCH * {P}_NDER];
    const double (*r)[{P}_NCH][{P}_NDER] = (const double (*)[{P}_NCH][{P}_NDER])(buf + {P}_NTHETA);
    double f[{P}_NU], sum = 0.0, best = 1e300;
    int k, rep;
    long t;
    if (fh == NULL || fread(buf, sizeof(double), sizeof(buf) / sizeof(double), fh) == 0) {{
        return 2;
    }}
    fclose(fh);
    for (rep = 0; rep < {best}; ++rep) {{
        double t0 = now(), dt;
        for (k = 0; k < {repeat}; ++k) {{
            for (t = 0; t < {n}; ++t) {{
                int u;
                {p}_feedforward(r[t], buf, f);
                for (u = 0; u < {P}_NU; ++u) {{
                    sum += f[u];
                }}
            }}
        }}
        dt = now() - t0;
        best = dt < best ? dt : best;
    }}
    printf("%.3f %g\\n", best / ((double){repeat} * {n}) * 1e9, sum);
    return 0;
}}
"""

RUST_MAIN = """#[path = "{p}.rs"]
mod {p};
use {p} as m;

fn main() {{
    let path = std::env::args().last().unwrap();
    let raw = std::fs::read(path).unwrap();
    let buf: Vec<f64> = raw
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let theta: [f64; m::NTHETA] = buf[..m::NTHETA].try_into().unwrap();
    let r: Vec<[[f64; m::NDER]; m::NCH]> = (0..{n})
        .map(|t| {{
            let at = m::NTHETA + t * m::NCH * m::NDER;
            let mut s = [[0.0; m::NDER]; m::NCH];
            for (c, sc) in s.iter_mut().enumerate() {{
                sc.copy_from_slice(&buf[at + c * m::NDER..at + (c + 1) * m::NDER]);
            }}
            s
        }})
        .collect();
    let (mut f, mut sum, mut best) = ([0.0; m::NU], 0.0, f64::INFINITY);
    for _ in 0..{best} {{
        let t0 = std::time::Instant::now();
        for _ in 0..{repeat} {{
            for s in &r {{
                m::feedforward(std::hint::black_box(s), &theta, &mut f);
                sum += f.iter().sum::<f64>();
            }}
        }}
        best = best.min(t0.elapsed().as_secs_f64());
    }}
    println!("{{:.3}} {{}}", best / ({repeat} as f64 * {n} as f64) * 1e9, sum);
}}
"""


def forty_columns() -> milc.BasisSpec:
    """Ψ3's rows, channels, constants and definitions with 40 columns: masses, viscous and
    Coulomb friction (sign and tanh), position polynomials, the coupling terms, jerk and snap
    and cross-axis products."""
    base = W.basis_spec("psi3")
    cols = list(base.columns)
    extra = []
    for ax, row in (("x", "fx"), ("y", "fy")):
        extra += [
            (f"fc_{ax}", ((row, f"sign(vel_{ax})"),)),
            (f"fs_{ax}", ((row, f"tanh(vel_{ax}/1e-3)"),)),
            (f"k_{ax}", ((row, f"pos_{ax}"),)),
            (f"k2_{ax}", ((row, f"pos_{ax}^2"),)),
            (f"j_{ax}", ((row, f"jerk_{ax}"),)),
            (f"s_{ax}", ((row, f"snap_{ax}"),)),
            (f"v2_{ax}", ((row, f"vel_{ax}*abs(vel_{ax})"),)),
        ]
    extra += [
        ("xy", (("fx", "acc_y*pos_x"), ("fy", "acc_x*pos_y"))),
        ("xz", (("fx", "acc_gamma*cos_gamma"), ("fz", "acc_x*sin_gamma"))),
        ("yz", (("fy", "acc_z*pos_y"), ("fz", "acc_y*pos_gamma"))),
        ("fc_z", (("fz", "sign(vel_gamma)"),)),
        ("fs_z", (("fz", "tanh(vel_gamma/1e-2)"),)),
        ("j_z", (("fz", "jerk_gamma"),)),
        ("s_z", (("fz", "snap_gamma"),)),
        ("g4", (("fz", "pos_gamma^4"),)),
        ("g5", (("fz", "pos_gamma^5"),)),
        ("v2_z", (("fz", "vel_gamma*abs(vel_gamma)"),)),
        ("pv", (("fy", "p*vel_y"), ("fz", "v*vel_gamma"))),
        ("qw", (("fy", "q*acc_y"), ("fz", "w*acc_gamma"))),
        ("e_x", (("fx", "exp(-abs(vel_x)/1e-2)*sign(vel_x)"),)),
        ("e_y", (("fy", "exp(-abs(vel_y)/1e-2)*sign(vel_y)"),)),
    ]
    cols += extra
    assert len(cols) == 40, len(cols)
    return milc.BasisSpec(
        rows=base.rows,
        columns=tuple(cols),
        definitions=base.definitions,
        constants=base.constants,
        shift=0.5,
        channels=base.channels,
    )


def run(cmd: list[str], cwd: Path) -> str:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}\n{res.stdout}\n{res.stderr}")
    return res.stdout


def main() -> None:
    wb = W.WireBonder()
    z0 = wb.equilibrium_z()
    ref = R.point_to_point([3e-3, 4e-3, -2e-3], [0.3, 0.35, 0.2], [0.1, 0.2, 0.3], N, wb.fs,
                           initial=[0, 0, z0])  # fmt: skip
    specs = {"psi3": W.basis_spec("psi3", shift=0.5), "forty": forty_columns()}
    cc, rustc = shutil.which("cc"), shutil.which("rustc")
    print(f"ns per sample, N = {N} samples × {REPEAT}, best of {BEST}; "
          f"load {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(f"  {'spec':6s} {'nθ':>3s} {'C':>8s} {'Rust':>8s} {'milc (batched)':>15s}")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for p, spec in specs.items():
            rng = np.random.default_rng(0)
            theta = rng.uniform(0.5, 2.0, spec.ntheta)
            derivs = ref.shifted(spec.shift).stacked().transpose(1, 2, 0).ravel()
            np.concatenate([theta, derivs]).astype("<f8").tofile(d / f"{p}.in")
            figures = {}
            if cc is not None:
                milc.export(spec, theta, "c", d, p)
                src = C_MAIN.format(p=p, P=p.upper(), n=N, repeat=REPEAT, best=BEST)
                (d / f"{p}_main.c").write_text(src)
                run([cc, "-std=c99", "-O2", "-o", f"{p}_c", f"{p}_main.c", f"{p}.c", "-lm"], d)
                figures["C"] = float(run([f"./{p}_c", f"{p}.in"], d).split()[0])
            if rustc is not None:
                milc.export(spec, theta, "rust", d, p)
                src = RUST_MAIN.format(p=p, n=N, repeat=REPEAT, best=BEST)
                (d / f"{p}_main.rs").write_text(src)
                run([rustc, "--edition", "2021", "-O", "-o", f"{p}_rs", f"{p}_main.rs"], d)
                figures["Rust"] = float(run([f"./{p}_rs", f"{p}.in"], d).split()[0])
            t = np.inf
            for _ in range(BEST):
                t0 = time.perf_counter()
                spec.evaluate(ref).columns @ theta
                t = min(t, time.perf_counter() - t0)
            cells = [f"{figures[k]:8.1f}" if k in figures else f"{'—':>8s}" for k in ("C", "Rust")]
            print(f"  {p:6s} {spec.ntheta:3d} {' '.join(cells)} {t / N * 1e9:15.1f}")


if __name__ == "__main__":
    main()
