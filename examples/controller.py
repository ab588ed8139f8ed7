"""
Into your controller: the learnt feedforward as C
=================================================

θ learnt on one move carries to moves nobody trained on, if the controller can compute
f(t) = Ψ(r(t))θ from its own setpoint generator, sample by sample. This example learns Ψ3 on
the virtual wire bonder (10 kHz), writes θ to a θ file, exports the basis as C99
(:func:`milc.export`) and runs it inside the 10 kHz loop of a small C "controller": the
controller checks the θ file's spec hash, loads θ by name, and evaluates its own 7th-order
setpoint generator at t + shift·Ts (the basis' preview) for a new move. Its feedforward is
compared with milc's and applied to the plant. ::

    python examples/controller.py            # 6 trials, 0.3 s moves
    python examples/controller.py --quick    # CI size
    python examples/controller.py --out gen  # keep theta.json, milc.h, milc.c, controller.c

Without a C compiler (``cc``) the code is generated but not compiled.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import milc
from milc import reference as R
from milc import wirebonder as W

#: The controller: a 10 kHz loop over one move. Its setpoint generator is a 7th-order
#: rest-to-rest profile per axis, evaluated at the sample time plus the basis' preview.
CONTROLLER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "milc.h"

#define TS 1e-4 /* 10 kHz */

/* x0 + D s((t - t0)/T), s(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7, and its derivatives */
static void poly7(double t, double x0, double D, double t0, double T, double out[MILC_NDER])
{
    double u = (t - t0) / T;
    int d;
    if (u <= 0.0 || u >= 1.0) {
        out[0] = u <= 0.0 ? x0 : x0 + D;
        for (d = 1; d < MILC_NDER; ++d) {
            out[d] = 0.0;
        }
        return;
    }
    out[0] = x0 + D * u * u * u * u * (35.0 + u * (-84.0 + u * (70.0 - 20.0 * u)));
    out[1] = D / T * u * u * u * (140.0 + u * (-420.0 + u * (420.0 - 140.0 * u)));
    out[2] = D / (T * T) * u * u * (420.0 + u * (-1680.0 + u * (2100.0 - 840.0 * u)));
    out[3] = D / (T * T * T) * u * (840.0 + u * (-5040.0 + u * (8400.0 - 4200.0 * u)));
    out[4] = D / (T * T * T * T) * (840.0 + u * (-10080.0 + u * (25200.0 - 16800.0 * u)));
}

/* argv: the θ file's spec hash, then name=value pairs (the controller's configuration layer
 * read them from theta.json), then the move: n, and x0 D t0 T per axis */
int main(int argc, char **argv)
{
    double theta[MILC_NTHETA], r[MILC_NCH][MILC_NDER], f[MILC_NU];
    double move[MILC_NCH][4];
    int k, c, found = 0;
    long t, n;
    if (argc != 2 + MILC_NTHETA + 1 + 4 * MILC_NCH || !milc_spec_hash_matches(argv[1])) {
        fprintf(stderr, "theta: not for this basis (spec hash %s)\n", MILC_SPEC_HASH);
        return 3;
    }
    for (k = 0; k < MILC_NTHETA; ++k) { /* θ by name, never by position */
        const char *arg = argv[2 + k], *eq = strchr(arg, '=');
        int i;
        for (i = 0; eq != NULL && i < MILC_NTHETA; ++i) {
            if (strncmp(arg, milc_theta_names[i], (size_t)(eq - arg)) == 0
                && milc_theta_names[i][eq - arg] == '\0') {
                theta[i] = strtod(eq + 1, NULL);
                ++found;
            }
        }
    }
    if (found != MILC_NTHETA) {
        fprintf(stderr, "theta: expected every name of milc_theta_names\n");
        return 3;
    }
    n = strtol(argv[2 + MILC_NTHETA], NULL, 10);
    for (c = 0; c < MILC_NCH; ++c) {
        for (k = 0; k < 4; ++k) {
            move[c][k] = strtod(argv[3 + MILC_NTHETA + 4 * c + k], NULL);
        }
    }
    for (t = 0; t < n; ++t) { /* the 10 kHz loop */
        const double preview = ((double)t + MILC_SHIFT) * TS; /* r at t + shift·Ts */
        for (c = 0; c < MILC_NCH; ++c) {
            poly7(preview, move[c][0], move[c][1], move[c][2], move[c][3], r[c]);
        }
        milc_feedforward((const double (*)[MILC_NDER])r, theta, f);
        printf("%.17g %.17g %.17g\n", f[0], f[1], f[2]); /* to the drive */
    }
    return 0;
}
"""


def main(quick: bool = False, echo: Any = print, out: str | None = None) -> dict[str, Any]:
    """Learn, export, compile and run; the files go to ``out`` (default: a temporary folder,
    removed afterwards)."""
    if out is not None:
        return run(quick, echo, Path(out))
    with tempfile.TemporaryDirectory(prefix="milc-controller-") as tmp:
        return run(quick, echo, Path(tmp))


def run(quick: bool, echo: Any, folder: Path) -> dict[str, Any]:
    wb = W.WireBonder(fidelity="realistic")
    n, trials = (2000, 4) if quick else (3000, 6)
    z0 = wb.equilibrium_z()
    task = W.paper_task(wb, n)
    J = wb.process_sensitivity(n).block_diagonal()
    learner = milc.BasisILC(J, *W.paper_weights(wb, task))
    spec = W.basis_spec("psi3", shift=0.5 + wb.delay)  # Ψ3 (III.12), ZOH and delay compensated
    h = milc.run_trials(wb, learner, spec.evaluate, [task] * trials, progress=False)
    theta = h.named_theta()

    folder.mkdir(parents=True, exist_ok=True)
    theta_file = folder / "theta.json"
    theta.to_json(theta_file, spec, units={"m1+m2+m3": "kg", "m2+m3": "kg"})
    files = milc.export(spec, theta_file, "c", folder)  # milc.h, milc.c
    (folder / "controller.c").write_text(CONTROLLER)
    echo(f"exported Ψ3 ({spec.ntheta} θ, spec hash {milc.spec_hash(spec)}) to "
         f"{', '.join(f.name for f in files)}")  # fmt: skip

    # a move the learner never saw: other distances, durations and start times
    moves = [(0.0, -4e-3, 0.015, 0.025), (0.0, 6e-3, 0.02, 0.03), (z0, 3e-3, 0.04, 0.015)]
    x0, dist, start, dur = (list(v) for v in zip(*moves, strict=True))
    new = R.point_to_point(dist, dur, start, n, wb.fs, initial=x0)
    f_milc = spec.evaluate(new).feedforward(theta)
    result: dict[str, Any] = {"theta": theta, "f_milc": f_milc, "f_c": None}
    cc = shutil.which("cc")
    if cc is None:
        echo("no C compiler (cc): the code is generated, not compiled")
        return result
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
    subprocess.run([cc, *flags, "-o", "controller", "controller.c", "milc.c", "-lm"],
                   cwd=folder, check=True)  # fmt: skip
    stored = json.loads(theta_file.read_text())  # what the controller's configuration reads
    named = [f"{k}={v!r}" for k, v in zip(stored["names"], stored["values"], strict=True)]
    args = [stored["spec_hash"], *named, str(n), *(repr(v) for m in moves for v in m)]
    loop = subprocess.run([str(folder / "controller"), *args], capture_output=True, text=True,
                          check=True)  # fmt: skip
    f_c = np.loadtxt(loop.stdout.splitlines())
    result["f_c"] = f_c
    scale = np.max(np.abs(f_milc), axis=0)
    result["deviation"] = np.max(np.abs(f_c - f_milc), axis=0) / scale
    echo(f"the C feedforward on the new move equals milc's within "
         f"{result['deviation'].max():.1e} of its peak per axis")  # fmt: skip
    wrong = subprocess.run([str(folder / "controller"), "0" * 16, *args[1:]],
                           capture_output=True, text=True, check=False)  # fmt: skip
    echo(f"a θ file of another basis: exit {wrong.returncode}, {wrong.stderr.strip()}")
    e_fb = np.max(np.abs(wb.run(new).e), axis=0)
    e_ff = np.max(np.abs(wb.run(new, f_c).e), axis=0)
    result["errors"] = (e_fb, e_ff)
    echo("  max |e| on the new move (µm, x/y/z): feedback only "
         + "/".join(f"{v:.1f}" for v in e_fb * 1e6) + ", with the C feedforward "
         + "/".join(f"{v:.2f}" for v in e_ff * 1e6))  # fmt: skip
    return result


def plot(result: dict[str, Any]) -> Any:
    """milc's and the C controller's feedforward on the new move."""
    import matplotlib.pyplot as plt

    f_milc, f_c = result["f_milc"], result["f_c"]
    t = np.arange(f_milc.shape[0]) * 1e-4
    fig, axes = plt.subplots(1, 3, figsize=(10, 3))
    for k, (ax, name) in enumerate(zip(axes, ["Fx (N)", "Fy (N)", "a·Fz (N·m)"], strict=True)):
        ax.plot(t, f_milc[:, k], lw=3, alpha=0.4, label="milc")
        if f_c is not None:
            ax.plot(t, f_c[:, k], "k--", lw=1, label="generated C")
        ax.set(xlabel="t (s)", ylabel=name)
    axes[0].legend()
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="Ψ3 learnt, exported as C, run in a 10 kHz loop.")
    p.add_argument("--quick", action="store_true", help="CI size")
    p.add_argument("--out", default=None, help="keep the generated files in this folder")
    a = p.parse_args()
    plot(main(a.quick, out=a.out))
    import matplotlib.pyplot as plt

    plt.show()
