"""The quadrotor with noise on its velocity and rate states and input blocking, for the CLI.

    python -m rtmhempc.cli budget --problem benchmarks/quadrotor_m4.py:problem \\
        --target cortex-m4 --clock 168e6 --budget 0.05

``problem()`` returns ``rtmhempc.examples.quadrotor_case(noise="velocities",
u_blocks=[1, 1, 2, 3, 4, 4])``: ``(problem, x0, x_prior)`` with nx = 12, nw = 6,
six input blocks over Nc = 15 (docs/formulation.md, "Noise channels and input
blocking").
"""
import rtmhempc as rm

#: the input blocks of the Cortex-M4F variant (six blocks over Nc = 15)
U_BLOCKS = (1, 1, 2, 3, 4, 4)


def problem():
    """``(problem, x0, x_prior)`` of the quadrotor's G + u_blocks variant."""
    return rm.examples.quadrotor_case(noise="velocities", u_blocks=U_BLOCKS)
