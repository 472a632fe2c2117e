import pytest

import rtmhempc as rm

TIGHT_OSQP = dict(eps_abs=1e-11, eps_rel=1e-11, max_iter=200000, polishing=True, check_termination=5)


@pytest.fixture
def vdp_problem():
    return rm.examples.van_der_pol_problem(eps=1.0, Ne=6, Nc=8)


def vdp_noise():
    return rm.sim.uniform_noise(0.0, 0.25), rm.sim.uniform_noise(0.0, 0.025)
