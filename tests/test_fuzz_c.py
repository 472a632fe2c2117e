"""C robustness (issue #7): libFuzzer + ASan/UBSan on step(), valgrind memcheck on a closed loop.

Must run in CI: missing clang (with libFuzzer) or valgrind is a failure with a
clear message, not a skip. ``RTM_FUZZ_SECONDS`` sets the fuzzing time (30 s);
``RTM_FUZZ_RUNS`` instead runs that many executions (the documented long run,
docs/reliability.md), ``RTM_FUZZ_NE``/``RTM_FUZZ_NC``/``RTM_FUZZ_STEPS`` the horizons
and the steps per input (4, 5, 12), ``RTM_FUZZ_MAX_ITER`` OSQP's cap on both workspaces (300).
"""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import CODEGEN_DIR
from rtmhempc.codegen.binding import compile_objects

HARNESS = CODEGEN_DIR / "fuzz" / "fuzz_step.c"   # shipped with the package
FUZZ_SECONDS = int(os.environ.get("RTM_FUZZ_SECONDS", "30"))
FUZZ_RUNS = int(os.environ.get("RTM_FUZZ_RUNS", "0"))
FUZZ_NE, FUZZ_NC = int(os.environ.get("RTM_FUZZ_NE", "4")), int(os.environ.get("RTM_FUZZ_NC", "5"))
FUZZ_STEPS = int(os.environ.get("RTM_FUZZ_STEPS", "12"))
FUZZ_MAX_ITER = int(os.environ.get("RTM_FUZZ_MAX_ITER", "300"))


def need(tool):
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is required for the C robustness tests (apt-get install {tool}"
                    + (" libclang-rt-14-dev" if tool == "clang" else "") + ")")
    return path


def bound_defines(p):
    d = []
    for name, b in (("U", p.u_bounds), ("DU", p.du_bounds)):
        if b is not None:
            d += [f"-D{name}LO={float(b.lower[0])!r}", f"-D{name}HI={float(b.upper[0])!r}"]
    return d


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    # a V box: outliers make the hard QP infeasible and exercise the softened QP
    p = rm.examples.van_der_pol_problem(Ne=FUZZ_NE, Nc=FUZZ_NC, v_bounds=(-0.5, 0.5))
    out = tmp_path_factory.mktemp("fz")
    # a low iteration cap (hard and softened) keeps the sanitised fuzz target fast and
    # exercises the fallback
    gen = rm.codegen.generate(p, out / "gen", precision="double", prefix="fz_",
                              solver_options=dict(max_iter=FUZZ_MAX_ITER),
                              soft_solver_options=dict(max_iter=FUZZ_MAX_ITER), qp_solver="osqp")
    assert gen.soften
    return p, gen, out


def _objects(gen, build, cc, extra):
    return [str(o) for o in compile_objects(gen, build, cc=cc, opt="-O1", extra=extra)]


def test_libfuzzer_step(generated):
    p, gen, out = generated
    clang = need("clang")
    san = "-fsanitize=address,undefined"
    base = ["-g", "-fno-omit-frame-pointer", san]
    # coverage feedback on the project's C, the model and the workspace; OSQP's library gets the
    # sanitizers only (its comparison tracing in QDLDL made a step ~20x slower)
    objs = [str(o) for o in compile_objects(gen, out / "fuzz", cc=clang, opt="-O1",
                                            extra=base + ["-fsanitize=fuzzer-no-link"],
                                            with_osqp_library=False)]
    lib = set(map(str, gen.osqp_library_sources))
    objs += [str(o) for o, s in zip(compile_objects(gen, out / "fuzz_lib", cc=clang, opt="-O1",
                                                    extra=base),
                                    gen.project_sources + gen.model_sources
                                    + gen.workspace_sources + gen.osqp_library_sources)
             if str(s) in lib]
    exe = out / "fuzz_step"
    inc = [f"-I{d}" for d in gen.include_dirs]
    r = subprocess.run([clang, "-g", "-O1", "-fsanitize=fuzzer,address,undefined",
                        "-fno-sanitize-recover=undefined", f"-DFUZZ_MAX_STEPS={FUZZ_STEPS}", "-DFUZZ_CHECK_XHAT", *bound_defines(p), *inc,
                        str(HARNESS), *objs, "-lm", "-o", str(exe)], capture_output=True, text=True)
    if r.returncode:
        pytest.fail(f"clang -fsanitize=fuzzer build failed (is libclang-rt installed?):\n{r.stderr}")
    corpus = out / "corpus"
    corpus.mkdir()
    (corpus / "nan").write_bytes(bytes([0] + [0] * 8) * 20)
    (corpus / "normal").write_bytes(bytes([9, 1, 2, 3, 4, 5, 6, 7, 8]) * 40)
    env = dict(os.environ, UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1",
               ASAN_OPTIONS="detect_leaks=1:abort_on_error=1")
    limit = [f"-runs={FUZZ_RUNS}"] if FUZZ_RUNS else [f"-max_total_time={FUZZ_SECONDS}"]
    r = subprocess.run([str(exe), *limit, "-max_len=2048",
                        "-rss_limit_mb=2048", f"-artifact_prefix={out}/", str(corpus)],
                       capture_output=True, text=True, env=env,
                       timeout=None if FUZZ_RUNS else FUZZ_SECONDS + 120)
    log = r.stderr
    m = re.findall(r"#(\d+)\s+DONE", log) or re.findall(r"#(\d+)", log)
    execs = int(m[-1]) if m else 0
    secs = re.findall(r"Done (\d+) runs in (\d+) second", log)
    print(f"libFuzzer: {execs} executions ({secs[-1][1] + ' s' if secs else f'{FUZZ_SECONDS} s'}), "
          f"Ne={FUZZ_NE} Nc={FUZZ_NC} steps<={FUZZ_STEPS}, exit {r.returncode}")
    assert r.returncode == 0, f"libFuzzer finding (exit {r.returncode}):\n{log[-4000:]}"
    assert execs > 100, f"too few libFuzzer executions:\n{log[-2000:]}"
    if FUZZ_RUNS:
        assert execs >= FUZZ_RUNS, f"stopped after {execs} of {FUZZ_RUNS} executions"


def test_valgrind_closed_loop(generated):
    p, gen, out = generated
    valgrind = need("valgrind")
    gcc = need("gcc")
    objs = _objects(gen, out / "vg", gcc, ["-g"])
    exe = out / "closed_loop"
    inc = [f"-I{d}" for d in gen.include_dirs]
    subprocess.run([gcc, "-g", "-O1", "-std=c99", "-DFUZZ_MAIN_LOOP", *bound_defines(p), *inc,
                    str(HARNESS), *objs, "-lm", "-o", str(exe)], check=True)
    r = subprocess.run([valgrind, "--error-exitcode=1", "--leak-check=full", "--track-origins=yes",
                        str(exe)], capture_output=True, text=True, timeout=600)
    print(r.stdout, r.stderr[-600:])
    assert r.returncode == 0, f"valgrind/closed loop failed (exit {r.returncode}):\n{r.stdout}\n{r.stderr[-4000:]}"
    assert "ERROR SUMMARY: 0 errors" in r.stderr


def test_c_binding_faults(generated):
    """The binding: NaN bursts and outliers give finite in-bound inputs and the fault status."""
    p, gen, out = generated
    c = gen.build(out / "bind")
    model = p.model
    x = np.array([1.5, -1.0])
    u_prev = np.zeros(1)
    nonfinite = 0
    for k in range(120):
        y = np.asarray(model.h(x)).reshape(-1)
        if 15 <= k < 65:
            y = np.full(1, np.nan)
        if k == 80:
            y = np.full(1, 1e308)
        u = c.step(y)
        assert np.all(np.isfinite(u)) and abs(u[0]) <= 5 + 1e-9 and abs(u[0] - u_prev[0]) <= 2 + 1e-9
        nonfinite += "measurement_nonfinite" in c.last.faults
        assert c.last.status in ("ok", "fallback", "softened")
        u_prev = u
        x = np.asarray(model.F(x, u)).reshape(-1)
    assert nonfinite == 50
    assert np.max(np.abs(x)) < 0.05
