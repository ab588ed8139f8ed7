"""The package's layout: no import cycles, every public name exported once, option lists and
the stub derived from the core, the version from Cargo."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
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


def _runtime_nodes(tree: ast.AST) -> list[ast.AST]:
    """Every node of ``tree`` except those under ``if TYPE_CHECKING:`` (never run)."""
    out: list[ast.AST] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        out.append(node)
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))
    return out


def _from_module(node: ast.ImportFrom, package: str) -> str:
    """The absolute module of ``from … import`` inside ``package``."""
    if not node.level:
        return node.module or ""
    base = package.split(".")
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The milc modules ``name`` imports anywhere in its file (function bodies included) when
    it runs."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("milc")}
        elif isinstance(node, ast.ImportFrom):
            mod = _from_module(node, package)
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


def _private_imports(name: str, path: Path) -> list[tuple[str, int]]:
    """The imports of ``name`` (a module below ``milc``) that name something private below
    ``milc``: a module or an imported name starting with ``_``. The experiments' own private
    modules (``milc.experiments._x``) are theirs to import."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    own = "milc.experiments."
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = _from_module(node, package)
            targets = [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t != "milc" and not t.startswith("milc."):
                continue
            parts = t.split(".")
            private = [i for i, p in enumerate(parts) if p.startswith("_") and p != "__future__"]
            # milc.experiments._common and names from it are the experiments' own
            if private and not (t.startswith(own) and private[0] == 2):
                out.append((f"{path.name}: {t}", node.lineno))
    return out


def test_the_experiments_use_only_the_public_api():
    mods = {m: p for m, p in _modules().items() if m.startswith("milc.experiments")}
    assert len(mods) > 5
    found = [hit for m, p in sorted(mods.items()) for hit in _private_imports(m, p)]
    assert not found, [f"{what} (line {line})" for what, line in found]


def test_the_private_import_check_catches_every_form(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from .._ilc import BasisILC\n"
        "from .. import _milc\n"
        "import milc._rational\n"
        "from milc._robust import x\n"
        "from .paper import _helper\n"
        "from .._validate import as_real\n"
        "def f():\n    from ..wirebonder._plant import WireBonder\n",
        encoding="utf-8",
    )
    good = tmp_path / "good.py"
    good.write_text(
        "from __future__ import annotations\n"
        "from .. import BasisILC, reference\n"
        "from ._common import Context, _local\n"
        "from ..wirebonder import paper_task\n"
        "import milc.reference\nimport numpy._core\n",
        encoding="utf-8",
    )
    assert len(_private_imports("milc.experiments.bad", bad)) == 7
    assert _private_imports("milc.experiments.good", good) == []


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


def rust_doctests(text: str) -> list[int]:
    """Lines of ``text`` (Rust source) where a doc comment opens a code block that rustdoc
    would compile as a doctest (any fence but ```text)."""
    found, inside = [], False
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s.startswith(("///", "//!")):
            continue
        fence = s[3:].strip()
        if fence.startswith("```"):
            if not inside and fence[3:].strip() != "text":
                found.append(no)
            inside = not inside
    return found


def test_rust_docs_have_no_doctests():
    """The crates set ``doctest = false`` (CI builds no doctest binaries): a code block in a
    doc comment must be ```text, or it would silently go untested."""
    crates = Path(__file__).resolve().parents[1] / "crates"
    for manifest in ["milc-core", "milc-plant", "milc-py"]:
        assert "doctest = false" in (crates / manifest / "Cargo.toml").read_text(encoding="utf-8")
    bad = {
        str(p.relative_to(crates)): lines
        for p in crates.rglob("*.rs")
        if (lines := rust_doctests(p.read_text(encoding="utf-8")))
    }
    assert not bad, f"doc comments with a doctest (make them ```text or unit tests): {bad}"


def test_the_doctest_check_catches_a_rust_block():
    code = "//! ```text\n//! y = J u\n//! ```\n/// ```\n/// let x = 1;\n/// ```\nfn f() {}\n"
    assert rust_doctests(code) == [4]
    assert rust_doctests(code.replace("/// ```\n/// let", "/// ```rust\n/// let")) == [4]
    assert rust_doctests(code.split("/// ```\n")[0]) == []


#: Imported by ``import milc`` only when a function that needs them runs: each costs from a
#: tenth of a second (tqdm) to a second (scipy.signal) at every start of the CLI and of every
#: worker process.
LAZY = ("scipy", "matplotlib", "control", "dask", "distributed", "xarray", "tqdm", "h5py")


def _imported_by(statement: str) -> list[str]:
    import subprocess
    import sys

    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return [m for m in out.stdout.split() if m.split(".")[0] in LAZY]


@pytest.mark.parametrize("statement", ["import milc", "import milc.cli"])
def test_import_milc_leaves_the_heavy_dependencies_unloaded(statement):
    assert _imported_by(statement) == []


def test_the_lazy_import_check_sees_an_eager_import():
    assert "scipy.signal" in _imported_by("import milc; import scipy.signal")
