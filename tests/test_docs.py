"""The documentation's examples run: the README's, and every block of the user guide
(docs/guide/) that is not marked as a sketch."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


def test_readme_example_runs_and_learns(capsys):
    from doc_numbers import check_readme_example, edited

    (code,) = blocks(ROOT / "README.md")
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "True"
    # the sentence under the example quotes its output; a figure edited by hand is caught
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert check_readme_example(readme, out) == []
    assert len(check_readme_example(edited(readme, "falls from ", "falls from 1"), out)) == 1


GUIDE = [
    (page.name, b)
    for page in sorted((ROOT / "docs" / "guide").glob("*.md"))
    for b in blocks(page)
    if not b.startswith("# a sketch")
]


@pytest.mark.parametrize(
    ("page", "code"), GUIDE, ids=[f"{p}-{k}" for k, (p, _) in enumerate(GUIDE)]
)
def test_guide_examples_run(page, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"docs/guide/{page}", "exec"), {})


def test_docs_link_nothing_outside_the_repository():
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)", path.read_text(encoding="utf-8")):
            if target.startswith(("http://", "https://")):
                continue
            resolved = (path.parent / target).resolve()
            assert resolved.is_relative_to(ROOT) and resolved.exists(), (path.name, target)


def public_objects():
    """(qualified name, object) of every public name of milc and its public submodules, and of
    the public methods and properties of its classes."""
    import importlib
    import inspect

    import milc

    modules = ["milc"] + [f"milc.{n}" for n in milc.__all__ if inspect.ismodule(getattr(milc, n))]
    out = []
    for mn in modules:
        m = importlib.import_module(mn)
        for n in m.__all__:
            obj = getattr(m, n)
            if inspect.ismodule(obj) or n == "__version__":
                continue
            out.append((f"{mn}.{n}", obj))
    return out


def test_api_reference_lists_every_public_name():
    documented, module = set(), None
    lines = (ROOT / "docs" / "api.rst").read_text(encoding="utf-8").splitlines()
    in_summary = False
    for line in lines:
        if m := re.match(r"\.\. currentmodule:: (\S+)", line):
            module = m.group(1)
        if line.startswith(".. autosummary::"):
            in_summary = True
        elif in_summary and re.match(r"   [A-Za-z_]\w*$", line):
            documented.add(f"{module}.{line.strip()}")
        elif in_summary and line and not line.startswith("   "):
            in_summary = False
    missing = sorted(q for q, _ in public_objects() if q not in documented)
    assert not missing, f"public names missing from docs/api.rst: {missing}"


def test_docstrings_parse_as_numpydoc():
    """A paragraph after a Parameters section belongs under Notes: numpydoc would otherwise
    read it as parameters (the reference would show it as a parameter name)."""
    import inspect
    import warnings

    from numpydoc.docscrape import NumpyDocString

    seen, bad = set(), []
    todo = []
    for qual, obj in public_objects():
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        todo.append((qual, obj))
        if inspect.isclass(obj):
            for an, a in vars(obj).items():
                if not an.startswith("_") or an == "__init__":
                    todo.append((f"{qual}.{an}", getattr(getattr(a, "fget", a), "__func__", a)))
    for qual, obj in todo:
        doc = inspect.getdoc(obj)
        if not doc or isinstance(obj, (str, int, float, tuple, dict)):
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            parsed = NumpyDocString(doc)
        bad += [(qual, str(w.message)) for w in caught]
        for section in ("Parameters", "Returns", "Yields", "Raises", "Attributes"):
            for p in parsed[section]:
                if not re.fullmatch(r"[\w*]+(\s*,\s*[\w*]+)*|", p.name.strip()):
                    bad.append((qual, f"{section}: {p.name[:60]!r}"))
    assert not bad, bad


def test_readme_links_nothing_relative():
    """The README is the package index's long description, where a relative link is dead."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    relative = [t for t in re.findall(r"\]\(([^)]+)\)", text) if "://" not in t]
    relative += re.findall(r"""(?:src|href)=["'](?![a-z]+://)([^"']+)""", text)
    assert not relative, relative


def test_cli_reference_shows_every_command_and_option():
    sys.path.insert(0, str(ROOT / "docs"))
    import cli_reference
    import click

    text = cli_reference.markdown()
    paths = [p for p, _ in cli_reference.commands()]
    for want in ["milc demo", "milc reproduce", "milc export", "milc campaign learn"]:
        assert want in paths
    sections = dict(zip(paths, re.split(r"^#+ `milc[^`]*`$", text, flags=re.M)[1:], strict=True))
    for path, ctx in cli_reference.commands():
        for param in ctx.command.params:
            names = param.opts if isinstance(param, click.Option) else [param.human_readable_name]
            for name in names:
                assert name in sections[path], (path, name)


def test_public_callables_have_numpydoc_sections():
    """Every public function, class and method has the sections the docs build validates
    (docstring, Parameters, Returns) and Examples, unless docs/numpydoc_pending.txt lists it."""
    import inspect

    from numpydoc.validate import validate

    pending = {ln.split()[0] for ln in (ROOT / "docs" / "numpydoc_pending.txt").read_text(
        encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")}  # fmt: skip
    names, seen = [], set()
    for qual, obj in public_objects():
        if id(obj) in seen or not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        seen.add(id(obj))
        names.append(qual)
        if inspect.isclass(obj):
            names += [f"{qual}.{an}" for an, a in vars(obj).items()
                      if not an.startswith("_") and (inspect.isfunction(a) or isinstance(
                          a, (classmethod, staticmethod)))]  # fmt: skip
    missing = []
    for qual in names:
        codes = {c for c, _ in validate(qual)["errors"]} & {"GL08", "PR01", "PR02", "RT01", "EX01"}
        if codes and qual not in pending:
            missing.append((qual, sorted(codes)))
    assert not missing, f"document these (numpydoc sections): {missing}"


def test_numpydoc_pending_list_is_current():
    """Each callable that docs/numpydoc_pending.txt exempts from the docs build's validation
    still lacks a section it names (a documented one must leave the list)."""
    from numpydoc.validate import validate

    lines = (ROOT / "docs" / "numpydoc_pending.txt").read_text(encoding="utf-8").splitlines()
    stale = []
    for line in lines:
        if not line.strip() or line.startswith("#"):
            continue
        name, *codes = line.split()
        found = {code for code, _ in validate(name)["errors"]}
        if not found & set(codes):
            stale.append(name)
    assert not stale, f"documented now, remove from docs/numpydoc_pending.txt: {stale}"


# ---- the guide's names link into the API --------------------------------------------------
FENCE = re.compile(r"^(`{3,}|~{3,}).*?^\1[ \t]*$", re.S | re.M)
ROLE = re.compile(r"\{py:\w+\}`([^`]+)`")
ANCHOR = re.compile(r"\]\(#(milc[\w.]*)\)")
SPAN = re.compile(r"(?<![`}\\])`((?:[^`\n]|\n(?![ \t]*\n))+)`(?!`)")  # not across a blank line
PATH = re.compile(r"[A-Za-z_][\w.]*")


def guide_names() -> dict[str, int]:
    """What a guide page may write for a public milc class or function, mapped to the
    object's id: its qualified name (``milc.wirebonder.WireBonder``), that without ``milc.``
    (``wirebonder.WireBonder``), and the bare name of a name of milc itself (``BasisILC``,
    ``lift``) or of a class only one submodule has (``WireBonder``, not ``Trial``)."""
    import inspect

    import milc

    names: dict[str, set[int]] = {}
    for qual, obj in public_objects():
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        parts = qual.split(".")
        spellings = [qual, ".".join(parts[1:])]
        if len(parts) == 2 or inspect.isclass(obj):
            spellings.append(parts[-1])
        for s in spellings:
            names.setdefault(s, set()).add(id(obj))
    out = {n: next(iter(ids)) for n, ids in names.items() if len(ids) == 1}
    return out | {n: id(getattr(milc, n)) for n in milc.__all__ if n in names}


def named(text: str, names: dict[str, int]) -> int | None:
    """The public callable a code span or a link target starts with (the longest dotted
    prefix that is one: ``Reference.from_samples(pos, fs)`` names ``Reference``), or None."""
    m = PATH.match(text.strip().lstrip("~!."))
    if not m:
        return None
    parts = m.group(0).rstrip(".").split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in names:
            return names[".".join(parts[:k])]
    return None


def unlinked_names(text: str, names: dict[str, int]) -> list[str]:
    """The code spans of a page (outside fenced blocks and roles) that name a public milc
    callable which no role or ``(#milc.…)`` link on the page points at: the first of each."""
    prose = FENCE.sub("", text)
    linked = {named(t.rsplit("<", 1)[-1].rstrip(">"), names) for t in ROLE.findall(prose)}
    linked |= {named(t, names) for t in ANCHOR.findall(prose)}
    out, seen = [], set()
    for span in SPAN.findall(prose):
        obj = named(span, names)
        if obj is not None and obj not in linked and obj not in seen:
            seen.add(obj)
            out.append(span)
    return out


GUIDE_PAGES = sorted((ROOT / "docs" / "guide").glob("*.md"))


@pytest.mark.parametrize("page", GUIDE_PAGES, ids=[p.name for p in GUIDE_PAGES])
def test_guide_links_the_names_it_mentions(page):
    """A guide page that names a public milc class or function in backticks links it to its
    API page somewhere on the page ({py:class}/{py:func} roles or ``(#milc.X)`` links, which
    the docs build resolves: a broken one fails it under -W)."""
    missing = unlinked_names(page.read_text(encoding="utf-8"), guide_names())
    assert not missing, f"{page.name}: link these to the API (the first mention): {missing}"


def test_guide_link_check_can_fail():
    names = guide_names()
    text = "Use `BasisILC(J, We=1.0)` and `milc.wirebonder.WireBonder`; `wb.run(r)`, `Trial`."
    assert unlinked_names(text, names) == ["BasisILC(J, We=1.0)", "milc.wirebonder.WireBonder"]
    linked = (
        "{py:class}`BasisILC <milc.BasisILC>`, then `BasisILC.update`; [x](#milc.Theta) `Theta`"
    )
    assert unlinked_names(linked, names) == []
    assert unlinked_names("```python\nmilc.lift(x)\n```\n`lift`", names) == ["lift"]
    assert unlinked_names("a span `milc.Theta(values,\n  names)` wrapped", names) != []


def test_campaign_cli_page_shows_the_run_not_a_copy():
    """The gallery's page of ``examples/campaign_cli.sh`` includes the output the docs build
    wrote (docs/conf.py runs the script), not text pasted into the page."""
    page = (ROOT / "docs" / "campaign-cli-example.md").read_text(encoding="utf-8")
    assert "```{literalinclude} _generated/campaign_cli_output.txt" in page
    assert "```{literalinclude} ../examples/campaign_cli.sh" in page
    assert not re.search(r"^(trial \d+|wrote |created |decision \d+)", page, re.M)
    conf = (ROOT / "docs" / "conf.py").read_text(encoding="utf-8")
    assert '"examples" / "campaign_cli.sh"' in conf and "campaign_cli_output.txt" in conf


def test_every_docstring_example_runs_under_doctest():
    """pytest's ``--doctest-modules`` collects a docstring only from the module that defines
    its object (by ``__module__``): the examples of a public callable whose docstring lives
    elsewhere — a compiled class of ``milc._milc``, a class renamed into ``milc`` — would
    never run. Each public docstring with an example must be one doctest finds in a module
    file of python/milc."""
    import doctest
    import importlib
    import inspect
    import pkgutil

    import milc

    found = set()
    finder = doctest.DocTestFinder(exclude_empty=True)
    for info in pkgutil.walk_packages(milc.__path__, "milc."):
        if info.name == "milc._milc":  # compiled: pytest collects no doctest from it
            continue
        found |= {t.docstring for t in finder.find(importlib.import_module(info.name))}
    found |= {t.docstring for t in finder.find(milc)}
    missing, seen = [], set()
    for qual, obj in public_objects():
        if id(obj) in seen or not inspect.isclass(obj) and not inspect.isfunction(obj):
            continue
        seen.add(id(obj))
        members = [(qual, obj)]
        if inspect.isclass(obj):
            members += [(f"{qual}.{n}", a) for n, a in vars(obj).items() if not n.startswith("_")
                        and (callable(a) or isinstance(a, (property, classmethod, staticmethod))
                             or inspect.isgetsetdescriptor(a))]  # fmt: skip
        for name, member in members:
            if isinstance(member, (staticmethod, classmethod)):
                member = member.__func__
            doc = getattr(member, "__doc__", None)
            if isinstance(doc, str) and ">>>" in doc and doc not in found:
                missing.append(name)
    assert not missing, f"examples no doctest runs: {missing}"
