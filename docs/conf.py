"""Sphinx configuration of the seqmarl documentation.

Build (warnings are errors in both):

    sphinx-build -W -b html docs docs/_build/html
    sphinx-build -W -b doctest docs docs/_build/doctest
"""

from __future__ import annotations

import datetime
import doctest
import os
import sys
import tempfile

# The package from this checkout (also when it is not installed), and the local extensions.
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.abspath(os.path.join(HERE, "..")))
sys.path.insert(0, os.path.join(HERE, "_ext"))

os.environ.setdefault("OMP_NUM_THREADS", "1")  # torch on few shared cores: single-threaded is faster

import seqmarl  # noqa: E402

# -- Project information ---------------------------------------------------------------------

project = "seqmarl"
author = "seqmarl contributors"
copyright = f"{datetime.date.today().year}, {author}"
release = seqmarl.__version__
version = ".".join(release.split(".")[:2])

# -- General configuration -------------------------------------------------------------------

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "seqmarl_cli",  # docs/_ext/seqmarl_cli.py: `seqmarl ... --help` rendered from the real parser
    "docstring_fixes",  # docs/_ext/docstring_fixes.py: a few docstrings that are not valid reST
]

source_suffix = {".rst": "restructuredtext"}
root_doc = "index"
language = "en"
exclude_patterns = ["_build", "README.md", "Thumbs.db", ".DS_Store"]
templates_path: list[str] = []
pygments_style = "sphinx"

# -- autodoc ---------------------------------------------------------------------------------

autodoc_default_options = {
    "members": True,
    "member-order": "bysource",
    "show-inheritance": True,
}
autodoc_typehints = "description"  # types next to the :param: lines, signatures stay readable
autodoc_typehints_description_target = "documented"
autodoc_class_signature = "mixed"
autodoc_preserve_defaults = True  # `n_steps=2048`, not the evaluated object
# The JaxMARL adapter imports jax / jaxmarl lazily today; mocking them keeps the API pages
# buildable without them (they pin gymnasium < 1.4 and live in an environment of their own).
autodoc_mock_imports = ["jax", "jaxmarl"]

# -- doctest ---------------------------------------------------------------------------------

# Examples that write files (saved policies, run folders, SB3's default logger folders) do so
# in a scratch folder.
_DOCTEST_DIR = tempfile.mkdtemp(prefix="seqmarl-doctest-")
doctest_global_setup = f"""
import os as _os
import warnings as _warnings

import torch as _torch

_torch.set_num_threads(1)
_warnings.filterwarnings("ignore")  # third-party deprecation notices are not part of the examples
try:  # the search example runs where the optuna extra is installed
    import optuna
except ImportError:
    optuna = None
_doc_cwd, _doc_sb3_logdir = _os.getcwd(), _os.environ.get("SB3_LOGDIR")
_os.chdir({_DOCTEST_DIR!r})
_os.environ["SB3_LOGDIR"] = _os.path.join({_DOCTEST_DIR!r}, "sb3-logs")
"""
doctest_global_cleanup = """
_os.chdir(_doc_cwd)
if _doc_sb3_logdir is None:
    _os.environ.pop("SB3_LOGDIR", None)
else:
    _os.environ["SB3_LOGDIR"] = _doc_sb3_logdir
"""
doctest_default_flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE | doctest.DONT_ACCEPT_TRUE_FOR_1
# Plain ``>>>`` lines in docstrings are not collected: the runnable examples are the
# `.. doctest::` / `.. testcode::` blocks of the pages.
doctest_test_doctest_blocks = ""

# -- HTML ------------------------------------------------------------------------------------

html_theme = "sphinx_rtd_theme"
html_title = f"seqmarl {release}"
html_static_path: list[str] = []
html_theme_options = {"navigation_depth": 3, "collapse_navigation": False}
html_show_sourcelink = False
