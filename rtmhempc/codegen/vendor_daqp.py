"""DAQP's C sources for the generated controller (``generate(qp_solver="daqp")``).

The sources are not part of this repository: they come from the PyPI sdist of
``daqp`` (pinned version and SHA-256), downloaded once with pip into a cache
directory (``~/.cache/rtmhempc``), or from a local copy named by the
``RTMHEMPC_DAQP_SOURCE`` environment variable or ``generate(daqp_source=...)``
(an sdist ``.tar.gz``, its extracted folder, or its ``csrc`` folder).

Only the translation units of the dense QP solve are copied (``daqp.c``,
``auxiliary.c``, ``factorization.c`` and ``utils.c``, which forms the LDP),
with the headers they include and DAQP's LICENSE. ``utils.c`` calls into the
equality elimination and the mixed-integer presolve, which the generated
controller never uses (``eq_reduction`` off, no binary constraints): the
runtime's ``rtm_daqp_shim.c`` gives those entry points the behaviour DAQP has
for a workspace without them. Every external DAQP name is renamed to
``<prefix>daqp__<name>`` by a generated header that is force-included into
each DAQP translation unit and the runtime's DAQP glue, so controllers with
different prefixes and precisions link into one binary; the same header maps
``malloc``/``calloc`` to a null pointer and ``free`` to nothing (the only
allocating code of these files, hierarchical QPs, is never reached and then
fails cleanly).
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

from .contract_c import c_lines
from .templates import render

__all__ = ["DAQP_VERSION", "DAQP_SHA256", "DAQP_SOURCES", "DAQP_HEADERS", "ENV_VAR",
           "DaqpSourceError", "daqp_csrc", "vendor_daqp", "daqp_symbols"]

DAQP_VERSION = "0.11.0"
DAQP_SHA256 = "2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920"
ENV_VAR = "RTMHEMPC_DAQP_SOURCE"
#: translation units of the solve path (checked with nm: nothing else is referenced)
DAQP_SOURCES = ("daqp.c", "auxiliary.c", "factorization.c", "utils.c")
DAQP_HEADERS = ("types.h", "constants.h", "daqp.h", "auxiliary.h", "factorization.h",
                "utils.h", "eq_elim.h", "presolve.h")
#: DAQP entry points defined by the runtime's shim (not by a vendored file)
SHIM_SYMBOLS = ("daqp_eq_wanted", "daqp_eq_update", "daqp_eq_deactivate", "daqp_eq_restore",
                "daqp_presolve")


class DaqpSourceError(RuntimeError):
    """DAQP's C sources could not be found or fetched."""


def _cache_dir():
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rtmhempc"


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()


def _csrc_of(path):
    """The csrc folder of a local sdist, extracted sdist or csrc folder (None if not one)."""
    p = Path(path).expanduser()
    for c in (p, p / "csrc"):
        if (c / "src" / "daqp.c").is_file() and (c / "include" / "types.h").is_file():
            return c
    return None


def _extract(sdist, dest):
    """Extract ``csrc/`` and ``LICENSE`` of an sdist into ``dest``; returns the csrc path."""
    with tarfile.open(sdist, "r:gz") as tar:
        members = [m for m in tar.getmembers()
                   if ("/csrc/" in m.name or m.name.endswith("/LICENSE")) and
                   (m.isfile() or m.isdir()) and ".." not in Path(m.name).parts]
        if not any(m.name.endswith("/csrc/src/daqp.c") for m in members):
            raise DaqpSourceError(f"{sdist} is not a daqp sdist (no csrc/src/daqp.c)")
        tar.extractall(dest, members=members)
    return _csrc_of(next(Path(dest).iterdir()))


def _from_sdist(sdist, verify):
    sdist = Path(sdist)
    if verify and _sha256(sdist) != DAQP_SHA256:
        raise DaqpSourceError(f"{sdist}: SHA-256 {_sha256(sdist)} is not that of "
                              f"daqp=={DAQP_VERSION} ({DAQP_SHA256})")
    dest = _cache_dir() / f"daqp-{_sha256(sdist)[:16]}"
    c = _csrc_of(dest / f"daqp-{DAQP_VERSION}") if dest.exists() else None
    if c is None:
        if dest.exists():
            shutil.rmtree(dest)
        dest.mkdir(parents=True)
        c = _extract(sdist, dest)
    return c


def daqp_csrc(source=None):
    """Path of DAQP's ``csrc`` folder (downloading the pinned sdist when needed).

    Parameters
    ----------
    source : str or Path, optional
        A local sdist (``.tar.gz``, its hash is checked), an extracted sdist or
        a ``csrc`` folder. Default: ``$RTMHEMPC_DAQP_SOURCE``, else the cached
        or freshly downloaded ``daqp==0.11.0`` sdist.
    """
    source = source if source is not None else os.environ.get(ENV_VAR)
    if source is not None:
        p = Path(source).expanduser()
        if p.is_file():
            return _from_sdist(p, verify=True)
        c = _csrc_of(p)
        if c is None:
            raise DaqpSourceError(f"daqp_source / ${ENV_VAR} = {str(p)!r} is neither a daqp sdist "
                                  "nor a folder holding csrc/src/daqp.c")
        return c
    sdist_dir = _cache_dir() / "sdist"
    sdist = sdist_dir / f"daqp-{DAQP_VERSION}.tar.gz"
    if not sdist.is_file():
        sdist_dir.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:",
               f"daqp=={DAQP_VERSION}", "-d", str(sdist_dir)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0 or not sdist.is_file():
            raise DaqpSourceError(
                f"could not download the daqp=={DAQP_VERSION} sdist ({' '.join(cmd)}):\n"
                f"{(p.stdout + p.stderr)[-1500:]}\nOffline: point ${ENV_VAR} or "
                f"generate(daqp_source=...) at a local copy of daqp-{DAQP_VERSION}.tar.gz "
                "(sha256 " + DAQP_SHA256 + ") or of its csrc folder.")
    return _from_sdist(sdist, verify=True)


_PROTO = re.compile(r"^[A-Za-z_][\w \t\*]*?\b([A-Za-z_]\w*)\s*\([^;{]*\)\s*;", re.M)


def daqp_symbols(csrc):
    """External function names declared in the vendored headers (plus the shim's)."""
    names = set(SHIM_SYMBOLS)
    for h in DAQP_HEADERS:
        text = (Path(csrc) / "include" / h).read_text()
        text = re.sub(r"/\*.*?\*/|//[^\n]*", "", text, flags=re.S)
        for m in _PROTO.finditer(text):
            line = m.group(0)
            if line.lstrip().startswith(("return", "typedef", "#")) or "static" in line:
                continue
            names.add(m.group(1))
    return sorted(names)


def vendor_daqp(out_dir, prefix, precision, source=None):
    """Copy DAQP's solve path into ``out_dir`` (``src/``, ``include/``, LICENSE) and write
    the renaming header ``<prefix>daqp_names.h`` (which also selects ``DAQP_SINGLE_PRECISION``
    for ``precision="float"``); returns the list of renamed symbols."""
    csrc = daqp_csrc(source)
    out = Path(out_dir)
    if out.exists():
        shutil.rmtree(out)
    (out / "src").mkdir(parents=True)
    (out / "include").mkdir()
    for f in DAQP_SOURCES:
        shutil.copyfile(csrc / "src" / f, out / "src" / f)
    for f in DAQP_HEADERS:
        shutil.copyfile(csrc / "include" / f, out / "include" / f)
    lic = csrc.parent / "LICENSE"
    if not lic.is_file():
        raise DaqpSourceError(f"no LICENSE next to {csrc}: DAQP's licence must ship with it")
    shutil.copyfile(lic, out / "LICENSE")
    names = daqp_symbols(csrc)
    guard = f"{prefix.upper()}DAQP_NAMES_H"
    flt = precision == "float"
    # float: sqrt etc. as their float versions (no soft-double calls on a Cortex-M4F)
    text = render("daqp_names.h.in", version=DAQP_VERSION, prefix=prefix, guard=guard,
                  precision="#define DAQP_SINGLE_PRECISION" if flt else "/* double precision */",
                  float_math='#include "float_math.h"' if flt else "",
                  renames="\n".join(c_lines([(n, f"{prefix}daqp__{n}") for n in names], "")))
    (out / f"{prefix}daqp_names.h").write_text(text)
    return names
