"""Print the package's structure figures: module sizes, long functions, attribute probes, C text
kept in Python strings and where fault names are written as literals.

Run from the repository root: ``python tools/arch_figures.py [--top N]``. Every figure is read
from the source with ``ast``; nothing of the package is imported.
"""
import argparse
import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "rtmhempc"
#: a line of a string constant that looks like C (a preprocessor line, a statement, a brace, a
#: block comment, a declaration)
C_LINE = re.compile(r"^\s*(#\s*(define|include|if|ifdef|ifndef|endif|else|elif|pragma|error)\b"
                    r"|/\*|\*/|\* |[{}]\s*$|(typedef|static|const|extern|enum|struct)\s+\w"
                    r"|.*\S.*[;{}]\s*(/\*.*\*/)?\s*$)")
#: a regular expression, not C
REGEX = re.compile(r"\\[wsdb]|\[\^")


def modules():
    """``{path relative to the root: parsed tree}`` of every module of the package."""
    return {p.relative_to(ROOT).as_posix(): ast.parse(p.read_text(), str(p))
            for p in sorted(PKG.rglob("*.py"))}


def functions(trees):
    """``(lines, module, qualified name)`` of every function, longest first."""
    out = []

    def visit(node, mod, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    out.append((child.end_lineno - child.lineno + 1, mod, name))
                visit(child, mod, name + ".")
    for mod, tree in trees.items():
        visit(tree, mod, "")
    return sorted(out, reverse=True)


def probes(trees, skip=("rtmhempc/cli.py",)):
    """``{module: number of getattr/hasattr calls}`` outside ``skip``."""
    out = {}
    for mod, tree in trees.items():
        if mod in skip:
            continue
        n = sum(isinstance(c, ast.Call) and isinstance(c.func, ast.Name)
                and c.func.id in ("getattr", "hasattr") for c in ast.walk(tree))
        if n:
            out[mod] = n
    return out


def _docstrings(tree):
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def c_lines(trees, under="rtmhempc/codegen/"):
    """``{module: C-looking lines in its string constants}`` (docstrings left out)."""
    out = {}
    for mod, tree in trees.items():
        if not mod.startswith(under):
            continue
        doc = _docstrings(tree)
        doc |= {id(v) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr) for v in node.values}
        n = 0
        for node in ast.walk(tree):
            if isinstance(node, ast.JoinedStr):
                text = "".join(v.value if isinstance(v, ast.Constant) else "@" for v in node.values)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in doc:
                text = node.value
            else:
                continue
            n += sum(bool(C_LINE.match(line)) and not REGEX.search(line) and len(line.strip()) > 2
                     for line in text.splitlines())
        if n:
            out[mod] = n
    return out


def fault_literals(trees):
    """``{fault name: modules holding it as a whole string literal}``, the names read from the
    fault table of ``rtmhempc/contract.py`` (or the generated C's fault list if it is absent)."""
    names = set()
    contract = trees.get("rtmhempc/contract.py")
    if contract is not None:
        for node in ast.walk(contract):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id == "Fault" and node.args and isinstance(node.args[0], ast.Constant)):
                names.add(node.args[0].value)
    else:
        names = {"measurement_nonfinite", "qp_infeasible", "qp_failed", "qp_max_iter_reached",
                 "qp_nonfinite", "softened", "nominal_nonfinite", "qp_inaccurate",
                 "worst_case_nonconcave", "arrival_nonfinite", "reanchored", "relinearised"}
    out = {n: set() for n in names}
    for mod, tree in trees.items():
        doc = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in out and id(node) not in doc:
                out[node.value].add(mod)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=10, help="how many modules and functions to list")
    a = ap.parse_args()
    trees = modules()
    sizes = sorted(((len((ROOT / m).read_text().splitlines()), m) for m in trees), reverse=True)
    print("largest modules (lines):")
    for n, m in sizes[:a.top]:
        print(f"  {n:5d}  {m}")
    print("longest functions (lines):")
    for n, m, f in functions(trees)[:a.top]:
        print(f"  {n:5d}  {m}:{f}")
    pr = probes(trees)
    print(f"getattr/hasattr calls outside cli.py: {sum(pr.values())}  "
          + ", ".join(f"{m.split('/', 1)[1]} {n}" for m, n in sorted(pr.items(), key=lambda t: -t[1])))
    cl = c_lines(trees)
    print(f"C-looking lines in rtmhempc/codegen string constants: {sum(cl.values())}  "
          + ", ".join(f"{m.split('/', 1)[1]} {n}" for m, n in sorted(cl.items(), key=lambda t: -t[1])))
    fl = fault_literals(trees)
    worst = max(len(v) for v in fl.values())
    print(f"fault names: {len(fl)}; most modules holding one name as a literal: {worst}")
    for n, mods in sorted(fl.items()):
        print(f"  {n}: {len(mods)}  {' '.join(sorted(m.split('/', 1)[1] for m in mods))}")


if __name__ == "__main__":
    main()
