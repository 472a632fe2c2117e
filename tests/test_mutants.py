"""The hand-written mutants of tools/mutants.py (generator, C runtime, core Python modules):
each applied to a temporary copy of the tree, its tests run against the copy, and every one
must be killed (its tests fail). ``python3 tools/mutants.py`` prints the same as a report."""
import importlib.util
import pathlib

import pytest

TOOL = pathlib.Path(__file__).resolve().parents[1] / "tools" / "mutants.py"
_spec = importlib.util.spec_from_file_location("rtm_mutants", TOOL)
mutants = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mutants)


def test_every_mutant_applies_once_to_the_tree(tmp_path):
    """Each mutant's text occurs exactly once in its file, and the change is a real one."""
    names = [m.name for m in mutants.MUTANTS]
    assert len(names) == len(set(names)) >= 12
    for m in mutants.MUTANTS:
        assert m.old != m.new and m.tests, m.name
        assert (mutants.ROOT / m.path).read_text().count(m.old) == 1, m.name
    tree = mutants.copy_tree(tmp_path / "tree")
    m = mutants.MUTANTS[0]
    mutants.apply(m, tree)
    assert m.new in (tree / m.path).read_text()
    assert m.new not in (mutants.ROOT / m.path).read_text()        # the working tree unchanged
    with pytest.raises(ValueError, match="occurs 0 times"):
        mutants.apply(m, tree)                                     # already applied


@pytest.mark.mutants
@pytest.mark.parametrize("mutant", mutants.MUTANTS, ids=lambda m: m.name)
def test_mutant_is_killed(mutant):
    r = mutants.run_mutant(mutant)
    assert r["verdict"] == "killed", r
