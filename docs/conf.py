"""Sphinx configuration of the lanegame documentation (``docs/``).

Build: ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (``pip install -e
'.[docs]'``). Sphinx because the docstrings are written for it: autodoc reads their
``:func:``/``:class:`` roles as they are, and MyST reads the Markdown pages (docs/model.md and
docs/traffic.md keep their paths, since the code cites them by section). Nothing is fetched
from the network at build time (no intersphinx, no remote theme assets).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import docutils.frontend
import docutils.utils
from docutils.parsers.rst import Parser as _RstParser

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import lanegame  # noqa: E402

project = "lanegame"
author = "lanegame authors"
copyright = "lanegame authors"
version = release = lanegame.__version__

extensions = ["myst_parser", "sphinx.ext.autodoc"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "README.md", "**/.ipynb_checkpoints"]

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3  # GitHub-style anchors (docs/model.md#1-the-road) resolve here too

autodoc_member_order = "bysource"
# members defined in each module only (a package's re-exports are documented where they are
# defined, so a name has one target); no docstrings inherited from gymnasium or numpy
autodoc_default_options = {"members": True, "ignore-module-all": True}
autodoc_inherit_docstrings = False
autodoc_typehints = "description"
autodoc_type_aliases = {"ArrayLike": "ArrayLike", "npt.ArrayLike": "ArrayLike"}
autoclass_content = "class"
# the simulators' packages are imported lazily by lanegame; mock them so that the API pages
# build where they are not installed
autodoc_mock_imports = ["highway_env", "libsumo", "sumolib", "traci", "pygame"]

html_theme = "alabaster"
html_title = f"lanegame {release}"
html_static_path: list[str] = []
html_theme_options = {"description": "Learning structured driving strategies from "
                      "demonstration", "page_width": "1100px", "sidebar_width": "240px",
                      "fixed_sidebar": True}
html_sidebars = {"**": ["about.html", "navigation.html", "searchbox.html"]}


# Most docstrings are reStructuredText (roles, literals, lists); a few are laid out as plain
# text (aligned columns, ASCII tables). Those would render as broken markup and fail a build
# with warnings as errors, so a docstring that docutils cannot parse cleanly is shown as it
# was written, in a literal block, and the rest keep their roles and cross-references.
_ROLE = re.compile(r":(?:py:)?[a-z]+:`([^`]+)`")


def _parses_cleanly(text: str) -> bool:
    # the Sphinx roles need Sphinx's environment: check the layout with them as literals
    text = _ROLE.sub(r"``\1``", text)
    settings = docutils.frontend.get_default_settings(_RstParser)
    settings.report_level = 5
    settings.halt_level = 5
    settings.warning_stream = False
    doc = docutils.utils.new_document("<docstring>", settings)
    messages: list = []
    doc.reporter.attach_observer(lambda msg: messages.append(msg)
                                 if int(msg["level"]) >= 2 else None)
    try:
        _RstParser().parse(text, doc)
    except AttributeError:  # a Sphinx directive or role (it needs Sphinx's environment)
        return True
    return not messages


def _literal_if_not_rst(app, what, name, obj, options, lines):
    text = "\n".join(lines)
    if lines and not _parses_cleanly(text):
        lines[:] = ["::", ""] + ["    " + line for line in lines] + [""]


def setup(app):
    app.connect("autodoc-process-docstring", _literal_if_not_rst)
