"""The text of generated files that is not data: C, Make, CMake and README templates.

The templates live in the hand-written tree's ``templates/`` (the repository's
``codegen/templates``, ``rtmhempc/csrc/templates`` in an installed package). A template is
plain text with ``@@{name}`` placeholders (``@@@@`` is a literal ``@@``) filled by
:func:`render`; every placeholder must be given and nothing else may be.
"""
import string
from functools import lru_cache
from pathlib import Path

__all__ = ["CODEGEN_DIR", "TEMPLATE_DIR", "render"]


def _codegen_dir():
    """The hand-written C tree: ``rtmhempc/csrc`` in an installed package (pyproject maps the
    repository's ``codegen/`` there), ``<repository>/codegen`` in a source checkout."""
    here = Path(__file__).resolve().parents[1]          # the rtmhempc package
    for cand in (here / "csrc", here.parent / "codegen"):
        if (cand / "runtime" / "rtm_internal.h").is_file():
            return cand
    raise FileNotFoundError(f"C runtime not found in {here / 'csrc'} (installed package) nor in "
                            f"{here.parent / 'codegen'} (source checkout): broken installation")


#: hand-written C shipped with the package: ``runtime/``, ``targets/``, ``fuzz/``, ``templates/``
CODEGEN_DIR = _codegen_dir()
TEMPLATE_DIR = CODEGEN_DIR / "templates"


class _Template(string.Template):
    delimiter = "@@"         # C, Make and CMake use ``$`` (and Make ``$@``); ``@@`` is free


@lru_cache(maxsize=None)
def _template(name):
    return _Template((TEMPLATE_DIR / name).read_text())


def render(name, **values):
    """The template ``name`` (a path under ``templates/``) with its placeholders filled.

    Raises
    ------
    KeyError
        A placeholder of the template has no value.
    ValueError
        A value names no placeholder of the template (a stale argument).
    """
    t = _template(name)
    used = {m.group("named") or m.group("braced") for m in t.pattern.finditer(t.template)} - {None}
    extra = sorted(set(values) - used)
    if extra:
        raise ValueError(f"template {name}: no placeholder for {extra}")
    return t.substitute({k: str(v) for k, v in values.items()})
