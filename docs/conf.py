"""Sphinx configuration of milc's documentation site.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (warnings are errors in CI).
The API reference is generated from the docstrings (numpydoc), the pages are Markdown
(MyST), the gallery runs ``examples/*.py`` at their small sizes, and ``milc demo`` runs when
the build starts: its figure and output on the pages are the ones of this build. The CLI
reference is generated from the click commands. Both are written to ``docs/_generated/``.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Any

import milc

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "docs" / "_generated"
sys.path.insert(0, str(ROOT / "examples"))
sys.path.insert(0, str(ROOT / "docs"))
os.environ.setdefault("MPLBACKEND", "Agg")

project = "milc"
author = "The milc developers"
copyright = "2026, the milc developers"  # noqa: A001
release = milc.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "sphinx.ext.viewcode",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = [
    "_build",
    "_generated",
    "report/**",
    "gallery/*.ipynb",
    "gallery/*.py",
    "**.codeobj.json",
]
templates_path = ["_templates"]

# Quotes and dashes as written: generated text (the report's verdicts) quotes code-like names.
smartquotes = False

# Markdown: $…$ and $$…$$ math (equations keep the paper's numbers through \tag), definition
# lists, and heading anchors so that pages can link to each other's sections.
myst_enable_extensions = ["dollarmath", "amsmath", "deflist", "colon_fence"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# The API reference: one page per public name, generated from its docstring, with [source]
# links to the Python code (viewcode). No intersphinx: the build needs no network and no
# local inventory of NumPy, SciPy, python-control or Dask is at hand.
autosummary_generate = True
autosummary_imported_members = True
autodoc_typehints = "none"
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# numpydoc validates every docstring the reference shows (a warning, so an error under -W):
# a docstring, its Parameters, no unknown parameter, a Returns section. Examples are checked
# by tests/test_docs.py for callables only (numpydoc asks them of data too). The callables
# in numpydoc_pending.txt still lack a section: the tests check that each listed one still
# does (a documented one leaves the list) and that no other callable lacks one.
numpydoc_validation_checks = {"GL08", "PR01", "PR02", "RT01"}
PENDING = [ln.split()[0] for ln in (ROOT / "docs" / "numpydoc_pending.txt").read_text(
    encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]  # fmt: skip
numpydoc_validation_exclude = {rf"^{re.escape(name)}$" for name in PENDING}
# an instance (the default Params) is validated against its class's docstring, whose
# Parameters (the constructor's **kwargs) an instance has no signature for
numpydoc_validation_exclude.add(r"^milc\.wirebonder\.AB383_LIKE$")


def _example_argv(gallery_conf: object, script_vars: dict[str, str]) -> list[str]:
    """Examples with a ``--quick`` flag run at their CI size when the docs build."""
    text = Path(script_vars["src_file"]).read_text(encoding="utf-8")
    return ["--quick"] if '"--quick"' in text else []


sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "gallery",
    "filename_pattern": r".*\.py$",
    "reset_argv": _example_argv,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "show_memory": False,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
}

# sphinx-gallery keeps a function (reset_argv) in its configuration, which Sphinx cannot cache.
suppress_warnings = ["config.cache"]

html_theme = "pydata_sphinx_theme"
html_title = f"milc {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path: list[str] = []
html_show_sourcelink = False


def _generate(app: object) -> None:
    """``milc demo`` (its figure and the printed tables the pages show) and the CLI reference
    into ``docs/_generated/``."""
    import cli_reference

    from milc._demo import run_demo

    lines: list[str] = []
    run_demo(GENERATED, progress=False, echo=lines.append)
    shown = [ln for ln in lines if not ln.startswith(("convergence figure:", "elapsed:"))]
    (GENERATED / "demo_output.txt").write_text("\n".join(shown).rstrip() + "\n", encoding="utf-8")
    (GENERATED / "cli.md").write_text(cli_reference.markdown(), encoding="utf-8")


def setup(app: Any) -> None:
    app.connect("builder-inited", _generate)
