"""Smoke test of an installed milc wheel, run from outside the source tree.

Checks that ``milc`` imports from the environment's site-packages (not a checkout), that the
extension is the limited-API (abi3) build, that a small basis ILC update runs and agrees with
its normal equations, and that the ``milc`` command answers ``milc demo --help``. CI then runs
``tests/test_examples.py`` in the same environment: every example of ``examples/`` with nothing
but the wheel and its ``control`` extra installed.
"""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
from pathlib import Path

import numpy as np

import milc

here = Path(milc.__file__).resolve()
assert "site-packages" in here.parts, f"milc imported from {here}, not from an installed wheel"
ext = Path(milc._milc.__file__).name
assert ".abi3." in ext, f"the extension {ext} is not an abi3 build"
dist = importlib.metadata.distribution("milc-ilc")
assert dist.version == milc.__version__, (dist.version, milc.__version__)

n = 200
J = milc.BlockToeplitz(0.5 ** np.arange(1, 30), n)
r = milc.reference.point_to_point(1e-3, 0.1, 0.02, n, 1000.0)
basis = milc.BasisBuilder(r).add("m", x="acc_x").add("kv", x="vel_x").build()
learner = milc.BasisILC(J, We=1.0, Wf=1e-6)
e = np.sin(2 * np.pi * np.arange(n) / n)[:, None]
theta = learner.update(np.zeros(2), e, basis)
Psi = basis.lifted()
JPsi = J.to_dense() @ Psi
A = JPsi.T @ JPsi + 1e-6 * Psi.T @ Psi
expected = np.linalg.solve(A, JPsi.T @ e[:, 0])
assert np.allclose(np.asarray(theta), expected, rtol=1e-8, atol=0), (theta, expected)

out = subprocess.run([sys.executable, "-m", "milc.cli", "demo", "--help"], capture_output=True,
                     text=True, check=True).stdout  # fmt: skip
assert "demo" in out.lower(), out
script = Path(sys.executable).with_name("milc")
subprocess.run([str(script), "demo", "--help"], capture_output=True, check=True)

print(f"wheel smoke test passed: milc {milc.__version__} from {here.parent} ({ext})")
