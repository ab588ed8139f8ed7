"""Sphinx configuration of milc's documentation site.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (warnings are errors in CI).
The API reference is generated from the docstrings (numpydoc), the pages are Markdown
(MyST), and the gallery runs ``examples/*.py`` at their small sizes.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import milc

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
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
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "report/**", "gallery/*.ipynb", "gallery/*.py", "**.codeobj.json"]
templates_path = ["_templates"]

# Markdown: $…$ and $$…$$ math (equations keep the paper's numbers through \tag), definition
# lists, and heading anchors so that pages can link to each other's sections.
myst_enable_extensions = ["dollarmath", "amsmath", "deflist", "colon_fence"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# The API reference: one page per public name, generated from its docstring. No intersphinx:
# the build needs no network.
autosummary_generate = True
autosummary_imported_members = True
autodoc_typehints = "none"
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False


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
