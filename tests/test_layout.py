"""The package's layout: no import cycles, every public name exported once, option lists and
the stub derived from the core, the version from Cargo."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import sys
import typing
from pathlib import Path

import pytest

import milc
from milc import _milc

ROOT = Path(milc.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in ROOT.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The milc modules ``name`` imports anywhere in its file (function bodies included)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("milc")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("milc"):
                continue
            subs = {f"{mod}.{a.name}" for a in node.names} & known
            out |= subs or {mod}
    return {m for m in out if m in known and m != name}


def test_no_module_imports_one_that_imports_it_back():
    mods = _modules()
    known = set(mods) | {"milc._milc"}
    graph = {m: _imports(m, p, known) for m, p in mods.items()}
    # a submodule that imports its own package would make a cycle through __init__
    cycles = []
    for start in graph:
        stack = [(start, [start])]
        seen = set()
        while stack:
            node, path = stack.pop()
            for nxt in graph.get(node, ()):
                if nxt == start:
                    cycles.append(path + [nxt])
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, path + [nxt]))
    assert not cycles, cycles[:3]


def test_every_public_name_is_exported_once_and_resolves():
    for mod in (milc, milc.wirebonder, milc.ident, milc.reference, milc.plants):
        names = list(mod.__all__)
        assert len(names) == len(set(names)), mod.__name__
        for n in names:
            assert getattr(mod, n) is not None, (mod.__name__, n)
    # every public submodule is reachable from `import milc`
    for sub in ("ident", "plants", "reference", "wirebonder", "experiments"):
        assert getattr(milc, sub).__name__ == f"milc.{sub}"


def test_typed_option_lists_are_the_cores():
    from milc._ilc import Solver
    from milc._operators import Method

    assert typing.get_args(Solver) == tuple(_milc.SOLVERS)
    assert typing.get_args(Method) == tuple(_milc.METHODS)
    with pytest.raises(
        ValueError, match=r'method: expected one of \["auto", "dense", "cg", "riccati"\]'
    ):
        milc.NormOptimalILC(milc.BlockToeplitz([1.0], 4), method="qr")  # type: ignore[arg-type]


def test_stub_lists_every_parameter_with_its_kind():
    stub = ast.parse((ROOT / "_milc.pyi").read_text(encoding="utf-8"))
    cls = next(n for n in stub.body if isinstance(n, ast.ClassDef) and n.name == "Params")
    props = {
        f.name: ast.unparse(f.returns)
        for f in cls.body
        if isinstance(f, ast.FunctionDef)
        and any(isinstance(d, ast.Name) and d.id == "property" for d in f.decorator_list)
    }
    assert props == {name: kind for name, kind, _, _ in _milc.Params.fields()}


def test_version_comes_from_cargo():
    cargo = (ROOT.parents[1] / "Cargo.toml").read_text(encoding="utf-8")
    version = next(
        line.split("=")[1].strip().strip('"')
        for line in cargo.splitlines()
        if line.startswith("version")
    )
    assert milc.__version__ == version == importlib.metadata.version("milc-ilc")
    pyproject = (ROOT.parents[1] / "pyproject.toml").read_text(encoding="utf-8")
    assert 'dynamic = ["version"]' in pyproject and "\nversion =" not in pyproject


def test_old_module_path_warns_and_points_to_the_new_one():
    sys.modules.pop("milc._wb_basis", None)
    old = importlib.import_module("milc._wb_basis")
    with pytest.warns(DeprecationWarning, match="moved to milc.wirebonder.basis"):
        f = old.basis
    assert f is milc.wirebonder.basis
