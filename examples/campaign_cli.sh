#!/usr/bin/env bash
# A learning campaign driven by files, as on a machine whose controller exchanges files with
# the learning PC: init -> 8 x (the machine runs a trial and logs it; milc learns and writes
# the next feedforward) -> status. The "machine" is milc's realistic virtual wire bonder.
#
# Run: bash examples/campaign_cli.sh [WORKDIR]     (under a minute; WORKDIR default: a temp dir)
set -euo pipefail
work=${1:-$(mktemp -d)}
mkdir -p "$work" && cd "$work"
N=2000

# The model J (Markov parameters of the process sensitivity; on a real machine from an FRF
# measurement, see milc.ident) and the task, as the controller would give them.
python - "$N" <<'EOF'
import sys, numpy as np
from milc import wirebonder as W
n = int(sys.argv[1])
wb = W.WireBonder(fidelity="realistic")
np.savez("model.npz", markov=wb.process_sensitivity(n).block_diagonal().markov, fs=wb.fs, n=n)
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
EOF

milc campaign init state.milc --model model.npz --basis basis.toml --config learn.toml --force

for k in $(seq 0 7); do
    # the machine: run trial k with the current feedforward file, log t, r, y, f as CSV
    python - "$N" "$k" <<'EOF'
import os, sys, numpy as np
from milc import reference as R, wirebonder as W
n, k = int(sys.argv[1]), int(sys.argv[2])
wb = W.WireBonder(fidelity="realistic")
r = R.point_to_point([3e-3, 4e-3, -2e-3], [0.03, 0.035, 0.012], [0.02, 0.03, 0.05], n, wb.fs,
                     initial=[0, 0, wb.equilibrium_z()])
f = np.loadtxt("ff.csv", delimiter=",", skiprows=1)[:, 1:] if os.path.exists("ff.csv") else None
tr = wb.run(r, f, trial=k)
np.savetxt(f"trial{k}.csv", np.c_[tr.t, tr.r, tr.y, tr.f], delimiter=",", comments="",
           header="t,r_x,r_y,r_z,y_x,y_y,y_z,f_x,f_y,f_z", fmt="%.17g")
EOF
    # the learning PC: exit 0 = ff.csv written, 3 = a guard refused (the machine keeps the
    # feedforward it has), 2 = bad input
    rc=0
    milc campaign learn state.milc "trial$k.csv" --out ff.csv || rc=$?
    if [ "$rc" -ne 0 ] && [ "$rc" -ne 3 ]; then exit "$rc"; fi
done

milc campaign status state.milc --plot campaign.png
echo "campaign in $work"
