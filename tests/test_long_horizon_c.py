"""Long horizons with defaults: the 4-state cart-pole with Nc = 60 (Ne + Nc = 70, 3 s ahead),
whose condensed Hessian is singular to double precision, constructs with the default solver in
Python (``solver="auto"``) and in generated C (``qp_solver=None``), both pick the structured path
(:func:`rtmhempc.stages.default_solver`) and regulate the plant in the same closed loop; C equals
Python to 1e-6 (measured 7e-13 on the input, 4e-14 on the estimate)."""
import numpy as np

import rtmhempc as rm


def test_cart_pole_nc60_defaults_regulate_in_python_and_c(tmp_path):
    p, x0, xp = rm.examples.cart_pole_case(Nc=60)
    g = rm.codegen.generate(p, tmp_path / "g", prefix="cpl_", x_prior=xp, verbose=False)
    py = rm.SimultaneousController(p, xp)
    assert g.qp_solver == "riccati" and py.qp_solver == "riccati"
    c = g.build()
    c.reset(xp, None)
    rng = np.random.default_rng(0)
    x, xs, du, dx, infos = np.asarray(x0, float), [], [], [], []
    for _ in range(100):
        # the benchmark loop's output noise U(-0.005, 0.005)
        y = np.asarray(p.model.h(x), float).reshape(-1) + rng.uniform(-0.005, 0.005, 2)
        up, uc = py.step(y), c.step(y)
        du.append(np.abs(up - uc).max())
        dx.append(np.abs(py.x_hat - c.x_hat).max())
        infos.append((py.last, c.last))
        x = np.asarray(p.model.F(x, uc), float).reshape(-1)
        xs.append(x)
    xs = np.array(xs)
    assert all(a.status == "ok" and b.status == "ok" for a, b in infos)
    assert [a.iterations for a, _ in infos] == [b.iterations for _, b in infos]
    assert max(du) < 1e-6 and max(dx) < 1e-6
    assert all(p.x_bounds.contains(xk, 1e-6) for xk in xs)
    # from a 0.2 rad tilt to within the noise of the upright at the origin
    # (positions within 4 noise widths, rates within the jitter the noisy estimate feeds back)
    assert abs(xs[0, 1]) > 0.1
    assert np.abs(xs[-20:, :2]).max() < 0.02 and np.abs(xs[-20:]).max() < 0.1
