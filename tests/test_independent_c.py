"""The independent scheme in the generated C (issue 14 item 3): ``generate(..., scheme=
"independent")`` is :class:`rtmhempc.IndependentController` (the MHE QP, then the MPC QP from its
estimate) behind the simultaneous controller's public header. Double C = Python to 1e-11 in u
and 1e-8 in x_hat over 200 closed-loop steps (van der Pol; the 3-state, 2-input plant of
tests/data; each tolerance a small multiple of the difference measured, written next to it),
float within 1e-3 and regulating, arrival="ekf", Ne = 0, the worst case in the MPC, the Cortex-M4F
under QEMU."""
import importlib.util
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import rtmhempc as rm
from rtmhempc.codegen import target as ct

STEPS = 200


def _my_plant():
    spec = importlib.util.spec_from_file_location("my_plant", Path(__file__).parent / "data" / "my_plant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.make()                      # (problem, x0, x_prior): 3 states, 2 inputs


def _vdp():
    return rm.examples.van_der_pol_problem(Ne=10, Nc=10), np.array([1.0, 0.5]), np.zeros(2)


def _closed_loop(p, c, py, x0, steps=STEPS, plant_from="python"):
    """C and Python controllers on one plant (driven by the Python inputs, or the C ones);
    returns the per-step |du|, |dx_hat| and the final state."""
    x = np.array(x0, float)
    du, dx, st = [], [], []
    for _ in range(steps):
        y = np.asarray(p.model.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        du.append(np.abs(up - uc).max())
        dx.append(np.abs(py.x_hat - c.x_hat).max())
        st.append((py.last.status, c.last.status))
        x = np.asarray(p.model.F(x, up if plant_from == "python" else uc)).ravel()
    return np.array(du), np.array(dx), st, x


def _build(p, tmp, precision, prefix, x_prior, **kw):
    g = rm.codegen.generate(p, tmp / prefix, precision=precision, prefix=prefix, scheme="independent",
                            verbose=False, **kw)
    return g, g.build(build_dir=tmp / prefix / "build", x_prior=x_prior)


@pytest.fixture(scope="module")
def vdp_double(tmp_path_factory):
    p, x0, xp = _vdp()
    return (p, x0, xp) + _build(p, tmp_path_factory.mktemp("ind"), "double", "indvd_", xp)


@pytest.mark.parametrize("plant", ["vdp", "my_plant"])
def test_double_equals_python_independent(tmp_path, plant, vdp_double):
    """200 closed-loop steps: |u_C - u_Py| <= 1e-11 and |x_hat_C - x_hat_Py| <= 1e-8 at every step
    (measured: vdp 2.2e-13 / 3.6e-10, the MHE at k = 0 conditioned ~1e7; my_plant 4.3e-13 /
    9.3e-14), same statuses, iterations summed over the
    two QPs, costs (Psi_E of the MHE, Psi_C of the MPC), plan and arrival prior equal."""
    if plant == "vdp":
        p, x0, xp, g, c = vdp_double
        c.reset(xp)
    else:
        p, x0, xp = _my_plant()
        g, c = _build(p, tmp_path, "double", "indmy_", xp, soften=False)
    assert isinstance(g, rm.codegen.IndependentCode) and g.scheme == "independent"
    py = rm.IndependentController(p, xp)
    x = np.array(x0, float)
    for k in range(STEPS):
        y = np.asarray(p.model.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        np.testing.assert_allclose(uc, up, atol=1e-11, rtol=0, err_msg=f"u, step {k}")
        np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-8, rtol=0, err_msg=f"x_hat, step {k}")
        assert c.last.status == py.last.status == "ok"
        assert c.last.qp_status == py.last.qp_status == "solved"
        assert c.last.sqp_iterations == py.last.sqp_iterations == 2
        assert c.last.iterations == py.last.iterations, k
        np.testing.assert_allclose(c.plan, py.plan, atol=1e-7, rtol=0)    # measured 7.9e-9
        np.testing.assert_allclose([c.last.cost_estimation, c.last.cost_control],
                                   [py.last.cost_estimation, py.last.cost_control], rtol=1e-6, atol=1e-9)
        x = np.asarray(p.model.F(x, up)).ravel()
    # the prior (~1e-16 at the end): measured relative 2.5e-14
    np.testing.assert_allclose(c._read("prior", p.model.nx), py.window.prior, rtol=1e-12, atol=0)
    assert np.abs(x).max() < 1e-3          # regulated to the origin


@pytest.mark.parametrize("plant", ["vdp", "my_plant"])
def test_float_within_5e2_and_regulating(tmp_path, plant):
    """Float C on the plant it drives: u within 1e-3 of the double Python at every step (measured
    1.1e-4 both), x_hat within 5e-2 for vdp from step 1 (at k = 0 the MHE sees one measurement
    for two states, P0^-1 = 1e-5 I against Re = 150, a condition ~1e7 beyond float's 6e-8: x_hat
    differs by 8.3e-2 there and by 6.5e-3 at k = 1), 5e-4 for my_plant (measured 2.3e-5), and
    the plant regulated."""
    p, x0, xp = _vdp() if plant == "vdp" else _my_plant()
    g, c = _build(p, tmp_path, "float", f"inf{plant[:2]}_", xp, soften=False)
    du, dx, st, x = _closed_loop(p, c, rm.IndependentController(p, xp), x0, plant_from="c")
    assert du.max() < 1e-3, du.max()
    assert dx[1:].max() < (5e-2 if plant == "vdp" else 5e-4), dx.max()
    assert all(s == ("ok", "ok") for s in st)
    assert np.abs(x).max() < 1e-3


def test_no_backward_window_equals_python(tmp_path):
    """Ne = 0: the MHE has one node and its next prior is x_{k+1|k} = F(x_hat, u_k)
    (<prefix>mhe_predict, with the EKF arrival step at (x_hat, u_k)): C = Python to 1e-9 in u
    and 1e-8 in x_hat (measured 6.4e-11, 3.6e-10)."""
    p = rm.examples.van_der_pol_problem(Ne=0, Nc=10).replace(arrival="ekf")
    g, c = _build(p, tmp_path, "double", "ind0_", np.zeros(2), soften=False)
    du, dx, st, x = _closed_loop(p, c, rm.IndependentController(p, np.zeros(2)), [1.0, 0.5], steps=100)
    assert du.max() < 1e-9 and dx.max() < 1e-8, (du.max(), dx.max())


def test_faults_softened_and_restart(vdp_double):
    """A missing measurement is a fault of the MHE; y = 9 puts x_hat on the state box, where the
    MPC's hard QP is infeasible and its softened QP is solved, as in Python (status "softened",
    the same violation; faults: the union of both QPs' bits, "qp_infeasible" and "softened" for
    Python's "mpc_infeasible", "mpc_softened"); u_applied enters the MHE's window; init()
    restarts bit for bit."""
    p, x0, xp, g, c = vdp_double
    c.reset(np.zeros(2))
    py = rm.IndependentController(p, np.zeros(2))
    ys = [[0.3], [np.nan], [0.2], [9.0], [0.1], [0.0], [0.05], [0.02]]
    applied = [None] * 6 + [[0.4], [-0.3]]            # the actuator did not follow
    first, status, faults = [], [], []
    for y, ua in zip(ys, applied):
        up, uc = py.step(y, u_applied=ua), c.step(y, u_applied=ua)
        # measured 4.4e-7 in u (the softened MPC step), 5.9e-9 in x_hat, 8.8e-8 in violation
        np.testing.assert_allclose(uc, up, atol=1e-6, rtol=0)
        np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-7, rtol=0)
        assert c.last.status == py.last.status and c.last.qp_status == py.last.qp_status
        assert ("measurement_nonfinite" in c.last.faults) == (not np.isfinite(y[0]))
        np.testing.assert_allclose(c.last.violation, py.last.violation, rtol=1e-6)
        first.append(uc)
        status.append(c.last.status)
        faults.append(c.last.faults)
    assert status[3] == "softened", status
    assert {"qp_infeasible", "softened"} <= set(faults[3]), faults[3]
    c.reset()
    again = [c.step(y, u_applied=ua) for y, ua in zip(ys, applied)]
    np.testing.assert_array_equal(np.array(again), np.array(first))


def test_arrival_ekf_and_worst_case_equal_python(tmp_path):
    """arrival="ekf" (the MHE's arrival weight in RAM, rtm_arrival.c) with the closed-form worst
    case (no W box: the MPC maximises the future disturbances, worstcase.make_condenser gives the
    MHE none): C = Python to 1e-11 in u, 1e-8 in x_hat, 1e-10 in worst_case_w over 200 steps
    (measured 6.2e-13, 3.6e-10, 6.6e-12); the C's arrival weight is the Python window's P^-1 to
    1e-13 (measured 6.1e-16, relative)."""
    p, x0, xp = _vdp()
    p = rm.codegen.modes.with_modes(p, arrival="ekf", disturbance="worst_case")
    g, c = _build(p, tmp_path, "double", "indw_", xp, soften=False)
    py = rm.IndependentController(p, xp)
    x, wmax = np.array(x0), 0.0
    for k in range(STEPS):
        y = np.asarray(p.model.h(x)).ravel()
        up, uc = py.step(y), c.step(y)
        np.testing.assert_allclose(uc, up, atol=1e-11, rtol=0, err_msg=f"u, step {k}")
        np.testing.assert_allclose(c.x_hat, py.x_hat, atol=1e-8, rtol=0)
        np.testing.assert_allclose(c.worst_case_w, py.worst_case_w, atol=1e-10, rtol=0)
        wmax = max(wmax, np.abs(py.worst_case_w).max())
        x = np.asarray(p.model.F(x, up)).ravel()
    np.testing.assert_allclose(c.arrival_weight, py.window.P_inv, rtol=1e-13)
    assert not np.allclose(py.window.P_inv, p.P0_inv)        # the recursion ran
    assert wmax > 1e-3 and np.abs(x).max() < 1e-3


@pytest.mark.parametrize("case", ["theta", "offset_free"])
def test_estimated_parameters_and_offset_free_equal_python(tmp_path, case):
    """The augmented state in both QPs: an estimated parameter (theta_hat from the MHE, the MPC
    pins it too) and offset-free tracking (the MPC's target moved by this step's d_hat, as
    IndependentController; the simultaneous step uses k-1's): C = Python to 1e-10 in u and
    1e-11 in theta_hat / d_hat (measured 1.1e-12, 6.5e-13) over the runs of tests/test_theta.py and tests/test_offset_free.py."""
    import test_offset_free as tof
    import test_theta as tth

    p = tth.vdp_theta_problem(arrival="ekf") if case == "theta" else tof.problem()
    g = rm.codegen.generate(p, tmp_path / "gen", prefix="iaug_", scheme="independent",
                            soften=False, verbose=False)
    c, py = g.build(x_prior=[0.0, 0.0]), rm.IndependentController(p, [0.0, 0.0])
    if case == "theta":
        (th_c, u_c), (th_p, u_p) = tth.run(c), tth.run(py)
        np.testing.assert_allclose(th_c, th_p, atol=1e-11, rtol=0)
        assert abs(th_c[-1] - tth.EPS_TRUE) < 0.05
    else:
        (x_c, u_c), (x_p, u_p) = tof.run(c), tof.run(py)
        np.testing.assert_allclose(c.d_hat, py.d_hat, atol=1e-11, rtol=0)
        assert abs(tof.offset(x_c)) <= 0.01
    np.testing.assert_allclose(u_c, u_p, atol=1e-10, rtol=0)


def test_refused_combinations(tmp_path):
    p, _, _ = _vdp()
    with pytest.raises(ValueError, match="scheme"):
        rm.codegen.generate(p, tmp_path / "a", scheme="both", verbose=False)
    wb = rm.codegen.modes.with_modes(p, disturbance="worst_case").replace(w_bounds=(-0.01, 0.01))
    with pytest.raises(ValueError, match="scheme='independent'.*W box"):
        rm.codegen.generate(wb, tmp_path / "b", scheme="independent", verbose=False)


def test_m4_float_builds_and_runs_under_qemu(tmp_path):
    """The Cortex-M4F replay firmware of the float independent vdp (Ne = Nc = 10): builds with
    arm-none-eabi-gcc, runs under QEMU, inputs within 5e-3 of the Python IndependentController's
    (float), no soft-double call and no fallback."""
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        assert shutil.which(tool), f"{tool} is required (CI installs it)"
    p, x0, xp = _vdp()
    g = rm.codegen.generate(p, tmp_path / "gen", precision="float", prefix="vdpi_",
                            scheme="independent", target="cortex-m4", verbose=False)
    cl = ct.record_closed_loop(p, x0, xp, 120, solver_options=g.solver_options, scheme="independent")
    res = ct.build_cortex_m4(g, tmp_path / "m4", cl.y)
    ct.run_cortex_m4(res)
    rep = res.report(cl.u)
    assert rep["steps"] == 120 and rep["fallback_steps"] == 0, rep
    assert rep["max_abs_u_diff"] < 1e-3, rep              # measured 7.2e-5
    objs = sorted((tmp_path / "m4" / "obj").glob("*.o"))
    assert len(objs) >= len(g.project_sources + g.model_sources + g.workspace_sources), objs
    for o in objs:
        und = subprocess.run(["arm-none-eabi-nm", "-u", str(o)], capture_output=True, text=True,
                             check=True).stdout.split()
        assert not any(s.startswith("__aeabi_d") for s in und), f"soft double in {o.name}"


def test_cli_codegen_and_budget_scheme_independent(tmp_path, capsys):
    """``rtmhempc codegen --scheme independent`` (host: C = Python IndependentController) and
    ``rtmhempc budget --scheme independent`` (callgrind replay of the independent step)."""
    import json

    from rtmhempc.cli import main

    rep = tmp_path / "c.json"
    assert main(["codegen", "--example", "vdp", "--Ne", "4", "--Nc", "4", "--scheme", "independent",
                 "--arrival", "ekf", "--no-soften", "--steps", "20", "--json", str(rep),
                 "--out", str(tmp_path / "cg")]) == 0
    d = json.loads(rep.read_text())
    assert d["scheme"] == "independent" and d["steps"] == 20
    assert d["max_abs_u_diff"] < 1e-11                      # double, DAQP: measured 7.4e-14
    assert (tmp_path / "cg" / "gen" / "mhe" / "vdp_mhe_controller.h").exists()
    assert main(["budget", "--example", "vdp", "--Ne", "4", "--Nc", "4", "--scheme", "independent",
                 "--steps", "8", "--build-dir", str(tmp_path / "bud")]) == 0
    out = capsys.readouterr().out
    assert "scheme=independent" in out and "verdict: PASS" in out


def test_generated_tree_builds_with_make(tmp_path):
    """The tree alone: ``make`` builds lib<prefix>ctrl.a/.so (the wrapper and both sub-controllers
    in one archive) and the example, whose closed loop gives the Python IndependentController's
    inputs (float: within 1e-3, measured 6.8e-5); ``make TARGET=cortex-m4`` builds the M4F archive with no
    soft-double symbol."""
    p = rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8)
    g = rm.codegen.generate(p, tmp_path, precision="float", prefix="vdpt_", scheme="independent",
                            target="cortex-m4", soften=False, verbose=False)
    subprocess.run(["make", "-s", "-j2"], cwd=tmp_path, check=True, capture_output=True)
    lines = subprocess.run([str(tmp_path / "build" / "example")], capture_output=True, text=True,
                           check=True).stdout.splitlines()
    u_c = np.array([float(ln.split()[2]) for ln in lines])
    py = rm.IndependentController(p, np.zeros(2))
    x, u_py = np.array([1.0, 0.0]), []
    for _ in range(len(lines)):
        u_py.append(py.step(np.asarray(p.model.h(x)).ravel())[0])
        x = np.asarray(p.model.F(x, u_py[-1])).ravel()
    assert len(lines) == 100 and np.abs(u_c - np.array(u_py)).max() < 1e-3
    subprocess.run(["make", "-s", "-j2", "TARGET=cortex-m4"], cwd=tmp_path, check=True,
                   capture_output=True)
    lib = tmp_path / "build-cortex-m4" / "libvdpt_ctrl.a"
    nm = subprocess.run(["arm-none-eabi-nm", str(lib)], capture_output=True, text=True,
                        check=True).stdout
    assert "__aeabi_d" not in nm and " T vdpt_step" in nm and " T vdpt_mhe_step" in nm
