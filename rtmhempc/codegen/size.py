"""Static memory of a generated C tree, estimated before compiling it.

:func:`estimate` runs the C preprocessor (``gcc -E``, or ``arm-none-eabi-gcc
-E`` for the Cortex-M4) on every source of a :class:`~rtmhempc.codegen.
GeneratedCode` and sums the objects defined at file scope in the generated
tree: arrays (sizes from the expanded ``#define``\\s), ``static struct``
instances and initialised structs, by the section the toolchain puts them
in: ``const`` objects in ``.rodata`` (flash), initialised objects in
``.data`` (flash image and RAM), the others in ``.bss`` (RAM). Type sizes
follow the target (pointers and ``long`` are 4 bytes on the Cortex-M4,
8 on x86-64); struct padding is not modelled.

Code (``.text``) is not in the arrays: it is a per-target constant for the
hand-written runtime plus the vendored solver, measured on van der Pol,
plus the CasADi model's statements at a measured rate (``CODE_MODEL``).
Checked on van der Pol Ne = Nc = 10 against ``arm-none-eabi-size`` of the
replay firmware (tests/test_codegen_size.py; docs/codegen.md gives the
figures). The stack is not included (``M4Result.stack_bytes`` measures it).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import warnings
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["SizeEstimate", "estimate", "report_sizes", "check_budget", "CODE_MODEL",
           "MemoryBudgetWarning", "dense_arrays", "riccati_workspace", "TARGET_RAM"]


#: RAM of the part a target's defaults are sized for (bytes): the Cortex-M4F with 128 KiB flash
#: and 96 KiB RAM that the examples fit; ``generate(qp_solver=None)`` takes the structured path
#: when the dense tree's estimate (:func:`estimate`, ``.data + .bss``) exceeds it (host: none)
TARGET_RAM = {"cortex-m4": 96 * 1024, "host": None}


class MemoryBudgetWarning(UserWarning):
    """The estimated static memory of a generated controller exceeds a flash/RAM budget."""


#: Size model per (target, precision) for what the arrays do not show: ``text`` (bytes of the
#: runtime + vendored OSQP, and per statement of the CasADi model file) fitted to van der Pol
#: (Ne = Nc = 10) and the cubic example (Ne = 10, Nc = 20), arm-none-eabi-gcc -O2 (Cortex-M4F:
#: the replay firmware's .text + .isr_vector, including the startup code) and gcc -O2 (x86-64:
#: the shared library); ``lib``: bytes the C library, string literals and alignment add to each
#: section (the same two builds). A double build on the M4F carries the soft-float routines.
#: The Cortex-M4F ``fixed`` parts include the dense kernels of the backward condensing (measured
#: on the van der Pol replay firmware: +1 152 B float, +1 856 B double .text).
CODE_MODEL = {
    ("cortex-m4", "float"): dict(fixed=24550, per_model_stmt=21.0,
                                 lib={".rodata": 600, ".data": 2400, ".bss": 300}),
    ("cortex-m4", "double"): dict(fixed=31950, per_model_stmt=36.0,
                                  lib={".rodata": 600, ".data": 2400, ".bss": 300}),
    ("host", "float"): dict(fixed=31100, per_model_stmt=26.0,
                            lib={".rodata": 1800, ".data": 2400, ".bss": 800}),
    ("host", "double"): dict(fixed=33000, per_model_stmt=21.0,
                             lib={".rodata": 1900, ".data": 2400, ".bss": 700}),
}

#: ``.text`` that DAQP's solve path (and runtime/rtm_daqp.c) adds over the OSQP library it
#: replaces (qp_solver="daqp" without the softened QP): measured on the van der Pol replay
#: firmware, Cortex-M4F float (39 536 B .text + .isr_vector = fixed 33 950 B + the model's
#: 266 statements x 21 B); the other builds use the same difference (not fitted separately).
DAQP_TEXT_DELTA = 33950 - 23400
#: ``.text`` the softened QP's DAQP solve path (soft constraints, the Huber and softened
#: routine of runtime/rtm_daqp.c) adds to a DAQP build: van der Pol replay firmware, Cortex-M4F
#: float, 43 632 B with the softened QP against 41 904 B without (commit 78c0856)
DAQP_SOFT_TEXT_DELTA = 43632 - 41904
#: ``.text`` of OSQP's library alone, added back when a DAQP build keeps it for the softened QP
#: (estimated: OSQP's share of the fixed part above)
OSQP_LIBRARY_TEXT = 14000

#: ``.text`` of a structured tree (qp_solver="riccati": no OSQP, no DAQP, rtm_condense.c and
#: rtm_linsys.c compiled out) against the fixed part above: van der Pol float, arm-none-eabi-gcc
#: -O2 -mfpu=fpv4-sp-d16, objects' .text: rtm_riccati.o 15 672 + rtm_step.o 2 787 against
#: rtm_condense.o 5 124 + rtm_linsys.o 2 418 + rtm_step.o 5 628 + OSQP_LIBRARY_TEXT
RICCATI_TEXT_DELTA = 15672 + 2787 - (5124 + 2418 + 5628 + 14000)


def riccati_workspace(gen, real_bytes):
    """``(bytes, formula)``: the static stage workspace of a structured tree (rtm_riccati.c),
    linear in the stage count ``N + 1 = Ne + Nc + 1``, from its ``RTM_RC_*`` sizes."""
    cfg = (Path(gen.out_dir) / f"{gen.prefix}config.h").read_text()
    d = {k: int(v) for k, v in re.findall(r"#define RTM_(\w+) (-?\d+)\s", cfg)}
    n1, nx, nu, ny, ne = d["NE"] + d["NC"] + 1, d["NX"], d["NU"], d["NY"], d["NE"]
    xm, qm, sb = d["RC_NXM"], d["RC_NQM"], d["RC_SBUF"]
    nw, grm = xm + qm, max(nx, nu, 1)
    nnz = d["RC_NNZ"]                               # [B A]'s nonzeros per stage (bound)
    per_stage = xm * xm + xm * (xm + 1) // 2 + 2 * xm * qm + 2 * qm * qm + 10 * xm + 7 * qm \
        + nnz                                       # Q packed, P full
    # + the factorisation's scratch (one stage's H, (P [B A])' and P [B A]) and the Gram
    # matrices of the weights' square roots (6 of max(nx, nu)^2)
    reals = n1 * per_stage + sb * (5 + 16) + (ne + 1) * ny * (nx + 1) + xm * xm + 2 * nx + nu \
        + 1 + nw * nw + 2 * nw * xm + 6 * grm * grm
    ints = 5 * n1 + sb + 7
    idx = n1 * (2 * (nw + 1) + (1 if xm < 256 else 2) * nnz)    # [B A] by columns
    nbytes = reals * real_bytes + 4 * ints + 8 * sb + (ne + 1) * ny + idx
    formula = (f"stage workspace {nbytes:,} B = {real_bytes} B x [(N+1) (3/2 nxm^2 + 2 nxm nqm + "
               f"2 nqm^2 + 10 nxm + 7 nqm + nnz) + 21 sides + ...] + (N+1) (nnz + ...) B of "
               f"[B A]'s indices with N+1 = {n1}, nxm = {xm}, nqm = {qm}, nnz = {nnz}, "
               f"sides = {sb}")
    return nbytes, formula


_BASE = {"char": 1, "signed char": 1, "unsigned char": 1, "_Bool": 1, "short": 2, "int": 4,
         "float": 4, "double": 8, "long long": 8, "void": 1}


@dataclass
class SizeEstimate:
    """Estimated static bytes of one generated controller.

    Attributes
    ----------
    target, precision : str
    nz, m : int
        QP variables and constraint rows.
    sections : dict
        Estimated bytes of ``.text``, ``.rodata``, ``.data``, ``.bss``.
    by_file : dict
        ``{file: {section: bytes}}`` of the data sections (relative paths).
    note : str
        How ``.text`` was estimated.
    dense : dict
        The dense arrays that dominate the RAM of a large controller, ``{name: (formula,
        entries)}`` (:func:`dense_arrays`; empty for a tree of sub-controllers).
    """

    target: str
    precision: str
    nz: int
    m: int
    sections: dict
    by_file: dict = field(default_factory=dict)
    note: str = ""
    dense: dict = field(default_factory=dict)

    @property
    def flash_bytes(self):
        """``.text + .rodata + .data`` (the initialised data's image lives in flash)."""
        s = self.sections
        return s[".text"] + s[".rodata"] + s[".data"]

    @property
    def ram_bytes(self):
        """``.data + .bss`` (the stack comes on top)."""
        return self.sections[".data"] + self.sections[".bss"]

    def over_budget(self, flash=None, ram=None):
        """Messages for each budget (bytes) the estimate exceeds; empty when it fits."""
        msgs = []
        check_budget("flash", flash)
        check_budget("ram", ram)
        for name, have, lim in (("flash", self.flash_bytes, flash), ("RAM", self.ram_bytes, ram)):
            if lim is None:
                continue
            if have > lim:
                msgs.append(f"estimated {name} {have:,} B exceeds the budget {int(lim):,} B by "
                            f"{have - int(lim):,} B (nz={self.nz}, m={self.m}, {self.target}, "
                            f"{self.precision}): the controller will not fit")
        return msgs

    def table(self):
        """Human-readable summary (what ``generate`` prints)."""
        s = self.sections
        lines = [f"sizes ({self.target}, {self.precision}): nz={self.nz}, m={self.m}; estimated "
                 f"static bytes: .text {s['.text']:,} (code, estimated), .rodata {s['.rodata']:,}, "
                 f".data {s['.data']:,}, .bss {s['.bss']:,}",
                 f"  flash {self.flash_bytes:,} B (.text+.rodata+.data), RAM {self.ram_bytes:,} B "
                 f"(.data+.bss, stack not included)"]
        big = sorted(((sum(v.values()), f) for f, v in self.by_file.items()), reverse=True)[:3]
        if big:
            lines.append("  largest: " + ", ".join(f"{f} {n:,} B" for n, f in big))
        if self.dense:
            lines.append("  dense arrays (entries of real): " + "; ".join(
                f"{k} {f} = {n:,}" for k, (f, n) in self.dense.items()))
        if self.note:
            lines.append(f"  estimated: {self.note}")
        return "\n".join(lines)

    def to_dict(self):
        return dict(target=self.target, precision=self.precision, nz=self.nz, m=self.m,
                    sections=dict(self.sections), flash_bytes=self.flash_bytes,
                    ram_bytes=self.ram_bytes, note=self.note,
                    dense={k: dict(formula=f, entries=n) for k, (f, n) in self.dense.items()})


# --- a small reader of preprocessed C declarations ------------------------------------------

_STR = re.compile(r'"(?:\\.|[^"\\])*"|\'(?:\\.|[^\'\\])*\'')
_MARK = re.compile(r'^# (\d+) "([^"]*)"[^\n]*$', re.M)
_TOK = re.compile(r"[{}();]")
_QUAL = {"static", "const", "volatile", "extern", "register", "inline", "__inline", "__inline__",
         "restrict", "__restrict", "__extension__", "signed", "auto", "struct", "union", "enum"}


def _top_level(text):
    """Split preprocessed C into (statement, body or None, file) at brace depth 0."""
    out, start, depth, paren, body0 = [], 0, 0, 0, None
    files = [(m.start(), m.group(2)) for m in _MARK.finditer(text)]
    text = _MARK.sub(lambda m: " " * len(m.group(0)), text)
    fi, cur = 0, ""
    for m in _TOK.finditer(text):
        c, i = m.group(0), m.start()
        if c == "(":
            paren += 1
        elif c == ")":
            paren -= 1
        elif c == "{":
            if depth == 0:
                body0 = i
            depth += 1
        elif c == "}":
            depth -= 1
            if depth == 0:
                head = text[start:body0]
                # a function definition ends at its closing brace
                if paren == 0 and head.rstrip().endswith(")") and "=" not in head:
                    first = start + len(head) - len(head.lstrip())
                    while fi < len(files) and files[fi][0] <= first:
                        cur = files[fi][1]; fi += 1
                    out.append((head, None, cur, True))
                    start, body0 = i + 1, None
        elif c == ";" and depth == 0 and paren == 0:
            stmt = text[start:i]
            first = start + len(stmt) - len(stmt.lstrip())
            while fi < len(files) and files[fi][0] <= first:
                cur = files[fi][1]; fi += 1
            if body0 is not None and body0 > start:
                out.append((text[start:body0], text[body0 + 1:text.rfind("}", body0, i)], cur,
                            False, text[text.rfind("}", body0, i) + 1:i]))
            else:
                out.append((stmt, None, cur, False))
            start, body0 = i + 1, None
    return out


def _eval(expr):
    expr = re.sub(r"\b(\d+)[uUlL]+\b", r"\1", expr.strip())
    if not re.fullmatch(r"[\d\s+\-*/()%]*", expr) or not expr:
        raise ValueError(expr)
    return int(eval(expr.replace("/", "//"), {"__builtins__": {}}))  # digits and operators only


class _Types:
    def __init__(self, ptr, long_):
        self.ptr, self.size = ptr, dict(_BASE, long=long_)
        self.size["unsigned long"] = long_

    def of(self, words):
        w = [t for t in words if t not in _QUAL]
        if not w:
            return 4
        key = " ".join(w)
        key = key.replace("unsigned ", "").replace(" int", "") if key not in self.size else key
        if key in self.size:
            return self.size[key]
        for t in reversed(w):
            if t in self.size:
                return self.size[t]
        return 4

    def body(self, body):
        """Bytes of a struct body (members' sizes added up, no padding)."""
        n = 0
        for item in _top_level(body + ";"):
            if item[3]:
                continue
            if len(item) == 5:                      # nested struct
                n += self.body(item[1]) * max(1, len(_split(item[4])))
                continue
            n += sum(c for _, c, _ in self._decls(item[0]))
        return n

    def _decls(self, stmt):
        """[(name, bytes, pointer_is_const)] of the declarators of one declaration."""
        parts = _split(stmt.split("=")[0])
        if not parts:
            return []
        first = parts[0]
        fp = re.match(r"(.*?)\(\s*\*\s*(?:const\s*)?([A-Za-z_]\w*)\s*\)", first, re.S)
        if fp:                                       # function pointer
            return [(fp.group(2), self.ptr, False)]
        m = re.match(r"(.*?)((?:\*|\s|\bconst\b)*\b[A-Za-z_]\w*\s*(?:\[[^\]]*\]\s*)*)$",
                     first, re.S)
        if not m or not m.group(1).strip():
            return []
        base = self.of(m.group(1).replace("*", " * ").split())
        res = []
        for d in [m.group(2)] + parts[1:]:
            dims = re.findall(r"\[([^\]]*)\]", d)
            d = re.sub(r"\[[^\]]*\]", "", d)             # a '*' in an array size is no pointer
            ptr = "*" in d or "*" in m.group(1)
            nm = re.search(r"[A-Za-z_]\w*", re.sub(r"\bconst\b", "", d))
            count = 1
            for e in dims:
                try:
                    count *= _eval(e) if e.strip() else 0
                except ValueError:
                    count *= 0
            res.append((nm.group(0) if nm else "", (self.ptr if ptr else base) * count,
                        bool(re.search(r"\*\s*const", d))))
        return res


def _split(s):
    parts, depth, cur = [], 0, []
    for ch in s:
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur)); cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p for p in parts if p.strip()]


def _unit_sizes(text, types, root):
    """{file: {section: bytes}} of the objects defined in files under ``root``."""
    text = "\n".join(ln if ln.startswith("# ") else _STR.sub('""', ln) for ln in text.split("\n"))
    sizes, ours = {}, {}
    for item in _top_level(text):
        head, body, fname, is_func = item[:4]
        if fname not in ours:                   # "<built-in>", "<command-line>" are not files
            ours[fname] = bool(fname) and not fname.startswith("<") and \
                Path(fname).resolve().is_relative_to(root)
        mine = ours[fname]
        words = head.split()
        if is_func:
            continue
        if words and words[0] == "typedef":
            if body is not None:
                n = types.body(body) if words[1:2] != ["enum"] else 4
                for nm in _split(item[4]):
                    nm = nm.strip()
                    types.size[nm] = types.ptr if "*" in nm else n
            else:
                decl = types._decls(" ".join(words[1:]))
                for nm, n, _ in decl:
                    types.size[nm] = n
            continue
        if not mine or not words or "extern" in words:
            continue
        if body is not None and "=" not in head:      # static struct {...} S; / struct defs
            if item[4].strip():
                n = types.body(body) * len(_split(item[4]))
                sizes.setdefault(fname, {}).setdefault(".bss", 0)
                sizes[fname][".bss"] += n
            continue
        if "(" in head.split("=")[0] and not re.search(r"\(\s*\*", head.split("=")[0]):
            continue                                  # a function prototype
        init = "=" in head or body is not None
        const_base = "const" in head.split("=")[0].split("*")[0].split()
        for nm, n, pconst in types._decls(head):
            if n == 0 and init and body is not None:   # x[] = {...}: count the initialisers
                n = types.ptr * len(_split(body))
            sec = ".rodata" if (const_base and "*" not in head.split("=")[0]) or pconst else \
                (".data" if init and not _zero(body) else ".bss")   # all-zero data goes to .bss
            sizes.setdefault(fname, {}).setdefault(sec, 0)
            sizes[fname][sec] += n
    return sizes


_ZERO = re.compile(r"[-+]?(?:0+\.?0*|\.0+)(?:[eE][-+]?\d+)?[fFlL]?")


def _zero(body):
    """Whether an initialiser is all zeros (the compiler then places the object in .bss)."""
    if body is None:
        return False
    body = re.sub(r"\(\s*[A-Za-z_]\w*\s*\)", " ", body)          # casts: (OSQPFloat)0.0
    return all(not t or _ZERO.fullmatch(t) for t in re.split(r"[\s,{}]+", body))


_DEFINE = re.compile(r"^#define (RTM_\w+) (-?\d+)\b", re.M)


def dense_arrays(gen):
    """The dense arrays of a generated tree with their sizing formulas, from its config header.

    Returns ``{name: (formula, entries)}``: the state map's kept rows ``(Ne + Nc + 1) nk nz``
    (``nk`` of the ``nx`` components of a node: the boxed ones, all with a V box or the worst
    case), which also hold DAQP's ``M = A R^-1`` (``mg (nz + nt)``) during a solve when the
    generator shares them; the Hessian's buffer; DAQP's general rows ``A~`` and its working-set
    factor ``L``, ``(w + 1)(w + 2) / 2`` with ``w = nz + nt + ns`` (``ns`` soft constraints of
    the softened QP). Empty when the header is not there (a tree of sub-controllers).
    """
    cfg = Path(gen.out_dir) / f"{gen.prefix}config.h"
    if not cfg.is_file():
        return {}
    d = {k[4:]: int(v) for k, v in _DEFINE.findall(cfg.read_text())}
    if d.get("QP_RICCATI"):             # no condensed QP: the stage workspace (riccati_workspace)
        return {}
    ne, nc, nz, nk = d["NE"], d["NC"], d["NZ"], d.get("NK", d["NX"])
    out = {"state map": (f"(Ne+Nc+1)*nk*nz = {ne + nc + 1}*{nk}*{nz}", d["MSTORE"])}
    if d["MSTORE"] > (ne + nc + 1) * nk * nz:
        out["state map"] = (out["state map"][0] + " (DAQP's M mg*(nz+nt) is larger)", d["MSTORE"])
    out["H"] = (f"nz^2 = {nz}^2" if d["HBUF"] == nz * nz else
                "packed factor + DAQP's vectors", d["HBUF"])
    if d.get("QP_DAQP"):
        mg, nt, ns = d["DAQP_MG"], d["NT"], d["NSOFTC"]
        n, w = nz + nt, nz + nt + ns
        out["DAQP A~"] = (f"mg*(nz+nt) = {mg}*{n}", mg * n)
        if not d.get("DAQP_M_SHARED"):
            out["DAQP M"] = (f"mg*(nz+nt) = {mg}*{n}", mg * n)
        out["DAQP L"] = (f"(w+1)(w+2)/2, w = nz+nt+ns = {w}", (w + 1) * (w + 2) // 2)
    return out


def estimate(gen, target=None, cc=None):
    """Estimate the static memory of generated code ``gen`` before compiling it.

    Parameters
    ----------
    gen : GeneratedCode
    target : {"host", "cortex-m4"}, optional
        Type sizes and code model (default: the target ``gen`` was generated for).
    cc : str, optional
        Preprocessor driver (default ``arm-none-eabi-gcc`` for the Cortex-M4 when on PATH,
        else ``gcc``/``cc``).

    Returns
    -------
    SizeEstimate

    Raises
    ------
    RuntimeError
        No C preprocessor on PATH.
    """
    target = target or gen.target
    if (target, gen.precision) not in CODE_MODEL:
        raise ValueError(f"target must be 'host' or 'cortex-m4', got {target!r}")
    if gen.parts:                        # the independent scheme: its two sub-controllers
        return _combined(gen, [estimate(part, target, cc) for part in gen.parts])
    if cc is None:
        cands = (["arm-none-eabi-gcc"] if target == "cortex-m4" else []) + ["gcc", "cc"]
        cc = next((c for c in cands if shutil.which(c)), None)
        if cc is None:
            raise RuntimeError("size estimate needs a C preprocessor (gcc) on PATH")
    m4 = target == "cortex-m4"
    inc = [f"-I{Path(d).resolve()}" for d in gen.include_dirs]
    root = Path(gen.out_dir).resolve()
    srcs = list(gen.project_sources) + list(gen.model_sources) + list(gen.workspace_sources) \
        + list(gen.osqp_library_sources)
    groups = {}                                 # one preprocessor run per distinct -include set
    for src in srcs:
        fl = gen.flags_for(src)
        extra = tuple(x for k, x in enumerate(fl) if x == "-include" or
                      (k and fl[k - 1] == "-include"))
        groups.setdefault(extra, []).append(str(Path(src).resolve()))
    files = {}
    types = _Types(ptr=4 if m4 else 8, long_=4 if m4 else 8)
    for extra, group in groups.items():
        p = subprocess.run([cc, "-E", "-std=c99", *inc, *extra, *group], capture_output=True,
                           text=True)
        if p.returncode != 0:
            raise RuntimeError(f"{cc} -E failed:\n{p.stderr[-1500:]}")
        for f, secs in _unit_sizes(p.stdout, types, root).items():
            d = files.setdefault(str(Path(f).resolve().relative_to(root)), {})
            for k, v in secs.items():
                d[k] = d.get(k, 0) + v
    model_stmts = sum(Path(m).read_text().count(";") for m in gen.model_sources)
    sec = {k: sum(v.get(k, 0) for v in files.values()) for k in (".rodata", ".data", ".bss")}
    cm = CODE_MODEL[(target, gen.precision)]
    for k, v in cm["lib"].items():
        sec[k] += v
    fixed = cm["fixed"]
    qp_solver = gen.qp_solver
    if qp_solver == "daqp":
        fixed += DAQP_TEXT_DELTA + (DAQP_SOFT_TEXT_DELTA if gen.soften else 0)
    elif qp_solver == "riccati":
        fixed += RICCATI_TEXT_DELTA
    sec[".text"] = int(fixed + cm["per_model_stmt"] * model_stmts)
    sec = {k: sec[k] for k in (".text", ".rodata", ".data", ".bss")}
    note = (f".text = {fixed} B (runtime + {qp_solver.upper()}) + {cm['per_model_stmt']:g} B x "
            f"{model_stmts} model statements; C library allowance {cm['lib']} (CODE_MODEL); "
            f"RAM = .data + .bss: the bytes of every static object the preprocessed sources "
            f"declare, plus the allowance")
    if qp_solver == "riccati":
        note += "; " + riccati_workspace(gen, types.size["double" if gen.precision == "double"
                                                         else "float"])[1]
    return SizeEstimate(target, gen.precision, int(gen.dims["nz"]), int(gen.dims["m"]), sec,
                        files, note, dense_arrays(gen))


def _combined(gen, parts):
    """The estimate of a tree made of sub-controllers: the sum of theirs (each has its own
    runtime, model and solver code), the C library allowance once; the wrapper's few bytes
    are not counted."""
    root = Path(gen.out_dir).resolve()
    sec = {k: sum(e.sections[k] for e in parts) for k in parts[0].sections}
    for k, v in CODE_MODEL[(parts[0].target, gen.precision)]["lib"].items():
        sec[k] -= (len(parts) - 1) * v          # one C library in the image, not one per part
    files = {}
    for part, est in zip(gen.parts, parts):
        sub = Path(part.out_dir).resolve().relative_to(root)
        files.update({str(sub / f): v for f, v in est.by_file.items()})
    note = "sum of the sub-controllers' estimates: " + "; ".join(e.note for e in parts)
    return SizeEstimate(parts[0].target, gen.precision, int(gen.dims["nz"]), int(gen.dims["m"]),
                        sec, files, note)


def check_budget(name, value):
    """ValueError unless ``value`` is None or a positive number of bytes."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                              or not value > 0):
        raise ValueError(f"{name} must be a positive number of bytes, got {value!r}")


def report_sizes(gen, target=None, flash=None, ram=None, verbose=True):
    """Estimate, print (``verbose``) and warn (:class:`MemoryBudgetWarning`) over budgets.

    Returns the :class:`SizeEstimate`, or None (with a warning when budgets were given) when
    no C preprocessor is available.
    """
    try:
        est = estimate(gen, target)
    except RuntimeError as exc:
        if flash is not None or ram is not None:
            warnings.warn(f"flash/RAM budgets not checked: {exc}", MemoryBudgetWarning,
                          stacklevel=3)
        return None
    if verbose:
        print(est.table())
    for msg in est.over_budget(flash, ram):
        warnings.warn(msg, MemoryBudgetWarning, stacklevel=3)
    return est
