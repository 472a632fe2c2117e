"""Public API is documented (numpydoc sections on the main entry points)."""
import inspect

import pytest

import rtmhempc as rm

CORE = [rm.Model, rm.Problem, rm.SimultaneousController, rm.IndependentController, rm.NLPController,
        rm.closed_loop, rm.validate]


@pytest.mark.parametrize("obj", CORE, ids=lambda o: o.__name__)
def test_entry_points_have_numpydoc_parameters(obj):
    doc = inspect.getdoc(obj)
    assert doc and "Parameters\n----------" in doc, f"{obj.__name__} lacks a Parameters section"


def test_public_methods_documented():
    for cls in (rm.SimultaneousController, rm.IndependentController, rm.NLPController):
        for name in ("step", "reset"):
            assert inspect.getdoc(getattr(cls, name)), f"{cls.__name__}.{name}"
    for name in rm.__all__:
        assert inspect.getdoc(getattr(rm, name)), name
