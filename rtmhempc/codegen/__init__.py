"""Code generation: the C controller of a Problem, and the tools around it.

======================  ==========================================================
``generator``           ``generate(problem, out_dir)``: writes the C tree
                        (``rm.codegen.generate``, ``GeneratedCode``)
``modes``               the arrival/worst-case modes' data, header and fault bits
``vendor_daqp``         DAQP's C sources from the pinned PyPI sdist (cache, hash)
``vendor_osqp``         OSQP's generated library renamed ``<prefix>osqp__*``
``size``                static-memory estimate and flash/RAM budget warnings
``binding``             host build of a tree and its ctypes controller
``target``              the Cortex-M4F build and its replay under QEMU
``report``              ``rtmhempc codegen``: generate, build, run, compare
``budget``              timing budgets from instruction counts (``rm.budget``)
``fmu``                 FMI 2.0 co-simulation FMU of a tree (``gen.export_fmu``)
======================  ==========================================================

The hand-written C runtime these modules copy lives in the repository's
``codegen/`` (``rtmhempc/csrc`` in an installed package): see docs/codegen.md.
"""
from .generator import *            # noqa: F401,F403  (generate, GeneratedCode, ...: rm.codegen.*)
from . import budget, binding, fmu, modes, size, target   # noqa: F401

# the public names are documented on their modules' pages; the package lists its modules
__all__ = ["generator", "modes", "vendor_daqp", "vendor_osqp", "size", "binding", "target", "report", "budget",
           "fmu"]
