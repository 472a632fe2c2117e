"""The generated tree builds on its own with its Makefile and its CMakeLists (as a user builds it),
and its example closed loop gives the Python controller's inputs."""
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
    subprocess.run(["cmake", "-S", str(out), "-B", str(b), "-DCMAKE_BUILD_TYPE=Release"], check=True,
                   capture_output=True)
    subprocess.run(["cmake", "--build", str(b), "-j2"], check=True, capture_output=True)
    _check_example(p, b / f"{gen.prefix}example", gen)
