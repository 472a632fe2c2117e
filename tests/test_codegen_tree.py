"""The generated tree builds on its own with its Makefile and its CMakeLists (as a user builds it),
for the host (its example closed loop gives the Python controller's inputs) and for the Cortex-M4F
(``make TARGET=cortex-m4``, CMake with ``cmake/cortex-m4.cmake``: a hard-float static library with
no soft-double call)."""
import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import target as ct


def _python_inputs(p, steps, gen):
    """The example's loop in Python (the generated code's solver and settings): plant = the
    model, no noise, x0 = e1, prior 0."""
    c = rm.SimultaneousController(p, np.zeros(p.model.nx), solver=gen.qp_solver,
                                  solver_options=gen.solver_options)
    x = np.zeros(p.model.nx); x[0] = 1.0
    us = []
    for _ in range(steps):
        u = c.step(np.asarray(p.model.h(x)).ravel())
        us.append(u)
        x = np.asarray(p.model.F(x, u)).ravel()
    return np.array(us)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8)
    out = tmp_path_factory.mktemp("tree")
    gen = rm.codegen.generate(p, out, precision="double", target="host")
    return p, gen, out


def _check_example(p, exe, gen):
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    assert len(lines) == 100
    u_c = np.array([[float(v) for v in ln.split()[-1 - p.model.nx - p.model.nu + 1:][:p.model.nu]]
                    for ln in lines])
    np.testing.assert_allclose(u_c, _python_inputs(p, 100, gen), atol=1e-6)


def test_makefile_builds_and_example_matches_python(tree):
    p, gen, out = tree
    subprocess.run(["make", "-s", "-j2", "BUILD=mk"], cwd=out, check=True, capture_output=True)
    assert (out / "mk" / f"lib{gen.prefix}ctrl.a").exists() and (out / "mk" / f"lib{gen.prefix}ctrl.so").exists()
    _check_example(p, out / "mk" / "example", gen)


def test_cmake_builds_the_same(tree):
    p, gen, out = tree
    assert shutil.which("cmake"), "cmake is required (CI installs it)"
    b = out / "cm"
    subprocess.run(["cmake", "-S", str(out), "-B", str(b)], check=True, capture_output=True)
    assert "CMAKE_BUILD_TYPE:STRING=Release" in (b / "CMakeCache.txt").read_text()   # the default
    log = subprocess.run(["cmake", "--build", str(b), "-j2", "-v"], check=True, capture_output=True,
                         text=True).stdout
    assert " -O3 " in log
    _check_example(p, b / f"{gen.prefix}example", gen)


# -- Cortex-M4F ---------------------------------------------------------------

def _require_arm():
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-readelf"):
        assert shutil.which(tool), f"{tool} is required (CI installs gcc-arm-none-eabi)"


def _soft_double(lib):
    """Soft-double helpers (``__aeabi_d*``: dadd, dmul, f2d, ...) referenced or defined in ``lib``."""
    nm = subprocess.run(["arm-none-eabi-nm", str(lib)], check=True, capture_output=True,
                        text=True).stdout
    return sorted({ln.split()[-1] for ln in nm.splitlines() if "__aeabi_d" in ln or "__aeabi_f2d" in ln})


def _check_m4_library(lib, prefix):
    """An archive of hard-float Cortex-M objects exporting the controller's API."""
    assert lib.exists()
    attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(lib)], check=True,
                           capture_output=True, text=True).stdout
    assert "Tag_CPU_name: \"7E-M\"" in attrs or "Tag_CPU_name: \"Cortex-M4\"" in attrs, attrs[:400]
    assert "Tag_ABI_VFP_args: VFP registers" in attrs
    syms = subprocess.run(["arm-none-eabi-nm", "-g", "--defined-only", str(lib)], check=True,
                          capture_output=True, text=True).stdout.split()
    assert f"{prefix}step" in syms and f"{prefix}init" in syms
    assert "main" not in syms       # the host example is not part of the firmware library


@pytest.fixture(scope="module")
def m4_tree(tmp_path_factory):
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8)
    out = tmp_path_factory.mktemp("m4tree")
    gen = rm.codegen.generate(p, out, precision="float", target="cortex-m4", verbose=False)
    return gen, out


def test_make_target_cortex_m4_float_has_no_soft_double(m4_tree):
    _require_arm()
    gen, out = m4_tree
    subprocess.run(["make", "-s", "-j2", "TARGET=cortex-m4"], cwd=out, check=True,
                   capture_output=True)
    lib = out / "build-cortex-m4" / f"lib{gen.prefix}ctrl.a"
    _check_m4_library(lib, gen.prefix)
    assert _soft_double(lib) == []
    assert not (out / "build-cortex-m4" / "example").exists()


def test_make_target_cortex_m4_double_uses_soft_double(tmp_path):
    """The check above can fail: a double controller on the M4F (single-precision FPU) calls the
    soft-double helpers."""
    _require_arm()
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=4, Nc=4)
    gen = rm.codegen.generate(p, tmp_path, precision="double", target="cortex-m4", verbose=False)
    subprocess.run(["make", "-s", "-j2", "TARGET=cortex-m4"], cwd=tmp_path, check=True,
                   capture_output=True)
    soft = _soft_double(tmp_path / "build-cortex-m4" / f"lib{gen.prefix}ctrl.a")
    assert "__aeabi_dadd" in soft and "__aeabi_dmul" in soft


def test_cmake_toolchain_cortex_m4(m4_tree):
    _require_arm()
    assert shutil.which("cmake"), "cmake is required (CI installs it)"
    gen, out = m4_tree
    b = out / "cm-m4"
    subprocess.run(["cmake", "-S", str(out), "-B", str(b),
                    "-DCMAKE_TOOLCHAIN_FILE=cmake/cortex-m4.cmake"], cwd=out, check=True,
                   capture_output=True)
    cache = (b / "CMakeCache.txt").read_text()
    assert "arm-none-eabi-gcc" in cache and "CMAKE_BUILD_TYPE:STRING=Release" in cache
    subprocess.run(["cmake", "--build", str(b), "-j2"], check=True, capture_output=True)
    lib = b / f"lib{gen.prefix}ctrl.a"
    _check_m4_library(lib, gen.prefix)
    assert _soft_double(lib) == []


def test_readme_says_how_to_integrate(m4_tree):
    gen, out = m4_tree
    text = (out / "README.md").read_text()
    for needle in ("make TARGET=cortex-m4", "-DCMAKE_TOOLCHAIN_FILE=cmake/cortex-m4.cmake",
                   "-mfloat-abi=hard", "-include runtime/float_math.h",
                   f"-include daqp/{gen.prefix}daqp_names.h", "`daqp/include`", "`runtime`",
                   f"`{gen.prefix}controller.h`", f"`{gen.prefix}data.c`", f"`{gen.prefix}model.c`"):
        assert needle in text, needle
    # every C file the Makefile compiles into the library is named
    for src in gen.project_sources:
        assert f"`{src.relative_to(out)}`" in text, src


# -- several controllers and the user's code in one Cortex-M4F firmware (QEMU) -----------------

PLANT = Path(__file__).resolve().parent / "data" / "my_plant.py"

USER_C = """/* the user's own code: a function named like one of OSQP's (OSQP's is plantd_osqp__update_x) */
int update_x(int k);
int update_x(int k) { return 3 * k + 1; }
"""


def _renamed(header, prefix, lib):
    """The original names a generated names header renames to ``<prefix><lib>__<name>``."""
    pat = re.compile(rf"#define (\w+) {re.escape(prefix)}{lib}__(\w+)")
    return {m.group(1) for m in map(pat.match, header.read_text().splitlines())
            if m and m.group(1) == m.group(2)}


def test_m4_firmware_float_vdp_double_plant_and_user_update_x(tmp_path):
    """One Cortex-M4F firmware (QEMU mps2-an386) with a float van der Pol controller (DAQP), a
    double controller of the 3-state 2-input plant of tests/data (OSQP, with its softened
    workspace, so OSQP's library with its own ``update_x`` is in) and the user's ``update_x``: both controllers give the Python
    controller's inputs (float tolerance / 1e-8; measured 5.0e-5 / 6.5e-10, OSQP), the user's
    ``update_x`` is the one that runs, and no unprefixed DAQP/OSQP global is in the image."""
    _require_arm()
    assert shutil.which("qemu-system-arm"), "qemu-system-arm is required (CI installs it)"
    spec = importlib.util.spec_from_file_location("my_plant", PLANT)
    plant = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plant)
    pv = rm.examples.van_der_pol_problem(Ne=10, Nc=10)
    pp, x0, xp = plant.make()
    gv = rm.codegen.generate(pv, tmp_path / "vdpf", precision="float", prefix="vdpf_",
                             target="cortex-m4", verbose=False)
    gp = rm.codegen.generate(pp, tmp_path / "plantd", precision="double", prefix="plantd_",
                             target="cortex-m4", soften=True, qp_solver="osqp", verbose=False)
    assert gp.osqp_library_sources and gv.daqp_sources and not gv.osqp_library_sources
    rv = ct.record_closed_loop(pv, [1.5, -1.0], [0.0, 0.0], 60, solver_options=gv.solver_options,
                               solver=gv.qp_solver)
    rp = ct.record_closed_loop(pp, x0, xp, 40, solver_options=gp.solver_options,
                               solver=gp.qp_solver)
    assert rv.ok and rp.ok
    user = tmp_path / "user.c"
    user.write_text(USER_C)
    res = ct.build_cortex_m4_firmware([gv, gp], tmp_path / "fw", [rv, rp], user_sources=[user],
                                      user_hook="update_x")
    ct.run_cortex_m4(res)
    cv, cp = res.controllers
    assert (cv.prefix, cp.prefix) == ("vdpf_", "plantd_")
    assert cv.u.shape == (60, 1) and cp.u.shape == (40, 2)
    assert not cv.status.any() and not cp.status.any()          # every step solved its hard QP
    assert np.max(np.abs(cv.u - rv.u)) <= 2e-3
    assert np.max(np.abs(cp.u - rp.u)) <= 1e-8
    np.testing.assert_array_equal(res.hook, 3 * np.arange(60) + 1)   # the user's update_x ran
    assert 0 < res.stack_bytes < 16384

    nm = subprocess.run(["arm-none-eabi-nm", "--defined-only", str(res.elf)], check=True,
                        capture_output=True, text=True).stdout
    defined = {}
    for ln in nm.splitlines():
        f = ln.split()
        if len(f) == 3 and f[1].isupper():                     # global symbols
            defined.setdefault(f[2], []).append(f[1])
    originals = set()
    originals |= _renamed(gv.out_dir / "daqp" / "vdpf_daqp_names.h", "vdpf_", "daqp")
    originals |= _renamed(gp.out_dir / "osqp" / "plantd_osqp_names.h", "plantd_", "osqp")
    assert {"update_x", "update_y", "check_termination", "daqp_activate_constraints"} <= originals
    clash = sorted(s for s in originals if s in defined and s != "update_x")
    assert clash == [], clash                                  # no unprefixed solver global
    assert defined["update_x"] == ["T"]                        # once: the user's
    assert "plantd_osqp__update_x" in defined and "vdpf_daqp__daqp_activate_constraints" in defined
    solver = [s for s in defined if re.search("daqp|osqp|qdldl", s, re.I)]
    assert solver and all(s.startswith(("vdpf_", "plantd_")) for s in solver), \
        [s for s in solver if not s.startswith(("vdpf_", "plantd_"))]
    # every global a tree's object defines carries its prefix
    for g in (gv, gp):
        objs = sorted((tmp_path / "fw" / g.prefix / "obj").glob("*.o"))
        assert len(objs) >= len(g.project_sources + g.model_sources + g.workspace_sources), objs
        for o in objs:
            out = subprocess.run(["arm-none-eabi-nm", "-g", "--defined-only", str(o)], check=True,
                                 capture_output=True, text=True).stdout
            names = [ln.split()[-1] for ln in out.splitlines() if ln.strip()]
            assert all(n.startswith(g.prefix) for n in names), (o.name, names)
