"""Check that the extension build and the workspace's test build share their dependencies.

CI compiles the Rust dependencies once: `pip install` (maturin, the extension `milc-py`) and
`cargo test --workspace` must resolve every shared dependency with the same features, or cargo
compiles it (and everything above it) a second time. This compares `cargo tree`'s resolved
features of both builds and names each dependency whose features differ. Exits 1 if any does.
With ``--features`` it prints the cargo features the extension is built with (pyproject.toml's
``[tool.maturin] features``, which `.ci/run` passes to the test build) and exits.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python 3.10 (mypy installs tomli there)
    import tomli as tomllib

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
MATURIN = ",".join(tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))["tool"]["maturin"]
                   .get("features", []))  # fmt: skip
FEATURES = ["--features", MATURIN] if MATURIN else []


def resolved(args: list[str]) -> dict[tuple[str, str], set[str]]:
    """Each package (name, version) of the build and its resolved features."""
    out = subprocess.run(
        ["cargo", "tree", "-q", "--prefix", "none", "-f", "{p} [{f}]", *args],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    found: dict[tuple[str, str], set[str]] = {}
    for line in out.splitlines():
        m = re.match(r"(\S+) (v\S+)(?: \(.*?\))? \[(.*)\]", line.strip())
        if m:
            found[(m[1], m[2])] = {f for f in m[3].split(",") if f}
    return found


if sys.argv[1:] == ["--features"]:
    print(MATURIN)
    sys.exit(0)
extension = resolved(["-p", "milc-py", *FEATURES, "-e", "normal,build"])
tests = resolved(["--workspace", *FEATURES, "-e", "normal,build,dev"])
differ = [
    f"{name} {ver}: only the extension build {sorted(extension[k] - tests[k])}, "
    f"only the test build {sorted(tests[k] - extension[k])}"
    for k in sorted(extension.keys() & tests.keys())
    for name, ver in [k]
    if extension[k] != tests[k]
]
if differ:
    print("the extension and the test build resolve these dependencies differently (cargo",
          "compiles them twice; enable the features in crates/milc-py/Cargo.toml):",
          *differ, sep="\n  ")  # fmt: skip
    sys.exit(1)
print(f"shared build: {len(extension)} packages of the extension build, features as in the tests")
