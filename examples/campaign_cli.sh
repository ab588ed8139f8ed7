#!/usr/bin/env bash
# A learning campaign driven by files, as on a machine whose controller exchanges files with
# the learning PC: init -> trials (the machine runs one and logs it; milc learns and writes the
# next feedforward) -> a manual rollback whose feedforward the machine runs next -> the step
# factor set back -> status. Then a campaign whose model does not fit the machine: the model
# guard refuses it. The "machine" is milc's realistic virtual wire bonder.
#
# Run: bash examples/campaign_cli.sh [WORKDIR]     (about a minute; WORKDIR default: a temp dir)
set -euo pipefail
work=${1:-$(mktemp -d)}
mkdir -p "$work" && cd "$work"
N=2000

# The model J (Markov parameters of the process sensitivity, causal: start = 0; on a real
# machine from an FRF measurement, see milc.ident) and the task, as the controller gives them.
python - "$N" <<'EOF'
import sys, numpy as np
from milc import wirebonder as W
n = int(sys.argv[1])
wb = W.WireBonder(fidelity="realistic")
J = wb.process_sensitivity(n).block_diagonal()
np.savez("model.npz", markov=J.markov, start=J.start, fs=wb.fs, n=n)
np.savez("wrong.npz", markov=-J.markov, start=J.start, fs=wb.fs, n=n)  # a loop wired reversed
EOF

cat > basis.toml <<'EOF'
preset = "psi3"   # the wire bonder's 12 physical parameters (III.12)
shift = 1.2       # samples: half a sample (zero-order hold) + the 0.7-sample input delay
EOF
cat > learn.toml <<'EOF'
We = [2.04e8, 2.78e8, 1.0e8]          # 1/(70 µm)², 1/(60 µm)², 1/(100 µm)²
Wf = [1.23e-7, 5.49e-7, 4.44e-3]      # 4e-4/(57 N)², 4e-4/(27 N)², 4e-4/(0.3 N·m)²
[guards]
amplitude = [60.0, 30.0, 1.0]         # actuator limits: N, N, N·m
growth = 2.0                          # a trial twice as bad as the best: roll back, halve the step
tolerance = [2e-7, 2e-7, 2e-7]        # freeze within 0.2 µm on every axis
[units]
x = "m"
y = "m"
z = "m"
EOF

# the machine: run trial K with the current feedforward file, log t, r, y, f as CSV
machine() {
    python - "$N" "$1" <<'EOF'
import os, sys, numpy as np
from milc import wirebonder as W
n, k = int(sys.argv[1]), int(sys.argv[2])
wb = W.WireBonder(fidelity="realistic")
r = W.paper_task(wb, n)
f = (np.loadtxt("ff.csv", delimiter=",", skiprows=1)[:, 1:] if os.path.exists("ff.csv")
     else np.zeros((n, 3)))
knock = np.zeros((n, 3))
if k == 3:  # someone leans on the X carriage: 60 N for 5 ms
    knock[500:550, 0] = 60.0
tr = wb.run(r, f + knock, trial=k)
np.savetxt(f"trial{k}.csv", np.c_[tr.t, tr.r, tr.y, f], delimiter=",", comments="",
           header="t,r_x,r_y,r_z,y_x,y_y,y_z,f_x,f_y,f_z", fmt="%.17g")
EOF
}

# the learning PC: exit 0 = ff.csv written, 3 = a guard refused (the machine keeps the
# feedforward it has), 2 = bad input
learn() {
    rc=0
    milc campaign learn "$1" "trial$2.csv" --out ff.csv || rc=$?
    if [ "$rc" -ne 0 ] && [ "$rc" -ne 3 ]; then exit "$rc"; fi
}

rm -f ff.csv
milc campaign init state.milc --model model.npz --basis basis.toml --config learn.toml --force
# trials 0-2 learn; the knock in trial 3 makes its error grow: an automatic rollback to the
# best trial's θ, whose feedforward is written, and the step factor halved; trial 4 learns
# with step 0.5
for k in 0 1 2 3 4; do
    machine "$k"
    learn state.milc "$k"
done
# The knock was a disturbance, not a bad step: the operator sets the step back to 1 (it
# would recover by itself after 3 steps without growth).
milc campaign set state.milc step=1
# The operator restores the θ machine trial 2 ran with: rollback writes its feedforward (for
# the reference the last learn wrote one for) and records it as the one to apply; the machine
# runs it, and the next learn accepts that trial.
milc campaign rollback state.milc --to trial:2 --out ff.csv
machine 5
learn state.milc 5
milc campaign status state.milc --plot campaign.png

# A model that does not predict the machine (its sign reversed): the first step is taken, the
# next trial's error does not change as the model predicted, and the model guard refuses it
# (exit 3, nothing written) with the figures.
rm -f ff.csv
milc campaign init wrong.milc --model wrong.npz --basis basis.toml --config learn.toml --force
machine 10
learn wrong.milc 10
machine 11
learn wrong.milc 11
echo "campaign in $work"
