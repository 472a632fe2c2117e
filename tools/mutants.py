"""Hand-written mutants of the generator, the C runtime and the core Python modules.

Each mutant is one textual change (``old`` -> ``new``, ``old`` found exactly once) to a file of
the repository. It is applied to a temporary copy of the tree (the working tree is never
changed), and the tests named for it run against that copy (``PYTHONPATH`` and the working
directory point at the copy, so the generator copies the mutated C runtime too). A mutant is
*killed* when one of those tests fails, *survived* when they pass; an error (the mutated C does
not compile, a fixture or the collection raised, a timeout) is reported as such, not as a kill.

    python3 tools/mutants.py                 # every mutant, a killed/survived report
    python3 tools/mutants.py --list          # the mutants and their tests
    python3 tools/mutants.py NAME [NAME ...] # some of them
    python3 tools/mutants.py --json out/mutants.json

The exit code is 0 only when every mutant run was killed. ``tests/test_mutants.py`` runs the
same set under pytest (marked ``mutants``).
"""
import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: directories of the tree that are not copied (outputs, caches, version control)
_SKIP = {".git", "out", "build", "__pycache__", ".pytest_cache", ".hypothesis", "mutants",
         "html", ".mypy_cache"}


@dataclasses.dataclass(frozen=True)
class Mutant:
    """One textual change and the tests that must fail on it."""
    name: str
    path: str           # file relative to the repository root
    old: str            # exact text, found exactly once in the file
    new: str
    tests: tuple        # pytest node ids (relative to the root) that must kill it
    what: str = ""


MUTANTS = (
    Mutant("double-data-7-digits", "rtmhempc/codegen/ctext.py",
           "        return lambda v: repr_float(v, 17)\n",
           "        return lambda v: repr_float(v, 7)\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "double builds carry float-ish constants (7 significant digits)"),
    Mutant("py-gradient-sign", "rtmhempc/condense.py",
           "            g[:ce] -= wt * (Jv.T @ rv)\n",
           "            g[:ce] += wt * (Jv.T @ rv)\n",
           ("tests/test_condense.py::test_condensed_equals_sparse",),
           "condense.py: the output residuals' gradient with the wrong sign"),
    Mutant("c-gradient-sign", "codegen/runtime/rtm_condense.c",
           "        for (int c = 0; c < nv; ++c) g[cn + c] -= "
           "B ? rtm_dot(B + c * NX, s, NX) : s[c];\n",
           "        for (int c = 0; c < nv; ++c) g[cn + c] += "
           "B ? rtm_dot(B + c * NX, s, NX) : s[c];\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "rtm_condense.c: the stage blocks' gradient (backward condensing) with the wrong sign"),
    Mutant("c-gradient-sign-block", "codegen/runtime/rtm_condense.c",
           "        g[off + a] -= wt * ga;\n",
           "        g[off + a] += wt * ga;\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "rtm_condense.c: the block residuals' (arrival, noise, inputs) gradient sign"),
    Mutant("c-shift-off-by-one", "codegen/runtime/rtm_step.c",
           "        const int src = j + 1 < NC ? j + 1 : NC - 1;\n",
           "        const int src = j < NC ? j : NC - 1;\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "rtm_step.c: the input nominal not shifted by one sample"),
    Mutant("c-prior-shift-off-by-one", "codegen/runtime/rtm_step.c",
           "        for (int i = 0; i < NX; ++i) S.prior[i] = S.Xs[NX + i];\n",
           "        for (int i = 0; i < NX; ++i) S.prior[i] = S.Xs[i];\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "rtm_step.c: the next prior is the window's first node, not its second"),
    Mutant("py-shift-off-by-one", "rtmhempc/controllers.py",
           "            self.ubar = np.vstack([u[1:], u[-1:]])\n",
           "            self.ubar = np.vstack([u[:-1], u[-1:]])\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "controllers.py: the input nominal not shifted by one sample"),
    Mutant("c-dropped-bound-row", "codegen/runtime/rtm_condense.c",
           "            u = up + (node == 0 ? u_prev[c] : 0);\n",
           "",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[daqp]",),
           "rtm_condense.c: the input-rate rows' upper bound dropped"),
    Mutant("py-dropped-bound-row", "rtmhempc/condense.py",
           "            lo[b.start:b.start + n] = (self.xlo - off).reshape(-1)\n",
           "",
           ("tests/test_condense.py::test_condensed_equals_sparse",),
           "condense.py: the lower bounds of the estimation window's state rows dropped"),
    Mutant("c-arrival-update-skipped", "codegen/runtime/rtm_step.c",
           "        S.faults |= RTM(arrival_update)(S.Xs, ne ? S.U : u, S.Uo, S.prior, S.Y, S.mask);\n",
           "",
           ("tests/test_codegen_modes.py::test_double_matches_python_1e6[ekf-tri-daqp]",),
           "rtm_step.c: the arrival weight never updated (ekf/adaptive)"),
    Mutant("py-arrival-update-skipped", "rtmhempc/controllers.py",
           "        if self.problem.arrival == \"fixed\":\n            return\n"
           "        from .arrival import update\n",
           "        return\n        from .arrival import update\n",
           ("tests/test_arrival.py::test_ltv_and_nlp_reach_the_same_arrival_weight",),
           "controllers.py: the arrival weight never updated"),
    Mutant("c-cap-fault-bit-cleared", "codegen/runtime/rtm_step.c",
           "    case RTM_QP_MAX_ITER: return RTM_FAULT_QP_MAX_ITER;\n",
           "    case RTM_QP_MAX_ITER: return 0;\n",
           ("tests/test_faults_c.py::test_c_iteration_cap_fallback_equals_python[daqp-cap0]",),
           "rtm_step.c: a capped solve reports no qp_max_iter_reached"),
    Mutant("c-measurement-mask-ignored", "codegen/runtime/rtm_condense.c",
           "                    if (qp->mask[n * NY + c]) "
           "v += RTM(d_LRe)[i * NY + c] * qp->C[(n * NY + c) * NX + k];\n",
           "                    v += RTM(d_LRe)[i * NY + c] * qp->C[(n * NY + c) * NX + k];\n",
           ("tests/test_codegen.py::test_double_vdp_matches_python_1e6[daqp]",),
           "rtm_condense.c: a missing measurement's output row kept (as if y = h(x))"),
    Mutant("c-no-input-projection", "codegen/runtime/rtm_step.c",
           "        /* project onto U and dU: the QP meets them only to its tolerance */\n"
           "#if RTM_NC > 0\n        clip_input(&S.z[IU0], S.u_last, u);\n",
           "        /* project onto U and dU: the QP meets them only to its tolerance */\n"
           "#if RTM_NC > 0\n        for (int i = 0; i < NU; ++i) u[i] = S.z[IU0 + i];\n",
           ("tests/test_codegen.py::test_double_three_state_matches_python_1e6[osqp]",),
           "rtm_step.c: the QP's input applied without its projection onto U and dU"),
    Mutant("py-reference-bounds-unchecked", "rtmhempc/reference.py",
           "            _inside(\"u_ref\", u, p.u_bounds)\n",
           "",
           ("tests/test_tracking.py::test_bad_reference_refused_state_unchanged",),
           "reference.py: an input reference outside U accepted"),
    Mutant("py-reference-nan-weighted", "rtmhempc/reference.py",
           "        return np.isfinite(self.x)\n",
           "        return np.ones(self.x.shape, bool)\n",
           ("tests/test_tracking.py::test_nan_reference_is_an_unweighted_state",),
           "reference.py: a NaN (unweighted) entry of x_ref weighted, towards 0"),
)


def copy_tree(dest):
    """Copy the repository (without outputs, caches, .git) to ``dest``."""
    shutil.copytree(ROOT, dest, ignore=lambda d, names: [n for n in names if n in _SKIP
                                                         or n.endswith((".so", ".o", ".pyc"))])
    return Path(dest)


def apply(mutant, tree):
    """Apply ``mutant`` to the copy ``tree``; ValueError when its text is not found once."""
    f = Path(tree) / mutant.path
    text = f.read_text()
    if text.count(mutant.old) != 1:
        raise ValueError(f"mutant {mutant.name}: its text occurs {text.count(mutant.old)} times "
                         f"in {mutant.path} (the source changed: update tools/mutants.py)")
    f.write_text(text.replace(mutant.old, mutant.new))


def run_tests(tree, tests, timeout=900):
    """pytest ``tests`` inside ``tree`` with the package imported from it: (exit code, tail)."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
           "-p", "no:randomly", *tests]
    try:
        p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, "timeout"
    return p.returncode, "\n".join((p.stdout + p.stderr).strip().splitlines()[-3:])


def run_mutant(mutant, workdir=None):
    """Apply ``mutant`` to a fresh copy of the tree and run its tests; a result dict."""
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix=f"mut_{mutant.name}_", dir=workdir) as d:
        tree = copy_tree(Path(d) / "tree")
        apply(mutant, tree)
        rc, tail = run_tests(tree, mutant.tests)
    # killed: a test failed on the mutant's behaviour; an error (e.g. the C no longer
    # compiles, a fixture raised) is not a kill: the mutant must stay a valid program
    summary = tail.splitlines()[-1] if tail else ""
    verdict = "survived" if rc == 0 else \
        "killed" if rc == 1 and " failed" in summary and " error" not in summary else "error"
    return dict(name=mutant.name, path=mutant.path, what=mutant.what, tests=list(mutant.tests),
                verdict=verdict, exit_code=rc, seconds=round(time.time() - t0, 1), tail=tail)


def report(results):
    """A text table of the results."""
    lines = [f"{'mutant':32s} {'verdict':9s} {'s':>6s}  file / what"]
    for r in results:
        lines.append(f"{r['name']:32s} {r['verdict']:9s} {r['seconds']:6.1f}  {r['path']}: {r['what']}")
    n = sum(r["verdict"] == "killed" for r in results)
    lines.append(f"{n} of {len(results)} mutants killed")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="mutants to run (default: all)")
    ap.add_argument("--list", action="store_true", help="list the mutants and their tests")
    ap.add_argument("--json", default=None, help="write the results to this file")
    a = ap.parse_args(argv)
    known = {m.name: m for m in MUTANTS}
    unknown = [n for n in a.names if n not in known]
    if unknown:
        ap.error(f"unknown mutants {unknown}; known: {sorted(known)}")
    chosen = [known[n] for n in a.names] or list(MUTANTS)
    if a.list:
        for m in chosen:
            print(f"{m.name:32s} {m.path}: {m.what}\n{'':32s} killed by {' '.join(m.tests)}")
        return 0
    results = []
    for m in chosen:
        results.append(run_mutant(m))
        r = results[-1]
        print(f"{r['name']:32s} {r['verdict']:9s} {r['seconds']:6.1f} s", flush=True)
        if r["verdict"] != "killed":
            print("    " + r["tail"].replace("\n", "\n    "), flush=True)
    print(report(results))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0 if all(r["verdict"] == "killed" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
