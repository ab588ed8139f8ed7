"""The documentation's examples run: the README's, and every block of docs/guide.md that is
not marked as a sketch."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


def test_readme_example_runs_and_learns(capsys):
    (code,) = blocks(ROOT / "README.md")
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "True"


GUIDE = [b for b in blocks(ROOT / "docs" / "guide.md") if not b.startswith("# a sketch")]


@pytest.mark.parametrize("k", range(len(GUIDE)))
def test_guide_examples_run(k, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(GUIDE[k], f"docs/guide.md block {k}", "exec"), {})


def test_docs_link_nothing_outside_the_repository():
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)", path.read_text(encoding="utf-8")):
            if target.startswith(("http://", "https://")):
                continue
            resolved = (path.parent / target).resolve()
            assert resolved.is_relative_to(ROOT) and resolved.exists(), (path.name, target)
