"""The generated controller as an FMI 2.0 co-simulation FMU, run by FMPy (docs/fmu.md).

FMPy is the client: its validator reports nothing on the FMUs; ``fmpy.simulate_fmu`` with an
input table of recorded measurements gives the Python controller's inputs (the generated code's
solver and options) to 1e-9 in double and 1e-3 in float, with NaN measurements missing as in
the library; the output after the doStep from t_k is u_k. Bad calls (a wrong step size, a second
instance) are FMI errors, and the instance goes on.
"""
import shutil
import subprocess
import sys
import types
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2True, fmi2Warning
from fmpy.validation import validate_fmu

import rtmhempc as rm
from rtmhempc.codegen import fmu as cf
from rtmhempc.codegen import target as ct
from test_parameters import load_schedule, loaded_vdp_problem

X0, PRIOR, STEPS = np.array([1.5, -1.0]), np.zeros(2), 60
NAN_AT = (5, 17, 18, 40)         # samples whose measurement is missing (NaN)


def _problem():
    return rm.examples.van_der_pol_problem(Ne=10, Nc=10)


def _export(tmp_path_factory, name, **kw):
    d = tmp_path_factory.mktemp(name)
    gen = rm.codegen.generate(_problem(), d / "gen", prefix="vdp_", x_prior=PRIOR, verbose=False,
                              **kw)
    return gen, gen.export_fmu(d / "vdp.fmu")


@pytest.fixture(scope="module")
def simultaneous(tmp_path_factory):
    return _export(tmp_path_factory, "fmu_sim")


@pytest.fixture(scope="module")
def independent(tmp_path_factory):
    return _export(tmp_path_factory, "fmu_ind", scheme="independent")


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    return _export(tmp_path_factory, "fmu_float", precision="float")


def _measurements(gen):
    """A recorded closed loop's measurements (Python controller of the scheme), some missing."""
    rep = ct.record_closed_loop(gen.problem, X0, PRIOR, STEPS, solver_options=gen.solver_options,
                                solver=gen.qp_solver, warn=False, scheme=gen.scheme)
    Y = rep.y.copy()
    Y[list(NAN_AT), 0] = np.nan
    return Y


def _python(gen, Y, **per_step):
    """The Python controller of ``gen``'s scheme on ``Y``: inputs and estimates; ``per_step``:
    keyword arguments of step() as {k: value}."""
    py, _ = ct._reference(gen.problem, PRIOR, gen.solver_options, gen.qp_solver, gen.scheme)
    U, XH = [], []
    for k, y in enumerate(Y):
        U.append(py.step(y, **{n: v[k] for n, v in per_step.items() if k in v}))
        XH.append(py.x_hat)
    return np.array(U), np.array(XH)


def _table(Ts, columns):
    """FMPy input table: one row per sample t_k = k Ts."""
    n = len(next(iter(columns.values())))
    sig = np.zeros(n, dtype=[("time", float)] + [(c, float) for c in columns])
    sig["time"] = np.arange(n) * Ts
    for c, v in columns.items():
        sig[c] = v
    return sig


def _simulate(path, gen, columns, start_values=None):
    """fmpy.simulate_fmu over the table's samples; (u, x_hat, status, faults) of the doSteps
    (the row after t_k's doStep, t_k + Ts, holds u_k)."""
    m = gen.problem.model
    n = len(next(iter(columns.values())))
    outs = [f"u[{i + 1}]" for i in range(m.nu)] + [f"x_hat[{i + 1}]" for i in range(m.nx)]
    res = fmpy.simulate_fmu(str(path), stop_time=n * m.Ts, output_interval=m.Ts,
                            input=_table(m.Ts, columns), start_values=start_values or {},
                            output=outs + ["status", "faults"])
    assert len(res) == n + 1 and np.allclose(res["time"], np.arange(n + 1) * m.Ts)
    U = np.column_stack([res[c] for c in outs[:m.nu]])
    XH = np.column_stack([res[c] for c in outs[m.nu:]])
    return U, XH, res["status"], res["faults"]


def _y_columns(Y):
    return {f"y[{i + 1}]": Y[:, i] for i in range(Y.shape[1])}


@pytest.fixture(scope="module")
def estimator(tmp_path_factory):
    """The estimator of van der Pol (Nc = 0, nu = 1: u_applied inputs)."""
    d = tmp_path_factory.mktemp("fmu_est")
    p = rm.examples.van_der_pol_problem(Ne=8, Nc=0, phi=1.0)
    gen = rm.codegen.generate(p, d / "gen", prefix="vest_", x_prior=PRIOR, verbose=False)
    return gen, gen.export_fmu(d / "vest.fmu")


@pytest.fixture(scope="module")
def reactor(tmp_path_factory):
    """The batch reactor's MHE (nu = 0: no u_applied)."""
    d = tmp_path_factory.mktemp("fmu_br")
    p, _, xp = rm.examples.batch_reactor_case()
    gen = rm.codegen.generate(p, d / "gen", prefix="br_", x_prior=xp, verbose=False)
    return gen, gen.export_fmu(d / "br.fmu")


@pytest.fixture(scope="module")
def state_feedback(tmp_path_factory):
    return _export(tmp_path_factory, "fmu_mpc", scheme="mpc")


@pytest.mark.parametrize("which", ["simultaneous", "independent", "single", "estimator",
                                   "reactor", "state_feedback"])
def test_fmpy_validates_the_fmu(which, request):
    _, path = request.getfixturevalue(which)
    assert validate_fmu(str(path)) == []


def test_fmu_holds_model_description_sources_and_binary(simultaneous):
    gen, path = simultaneous
    names = set(zipfile.ZipFile(path).namelist())
    assert {"modelDescription.xml", "binaries/linux64/vdp.so", "sources/fmu/rtm_fmi2.c",
            "sources/fmu/Makefile", "sources/fmu/rtm_fmu_config.h", "sources/vdp_controller.h",
            "sources/runtime/rtm_step.c", "sources/Makefile"} <= names
    assert not [n for n in names if n.endswith((".o", ".a")) or "/build" in n]
    assert not [n for n in names if n.split("/")[-1].startswith("fmi2")]   # FMPy's headers
    md = fmpy.read_model_description(str(path))
    assert md.coSimulation.canBeInstantiatedOnlyOncePerProcess
    assert md.defaultExperiment.stepSize == str(gen.problem.model.Ts)
    kinds = {v.name: (v.causality, v.type) for v in md.modelVariables}
    assert kinds["y[1]"] == ("input", "Real") and kinds["u[1]"] == ("output", "Real")
    assert kinds["x_hat[2]"] == ("output", "Real") and kinds["status"] == ("output", "Integer")
    assert kinds["faults"] == ("output", "Integer") and kinds["x_prior[1]"][0] == "parameter"


def test_variables_follow_the_layout():
    gen = types.SimpleNamespace(problem=_problem(), x_prior=np.array([0.25, -0.5]))
    variables, first, sizes = cf.fmu_variables(gen)
    assert [v.vr for v in variables] == list(range(len(variables)))
    assert variables[first["x_prior"] + 1].start == -0.5
    assert variables[first["u"]].name == "u[1]" and variables[first["u"]].start is None
    assert first["n_real"] == first["x_hat"] + 2 == first["status"]
    assert sizes["x"] == 0 and sizes["y"] == 1 and variables[-1].name == "use_u_applied"


@pytest.mark.parametrize("scheme, names", [
    ("estimator", ["y[1]", "u_applied[1]", "x_prior[1]", "x_prior[2]", "x_hat[1]", "x_hat[2]"]),
    ("mpc", ["x[1]", "x[2]", "x_ref[1]", "x_ref[2]", "u_ref[1]", "x0[1]", "x0[2]", "u_prev[1]",
             "u[1]"])])
def test_variables_of_the_estimator_and_state_feedback_kinds(scheme, names):
    gen = types.SimpleNamespace(problem=_problem(), x_prior=PRIOR, scheme=scheme)
    variables, first, sizes = cf.fmu_variables(gen)
    assert [v.name for v in variables] == names + ["status", "faults", "iterations"]
    assert sum(sizes.values()) == first["n_real"] == len(names)


@pytest.mark.parametrize("which, tol", [("simultaneous", 1e-9), ("independent", 1e-9),
                                        ("single", 1e-3)])
def test_fmpy_simulation_equals_the_python_controller(which, tol, request):
    gen, path = request.getfixturevalue(which)
    Y = _measurements(gen)
    U_py, XH_py = _python(gen, Y)
    U, XH, status, faults = _simulate(path, gen, _y_columns(Y))
    assert np.max(np.abs(U[1:] - U_py)) <= tol
    assert np.max(np.abs(XH[1:] - XH_py)) <= 10 * tol
    assert np.all(U[0] == 0) and np.all(XH[0] == PRIOR)          # u_{-1}, the prior
    missing = np.zeros(STEPS, bool)
    missing[list(NAN_AT)] = True
    assert np.array_equal(faults[1:] & 1 == 1, missing)            # measurement_nonfinite
    assert set(status[1:]) == {0}


def _estimator_python(gen, Y, UA):
    py = rm.Estimator(gen.problem, gen.x_prior, solver=gen.qp_solver,
                      solver_options=gen.solver_options)
    return np.array([py.step(y, None if UA is None else UA[k]) for k, y in enumerate(Y)])


def _estimator_run(gen, path, Y, UA):
    """fmpy.simulate_fmu of an estimator FMU: x_hat, status and faults of the doSteps."""
    cols = _y_columns(Y)
    if UA is not None:
        cols.update({f"u_applied[{i + 1}]": UA[:, i] for i in range(UA.shape[1])})
    m, n = gen.problem.model, len(Y)
    outs = [f"x_hat[{i + 1}]" for i in range(m.nx)]
    res = fmpy.simulate_fmu(str(path), stop_time=n * m.Ts, output_interval=m.Ts,
                            input=_table(m.Ts, cols), output=outs + ["status", "faults"])
    assert len(res) == n + 1
    return np.column_stack([res[c] for c in outs]), res["status"], res["faults"]


def test_estimator_fmu_equals_the_python_estimator(estimator):
    """van der Pol's estimator (Nc = 0) on 40 recorded samples, 3 measurements missing, the
    applied input u_{k-1} as the u_applied input: x_hat = rm.Estimator's to 1e-9."""
    gen, path = estimator
    m, rng = gen.problem.model, np.random.default_rng(3)
    n, x = 40, X0.copy()
    UA = np.array([[0.0]] + [[np.sin(0.3 * k)] for k in range(1, n)])   # u over [t_{k-1}, t_k)
    Y = np.zeros((n, 1))
    for k in range(n):
        if k > 0:
            x = np.asarray(m.F(x, UA[k]), float).ravel()
        Y[k] = np.asarray(m.h(x), float).ravel() + 0.01 * rng.standard_normal(1)
    Y[[4, 11, 12], 0] = np.nan
    XH_py = _estimator_python(gen, Y, UA)
    XH, status, faults = _estimator_run(gen, path, Y, UA)
    assert np.max(np.abs(XH[1:] - XH_py)) <= 1e-9
    assert np.all(XH[0] == PRIOR) and set(status[1:]) == {0}
    assert np.array_equal(np.flatnonzero(faults[1:] & 1), [4, 11, 12])
    XH0, _, _ = _estimator_run(gen, path, Y, np.zeros_like(UA))          # u_applied matters
    assert np.max(np.abs(XH0[1:] - XH_py)) > 1e-2


def test_reactor_estimator_fmu_without_input_equals_python(reactor):
    """The batch reactor MHE (nu = 0, x >= 0) on 30 samples of its recorded data."""
    gen, path = reactor
    _, Y = rm.examples.batch_reactor_data(30, seed=0)
    XH, status, _ = _estimator_run(gen, path, Y, None)
    assert np.max(np.abs(XH[1:] - _estimator_python(gen, Y, None))) <= 1e-9
    assert not {v.name for v in fmpy.read_model_description(str(path)).modelVariables} & \
        {"u_applied[1]", "u[1]", "x_ref[1]", "use_u_applied"}


def _mpc_loop(gen, n, x_ref_at=None):
    """Python MPCController from X0 on the plant: the states, its inputs, the x_ref rows."""
    m = gen.problem.model
    py = rm.MPCController(gen.problem, gen.x_prior, solver=gen.qp_solver,
                          solver_options=gen.solver_options)
    X, U, R, x = [], [], np.zeros((n, m.nx)), X0.copy()
    for k in range(n):
        if x_ref_at is not None and k >= x_ref_at:
            R[k, 0] = 0.5
        X.append(x)
        U.append(py.step(x, x_ref=R[k] if k == x_ref_at else None))
        x = np.asarray(m.F(x, U[-1]), float).ravel()
    return np.array(X), np.array(U), R


def test_state_feedback_fmu_equals_the_python_mpc(state_feedback):
    """scheme="mpc": the states of a recorded Python closed loop as the x inputs, a set point
    change at k = 15 through x_ref: u = rm.MPCController's to 1e-9."""
    gen, path = state_feedback
    m, n = gen.problem.model, 30
    X, U_py, R = _mpc_loop(gen, n, x_ref_at=15)
    cols = {f"x[{i + 1}]": X[:, i] for i in range(m.nx)}
    cols.update({f"x_ref[{i + 1}]": R[:, i] for i in range(m.nx)})
    res = fmpy.simulate_fmu(str(path), stop_time=n * m.Ts, output_interval=m.Ts,
                            input=_table(m.Ts, cols), output=["u[1]", "status", "faults"])
    assert np.max(np.abs(res["u[1]"][1:] - U_py[:, 0])) <= 1e-9
    assert set(res["status"][1:]) == {0}
    assert np.max(np.abs(U_py[15:, 0] - _mpc_loop(gen, n)[1][15:, 0])) > 1e-2   # x_ref mattered


def test_non_finite_state_is_an_fmi_error_and_the_mpc_goes_on(state_feedback, tmp_path, capfd):
    gen, path = state_feedback
    make, md = _slave(path, tmp_path)
    Ts, s = gen.problem.model.Ts, make("a")
    vx, vu = [_vr(md, "x[1]"), _vr(md, "x[2]")], [_vr(md, "u[1]")]
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.setReal(vx, [np.nan, 0.0])
    with pytest.raises(FMICallException) as e:
        s.doStep(0.0, Ts)
    assert e.value.status == 3
    s.setReal(vx, list(X0))
    s.doStep(0.0, Ts)
    u = s.getReal(vu)[0]
    s.terminate()
    s.freeInstance()
    assert abs(u - _mpc_loop(gen, 1)[1][0, 0]) <= 1e-9
    assert "x must be finite" in capfd.readouterr().out


def test_sources_rebuild_the_binary_with_their_makefile(simultaneous, tmp_path):
    """The FMU's sources/fmu/Makefile builds (here with clang, warnings as errors) a binary that
    FMPy runs to the same inputs."""
    gen, path = simultaneous
    d = tmp_path / "unzipped"
    zipfile.ZipFile(path).extractall(d)
    subprocess.run(["make", "-s", "-j2", "-C", d / "sources" / "fmu", "CC=clang",
                    f"FMI_INCLUDE={cf.fmi_headers()}"], check=True, capture_output=True)
    so = d / "sources" / "fmu" / "build" / "vdp.so"
    nm = subprocess.run(["nm", "-D", "--defined-only", so], check=True, capture_output=True,
                        text=True).stdout
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2FreeInstance"} <= \
        {line.split()[-1] for line in nm.splitlines()}
    shutil.copyfile(so, d / "binaries" / "linux64" / "vdp.so")
    Y = _measurements(gen)
    U, _, _, _ = _simulate(d, gen, _y_columns(Y))
    assert np.max(np.abs(U[1:] - _python(gen, Y)[0])) <= 1e-9


def test_references_and_u_applied_inputs(simultaneous):
    gen, path = simultaneous
    Y = _measurements(gen)
    x_ref = np.zeros((STEPS, 2))
    x_ref[20:, 0] = 0.5                                   # a set point change at k = 20
    ua = np.zeros(STEPS)
    ua[1:] = 0.8 * _python(gen, Y)[0][:-1, 0]             # an actuator giving 80 % of u_{k-1}
    U_py, _ = _python(gen, Y, x_ref={20: x_ref[20]}, u_applied={k: [ua[k]] for k in range(1, STEPS)})
    cols = dict(_y_columns(Y), **{"x_ref[1]": x_ref[:, 0], "x_ref[2]": x_ref[:, 1],
                                  "u_applied[1]": ua})
    U, _, _, _ = _simulate(path, gen, cols, start_values={"use_u_applied": True})
    # k = 0: u_applied is u_{-1} = 0, as Python's default
    assert np.max(np.abs(U[1:] - U_py)) <= 1e-9
    assert np.max(np.abs(U[21:, 0] - _python(gen, Y)[0][20:, 0])) > 1e-2   # the inputs mattered


def test_known_parameters_are_inputs(tmp_path):
    """p[1..n_p] inputs reach set_parameter every doStep: the loaded van der Pol of
    tests/test_parameters.py with its load schedule, against the Python controller's step(y, p=)."""
    problem = loaded_vdp_problem()
    gen = rm.codegen.generate(problem, tmp_path / "gen", prefix="vdpload_", x_prior=PRIOR,
                              verbose=False)
    path = gen.export_fmu(tmp_path / "vdpload.fmu")
    assert validate_fmu(str(path)) == []
    m, P = problem.model, load_schedule(STEPS)
    py, _ = ct._reference(problem, PRIOR, gen.solver_options, gen.qp_solver)
    x, Y, U_py = X0.copy(), [], []
    for k in range(STEPS):
        Y.append(np.asarray(m.h(x, P[k]), float).reshape(-1))
        U_py.append(py.step(Y[-1], p=P[k]))
        x = np.asarray(m.Fp(x, U_py[-1], P[k]), float).reshape(-1)
    cols = dict(_y_columns(np.array(Y)), **{"p[1]": P[:, 0], "p[2]": P[:, 1]})
    U, _, _, _ = _simulate(path, gen, cols)
    assert np.max(np.abs(U[1:] - np.array(U_py))) <= 1e-9
    U0, _, _, _ = _simulate(path, gen, _y_columns(np.array(Y)))          # p = 0 throughout
    assert np.max(np.abs(U0[1:] - np.array(U_py))) > 1e-2


def test_refused_reference_is_a_warning_and_kept(simultaneous, tmp_path):
    gen, path = simultaneous
    make, md = _slave(path, tmp_path)
    Ts = gen.problem.model.Ts
    s = make("a")
    u0 = _start(s, md, Ts, 0.3)
    s.setReal([_vr(md, "y[1]"), _vr(md, "x_ref[1]")], [0.2, 10.0])     # outside x_bounds
    assert s.fmi2DoStep(s.component, Ts, Ts, fmi2True) == fmi2Warning
    u1 = s.getReal([_vr(md, "u[1]")])[0]
    s.terminate()
    s.freeInstance()
    py, _ = ct._reference(gen.problem, PRIOR, gen.solver_options, gen.qp_solver)
    assert abs(u0 - py.step([0.3])[0]) <= 1e-9 and abs(u1 - py.step([0.2])[0]) <= 1e-9


def _slave(path, tmp_path):
    d = fmpy.extract(str(path), unzipdir=str(tmp_path / "unzipped"))
    md = fmpy.read_model_description(d)
    return lambda name: FMU2Slave(guid=md.guid, unzipDirectory=d,
                                  modelIdentifier=md.coSimulation.modelIdentifier,
                                  instanceName=name), md


def _vr(md, name):
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def _start(s, md, Ts, y):
    """Instantiate and initialise ``s``, then one doStep from 0 on y; returns u[1]."""
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.setReal([_vr(md, "y[1]")], [y])
    s.doStep(0.0, Ts)
    return s.getReal([_vr(md, "u[1]")])[0]


def test_wrong_step_size_is_an_fmi_error_and_the_instance_goes_on(simultaneous, tmp_path, capfd):
    gen, path = simultaneous
    make, md = _slave(path, tmp_path)
    Ts = gen.problem.model.Ts
    s = make("a")
    u0 = _start(s, md, Ts, 0.3)
    with pytest.raises(FMICallException) as e:
        s.doStep(Ts, 0.5 * Ts)
    assert e.value.status == 3                                      # fmi2Error
    s.setReal([_vr(md, "y[1]")], [0.2])
    s.doStep(Ts, Ts)                                                # the next sample still runs
    u1 = s.getReal([_vr(md, "u[1]")])[0]
    s.terminate()
    s.freeInstance()
    py, _ = ct._reference(gen.problem, PRIOR, gen.solver_options, gen.qp_solver)
    assert abs(u0 - py.step([0.3])[0]) <= 1e-9 and abs(u1 - py.step([0.2])[0]) <= 1e-9
    assert "step size must be the controller's sample time" in capfd.readouterr().out


def test_second_instance_is_refused_and_reinstantiation_works(simultaneous, tmp_path, capfd):
    gen, path = simultaneous
    make, md = _slave(path, tmp_path)
    Ts = gen.problem.model.Ts
    a, b = make("a"), make("b")
    u_a = _start(a, md, Ts, 0.3)
    with pytest.raises(Exception, match="Failed to instantiate"):
        b.instantiate()
    assert "one static instance per process" in capfd.readouterr().out
    a.doStep(Ts, Ts)
    a.terminate()
    a.freeInstance()
    assert _start(b, md, Ts, 0.3) == u_a                               # a fresh controller again
    b.terminate()
    b.freeInstance()


def test_export_refuses_bad_arguments(simultaneous, tmp_path):
    gen, _ = simultaneous
    with pytest.raises(ValueError, match="fmi_version"):
        gen.export_fmu(tmp_path / "x.fmu", fmi_version=3)
    with pytest.raises(ValueError, match="path must end in .fmu"):
        gen.export_fmu(tmp_path / "x.zip")
    p = _problem().replace(offset_free="input")
    with pytest.raises(ValueError, match="augmented state"):
        cf.write_fmu(types.SimpleNamespace(problem=p, prefix="vdp_"), tmp_path / "x.fmu", ".")
    with pytest.raises(TypeError, match="gen must be"):
        cf.write_fmu(object(), tmp_path / "x.fmu", ".")


@pytest.mark.parametrize("argv, message", [
    ([], "--out DIR is required"),
    (["--fmu", "x.fmu", "--target", "cortex-m4"], "--fmu needs --target host")])
def test_cli_codegen_refuses_bad_fmu_arguments(argv, message, capsys):
    from rtmhempc.cli import main

    assert main(["codegen", "--example", "vdp", *argv]) == 2
    assert message in capsys.readouterr().err


def test_cli_codegen_writes_a_valid_fmu(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rtmhempc.cli", "codegen", "--example", "vdp",
                        "--steps", "5", "--fmu", "vdp.fmu"], cwd=tmp_path, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert "FMU vdp.fmu" in r.stdout
    assert validate_fmu(str(tmp_path / "vdp.fmu")) == []
