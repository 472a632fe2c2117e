"""Prefix every symbol of the OSQP library that ``osqp.OSQP.codegen`` writes into ``osqp/``.

OSQP's generated library (``osqp/src/*.c``) defines ~140 external functions and
tables with plain names (``update_x``, ``scale_data``, ``osqp_solve``, ...):
they clash with a user's code and keep two controllers of different precision
out of one binary. As :mod:`rtmhempc.codegen.vendor_daqp` does for DAQP, a
generated header ``osqp/<prefix>osqp_names.h`` renames each of them to
``<prefix>osqp__<name>``. It is included at the end of ``osqp/osqp_configure.h``,
which every OSQP header includes first, so every translation unit that sees
OSQP (OSQP's sources, the workspaces, the runtime) is renamed alike without
extra compiler flags.
"""
from __future__ import annotations

import re
from pathlib import Path

from .contract_c import c_lines
from .templates import render

__all__ = ["osqp_symbols", "prefix_osqp"]

_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_DIRECTIVE = re.compile(r"^[ \t]*#[^\n]*", re.M)
# a function definition at file scope: the name before "(...)" followed by "{"
_FUNC = re.compile(r"^(?!static\b|typedef\b|extern\b|return\b|else\b|if\b)[A-Za-z_][\w \t*]*?"
                   r"\b([A-Za-z_]\w*)\s*\([^;{}]*\)\s*\{", re.M)
# an initialised variable or table at file scope (e.g. OSQP_ERROR_MESSAGE[])
_VAR = re.compile(r"^(?!static\b|typedef\b|extern\b)(?:const\s+)?[A-Za-z_]\w*[\s*]+(?:const\s+)?"
                  r"\**\s*([A-Za-z_]\w*)\s*(?:\[[^\]]*\])*\s*=", re.M)


def osqp_symbols(src_dir):
    """External names defined in ``src_dir/*.c`` (a superset of what a build defines: the
    definitions that the embedded mode's ``#if`` blocks leave out are renamed too, harmlessly)."""
    names = set()
    for f in sorted(Path(src_dir).glob("*.c")):
        text = _DIRECTIVE.sub("", _COMMENT.sub("", f.read_text()))
        names.update(m.group(1) for m in _FUNC.finditer(text))
        names.update(m.group(1) for m in _VAR.finditer(text))
    return sorted(names)


def prefix_osqp(osqp_dir, prefix):
    """Write ``<prefix>osqp_names.h`` into ``osqp_dir`` and include it from its
    ``osqp_configure.h``; returns the renamed names."""
    osqp_dir = Path(osqp_dir)
    names = osqp_symbols(osqp_dir / "src")
    if not names:
        raise RuntimeError(f"no OSQP definitions found in {osqp_dir / 'src'}")
    header = f"{prefix}osqp_names.h"
    guard = f"{prefix.upper()}OSQP_NAMES_H"
    renames = "\n".join(c_lines([(n, f"{prefix}osqp__{n}") for n in names], ""))
    (osqp_dir / header).write_text(render("osqp_names.h.in", prefix=prefix, guard=guard,
                                          renames=renames))
    cfg = osqp_dir / "osqp_configure.h"
    text = cfg.read_text()
    end = text.rindex("#endif")
    cfg.write_text(text[:end] + f'#include "{header}"\n\n' + text[end:])
    return names
