"""rtmhempc: real-time simultaneous moving-horizon estimation and MPC.

One condensed LTV QP per step (DAQP or OSQP), the independent MHE + MPC baseline,
the full NLP reference (CasADi + IPOPT) and a generator of static C code.
"""
from . import examples
from . import codegen, realtime
from .codegen import budget
from .model import Model
from .problem import Bounds, Problem
from .controllers import IndependentController, SimultaneousController, StepInfo
from .estimator import Estimator, MPCController
from .nlp import NLPController
from .sim import ClosedLoop, closed_loop
from .validate import ValidationReport, validate   # rm.validate is the function

__all__ = ["Model", "Problem", "Bounds", "SimultaneousController", "IndependentController",
           "Estimator", "MPCController", "NLPController", "StepInfo", "ClosedLoop", "closed_loop", "examples", "validate",
           "ValidationReport"]
__version__ = "0.1.0"
