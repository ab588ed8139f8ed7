"""What a learning campaign costs per trial on top of the learning law.

Run: python benches/bench_campaign.py

Ψ3 on the realistic virtual wire bonder at N = 3000: the in-memory ``BasisILC.update`` alone,
``Campaign.learn`` (reload check, guards, forecast, the file written atomically with fsync,
under the lock), the same with ``out=`` (the feedforward file committed with the decision:
prepared, state saved pending, renamed, state saved), ``Campaign.open``, and ``milc campaign
learn`` as a fresh process reading a CSV log and writing the CSV feedforward (interpreter
start and imports included). Best of 5.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from bench_operators import best_of

import milc
from milc import reference as R
from milc import wirebonder as W

N = 3000


def main() -> None:
    wb = W.WireBonder(fidelity="realistic")
    r = W.paper_task(wb, N)
    WE, WF, _ = W.paper_weights(wb, r)
    ref = R.Reference.from_samples(r.pos, wb.fs)
    J = wb.process_sensitivity(N).block_diagonal()
    off = {
        "growth": None,
        "patience": None,
        "predicted_growth": None,
        "applied": None,
        "model": None,
    }
    work = Path(tempfile.mkdtemp())
    c = milc.Campaign.create(work / "s.milc", J, {"preset": "psi3", "shift": 1.2}, fs=wb.fs,
                             We=WE, Wf=WF, guards=off)  # fmt: skip
    trial = wb.run(r, c.feedforward(ref))
    psi = c.basis(ref)
    c.learner.update(np.zeros(psi.ntheta), trial.e, psi)  # JΨ cached, as in a campaign
    t_update = best_of(lambda: c.learner.update(np.zeros(psi.ntheta), trial.e, psi), 5)
    rng = np.random.default_rng(0)

    def fresh() -> np.ndarray:  # a new trial each time (a repeated log is refused)
        return trial.e + 1e-12 * rng.standard_normal(trial.e.shape)

    t_learn = best_of(lambda: c.learn(fresh(), ref), 5)
    t_out = best_of(lambda: c.learn(fresh(), ref, out=work / "ff.csv"), 5)
    t_open = best_of(lambda: milc.Campaign.open(c.path), 5)
    logs = []
    for k in range(4):  # distinct logs: one is learnt once
        logs.append(work / f"t{k}.csv")
        np.savetxt(logs[-1], np.c_[trial.t, trial.r, trial.r - fresh()], delimiter=",",
                   comments="", header="t,r_x,r_y,r_z,y_x,y_y,y_z", fmt="%.17g")  # fmt: skip

    def cli() -> None:
        cmd = [sys.executable, "-m", "milc.cli", "campaign", "learn", str(work / "s.milc"),
               str(logs.pop()), "--out", str(work / "ff.csv")]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True)

    t_cli = best_of(cli, 3)
    size = os.path.getsize(c.path)
    trials = len(milc.Campaign.open(c.path).history)
    print(f"N = {N}, Ψ3 (12 θ), {trials} decisions in the file at the end ({size / 1e3:.0f} kB)")
    print(f"BasisILC.update (JΨ cached)        {t_update * 1e3:8.2f} ms")
    print(f"Campaign.learn (guards, fsync'd)   {t_learn * 1e3:8.2f} ms")
    print(f"Campaign.learn, out= (committed)   {t_out * 1e3:8.2f} ms")
    print(f"Campaign.open                      {t_open * 1e3:8.2f} ms")
    print(f"milc campaign learn (new process)  {t_cli * 1e3:8.0f} ms")


if __name__ == "__main__":
    main()
