"""Sphinx configuration: Markdown pages (MyST) and the API reference from the docstrings.

Built offline by ``make docs`` (no intersphinx, nothing fetched), warnings are errors.
"""

from __future__ import annotations

from pathlib import Path

import bfr_qp
from bfr_qp.harness.scenario_schema import schema_markdown

project = "bfr_qp"
author = "bfr_qp developers"
copyright = "the bfr_qp developers"
release = version = bfr_qp.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "Thumbs.db", ".DS_Store"]

# scenarios.md includes the table of every scenario-file key, generated from the schema
# (bfr_qp.harness.scenario_schema) at each build so that it cannot drift (git-ignored).
_GENERATED = Path(__file__).resolve().parent / "_generated"
_GENERATED.mkdir(exist_ok=True)
(_GENERATED / "scenario_schema.md").write_text(schema_markdown(), encoding="utf-8")
templates_path = ["_templates"]

# MyST: GitHub-style heading anchors so that links such as conventions.md#5-metrics work.
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

# API reference: autosummary writes one page per module into api/generated (git-ignored).
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_class_signature = "separated"

# Google-style docstrings; "Attributes:" as fields, so that a dataclass's attributes are
# not described twice (once by napoleon, once by autodoc).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

html_theme = "alabaster"
html_title = f"bfr_qp {release}"


def _join_returns_paragraph(app, what, name, obj, options, lines):  # noqa: ARG001
    """Join the first paragraph of a ``Returns:`` section into one line, before napoleon.

    Several docstrings describe a returned dict as an inline literal that spans lines
    (``{"a": ..., "b": ...}``). Napoleon reads a ``type: description`` pair from the first
    line only and would cut the literal there; joining the lines of that paragraph leaves
    the rendered text unchanged (a reST paragraph ignores its line breaks).
    """
    out: list[str] = []
    i = 0
    while i < len(lines):
        out.append(lines[i])
        if lines[i].strip() == "Returns:" and i + 1 < len(lines) and lines[i + 1].strip():
            indent = lines[i + 1][: len(lines[i + 1]) - len(lines[i + 1].lstrip())]
            j = i + 1
            para = []
            while j < len(lines) and lines[j].strip() and lines[j].startswith(indent):
                para.append(lines[j].strip())
                j += 1
            out.append(indent + " ".join(para))
            i = j
            continue
        i += 1
    lines[:] = out


def setup(app):
    """Run the Returns-paragraph join before napoleon (priority 500)."""
    app.connect("autodoc-process-docstring", _join_returns_paragraph, priority=400)
