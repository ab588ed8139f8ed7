"""The sdist holds what a build from it needs: the workspace, every crate's sources, the Python
package with its stub and marker, the licences and the README."""

from __future__ import annotations

import sys
import tarfile

(path,) = sys.argv[1:]
with tarfile.open(path) as tar:
    names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
required = ["Cargo.toml", "Cargo.lock", "pyproject.toml", "README.md", "LICENSE-MIT",
            "LICENSE-APACHE", "python/milc/__init__.py", "python/milc/_milc.pyi",
            "python/milc/py.typed"]  # fmt: skip
required += [f"crates/{c}/{f}" for c in ("milc-core", "milc-plant", "milc-py")
             for f in ("Cargo.toml", "src/lib.rs")]  # fmt: skip
missing = [r for r in required if r not in names]
assert not missing, f"{path}: missing {missing}"
print(f"sdist {path}: {len(names)} files, every required one present")
