"""Sphinx configuration: the API reference from the docstrings (autodoc + numpydoc) and the
Markdown pages of this folder (myst-parser).

    python3 -m sphinx -W -b html docs out/docs
"""
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)     # document the tree being built, not another installed copy

import rtmhempc  # noqa: E402

project = "rtmhempc"
release = version = getattr(rtmhempc, "__version__", "0.1.0")
copyright = "the rtmhempc authors, Apache-2.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
templates_path = []

# API: one page per module, written at build time by walking the package (a module added, moved
# or renamed needs no edit here); autodoc documents what each module's __all__ exports and
# defines itself (a name re-exported from a lower module is documented there, once)
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"          # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False  # autodoc lists the members; numpydoc's tables would duplicate them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]

html_theme = "alabaster"
html_static_path = []


def _write_api_pages(app):
    import pkgutil

    out = os.path.join(app.srcdir, "api", "generated")
    os.makedirs(out, exist_ok=True)
    mods = sorted(m.name for m in pkgutil.walk_packages(rtmhempc.__path__, "rtmhempc."))
    pages = {}
    for mod in mods:
        pages[mod] = f"{mod}\n{'=' * len(mod)}\n\n.. automodule:: {mod}\n"
    # the package page: its docstring and where each name of ``import rtmhempc as rm`` lives
    lines = ["rtmhempc", "========", "", ".. automodule:: rtmhempc", "   :no-members:", "",
             "Names exported by the package:", ""]
    for name in rtmhempc.__all__:
        obj = getattr(rtmhempc, name)
        if getattr(obj, "__name__", "").startswith("rtmhempc.") and hasattr(obj, "__path__") is False \
                and type(obj).__name__ == "module":
            lines.append(f"- ``rm.{name}``: :mod:`{obj.__name__}`")
        else:
            lines.append(f"- ``rm.{name}``: :py:obj:`{obj.__module__}.{name}`")
    pages["rtmhempc"] = "\n".join(lines) + "\n"
    for mod, text in pages.items():
        path = os.path.join(out, mod + ".rst")
        # rewrite only on change, so Sphinx does not rebuild unchanged pages
        if not os.path.exists(path) or open(path).read() != text:
            with open(path, "w") as fh:
                fh.write(text)
    for stale in set(os.listdir(out)) - {m + ".rst" for m in pages}:
        os.remove(os.path.join(out, stale))


def setup(app):
    app.connect("builder-inited", _write_api_pages)
