"""Sphinx configuration: the Markdown pages of docs/ (MyST) and API pages from the docstrings.

Build: ``.venv/bin/sphinx-build -W --keep-going -b html docs docs/_build/html`` (the ``docs``
extra installs Sphinx and MyST; CI builds with warnings as errors)."""

from __future__ import annotations

import sys
from pathlib import Path

# The checkout these pages belong to, not whichever jaxgen is installed.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jaxgen  # noqa: E402

project = "jaxgen"
author = "the jaxgen authors"
release = version = jaxgen.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",  # Google-style "Args:" / "Returns:" / "Raises:" sections
    "sphinx.ext.viewcode",
]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
# Methods without their own docstring (e.g. a Gymnasium adapter's step) show none, not the base
# class's (Gymnasium's docstrings are written for its own docs).
autodoc_inherit_docstrings = False
autodoc_default_options = {"members": True, "show-inheritance": False}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
# Type hints name JAX and flax types (jax.Array, PRNGKey aliases) that have no Sphinx target here.
nitpicky = False

html_theme = "alabaster"
html_title = f"jaxgen {release}"
