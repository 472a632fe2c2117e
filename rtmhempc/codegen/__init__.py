"""Code generation: the C controller of a Problem, and the tools around it.

======================  ==========================================================
``generator``           ``generate(problem, out_dir)``: writes the C tree
                        (``rm.codegen.generate``, ``GeneratedCode``)
``modes``               the arrival/worst-case modes' data, header and fault bits
``vendor_daqp``         DAQP's C sources from the pinned PyPI sdist (cache, hash)
``size``                static-memory estimate and flash/RAM budget warnings
``binding``             host build of a tree and its ctypes controller
``target``              the Cortex-M4F build and its replay under QEMU
``report``              ``rtmhempc codegen``: generate, build, run, compare
``budget``              timing budgets from instruction counts (``rm.budget``)
======================  ==========================================================

The hand-written C runtime these modules copy lives in the repository's
``codegen/`` (``rtmhempc/csrc`` in an installed package): see docs/codegen.md.
"""
from .generator import *            # noqa: F401,F403  (generate, GeneratedCode, ...)
from .generator import __all__ as _generator_all
from . import budget, binding, modes, size, target   # noqa: F401

__all__ = list(_generator_all) + ["budget", "binding", "modes", "size", "target"]
