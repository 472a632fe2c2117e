"""The generated tree builds on its own with its Makefile and its CMakeLists (as a user builds it),
for the host (its example closed loop gives the Python controller's inputs) and for the Cortex-M4F
(``make TARGET=cortex-m4``, CMake with ``cmake/cortex-m4.cmake``: a hard-float static library with
no soft-double call)."""
import shutil
import subprocess

import numpy as np
import pytest

import rtmhempc as rm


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
