"""Closed-loop MSE of van der Pol for disturbance none / worst_case(box) x arrival fixed / ekf / adaptive.

eps = 1, Ne = Nc = 10 (phi = 0.85, the paper's for Ne = 10), 100 samples, the same noise
realisation for every run (seed 0): w ~ U(0, 0.25) (rate, x Ts per sample), v ~ U(0, 0.025),
x0 = [1.5, -1], prior 0. worst_case: Qwc = 3e4 (the concavity minimum at the origin is
about 1.82e4 for this problem) and the W box ``|w_hat| <= 0.05`` (it also bounds the past w_hat).

    python -m rtmhempc.sims.worstcase_arrival_mse [--steps 100] [--json out.json]
"""
import argparse
import json
import time

import numpy as np

import rtmhempc as rm
from rtmhempc.sim import uniform_noise


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = []
    print(f"{'disturbance':<18}{'arrival':<10}{'controller':<14}{'MSE':>9}{'est.MSE':>10}"
          f"{'faults':>8}{'ms/step':>9}")
    for dist in ("none", "worst_case(box)"):
        extra = {} if dist == "none" else dict(disturbance="worst_case", Qwc=3e4,
                                               w_bounds=(-0.05, 0.05))
        for arr in ("fixed", "ekf", "adaptive"):
            p = rm.examples.van_der_pol_problem(eps=1.0, Ne=10, Nc=10, arrival=arr, **extra)
            for name, C in (("simultaneous", rm.SimultaneousController),
                            ("independent", rm.IndependentController)):
                t = time.perf_counter()
                r = rm.closed_loop(C(p, [0.0, 0.0]), [1.5, -1.0], a.steps, w=uniform_noise(0, 0.25),
                                   v=uniform_noise(0, 0.025), seed=a.seed)
                dt = (time.perf_counter() - t) / a.steps
                nf = sum(bool(i.faults) or i.status != "ok" for i in r.info)
                rows.append(dict(disturbance=dist, arrival=arr, controller=name, mse=r.mse,
                                 estimation_mse=r.estimation_mse, faulty_steps=nf))
                print(f"{dist:<18}{arr:<10}{name:<14}{r.mse:>9.4f}{r.estimation_mse:>10.4f}"
                      f"{nf:>8d}{1e3 * dt:>9.2f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
