"""C literals of generated data: deterministic real constants and constant arrays.
"""
from __future__ import annotations


def _fmt(precision):
    if precision == "double":
        return lambda v: repr_float(v, 17)
    return lambda v: repr_float(v, 9) + "f"



def repr_float(v, digits):
    """Deterministic C literal (``%.17g`` / ``%.9g``) with a decimal point or exponent."""
    s = "%.*g" % (digits, float(v))
    if "inf" in s or "nan" in s:
        raise ValueError(f"non-finite constant {v!r} in generated data")
    if not any(ch in s for ch in ".e"):
        s += ".0"
    return s



def _carray(ctype, name, values, fmt, per_line=8, const=True):
    vals = list(values)
    n = len(vals)
    if n == 0:                 # C99 has no empty arrays: one padding entry
        vals = [0]
    body = []
    for i in range(0, len(vals), per_line):
        body.append("    " + ", ".join(fmt(v) for v in vals[i:i + per_line]) + ",")
    q = "const " if const else ""
    return f"{q}{ctype} {name}[{max(n, 1)}] = {{\n" + "\n".join(body) + "\n};\n"
