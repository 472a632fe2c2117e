"""Public API is documented (numpydoc sections on the main entry points)."""
import inspect

import pytest

import rtmhempc as rm

CORE = [rm.Model, rm.Problem, rm.SimultaneousController, rm.IndependentController, rm.NLPController,
        rm.Estimator, rm.MPCController, rm.closed_loop, rm.validate]


@pytest.mark.parametrize("obj", CORE, ids=lambda o: o.__name__)
def test_entry_points_have_numpydoc_parameters(obj):
    doc = inspect.getdoc(obj)
    assert doc and "Parameters\n----------" in doc, f"{obj.__name__} lacks a Parameters section"


def test_public_methods_documented():
    for cls in (rm.SimultaneousController, rm.IndependentController, rm.NLPController,
                rm.Estimator, rm.MPCController):
        for name in ("step", "reset"):
            assert inspect.getdoc(getattr(cls, name)), f"{cls.__name__}.{name}"
    for name in rm.__all__:
        assert inspect.getdoc(getattr(rm, name)), name


# --- the repository describes the product, not how it was made -------------------------------

import pathlib  # noqa: E402
import re  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: words that narrate the team's work instead of describing the product; a history that matters is
#: told by commit ids. "DESIGN §" cites a document that is not in the repository: the formulation
#: is docs/formulation.md.
NARRATION = re.compile(
    r"\bsessions?\b|\bcolleagues?\b|\bother engineers?\b|\bwork rounds?\b|\brounds? \d|"
    r"\b(?:first|second|third|next|previous|last|earlier) round\b|\bhelpers?\b|\bagents?\b|"
    r"(?-i:\bDESIGN\s*§|\bDESIGN\.md\b)", re.IGNORECASE)


def _text_files():
    """README, the docs pages and every source file that carries docstrings or comments."""
    files = [ROOT / "README.md"]
    files += sorted((ROOT / "docs").glob("*.md")) + [ROOT / "docs" / "conf.py"]
    for sub in ("rtmhempc", "sims", "benchmarks"):
        files += sorted((ROOT / sub).rglob("*.py"))
    for ext in ("*.md", "*.c", "*.h"):
        files += sorted((ROOT / "codegen").rglob(ext))
    return [f for f in files if f.exists()]


def find_narration(text):
    """``[(line number, line)]`` of the lines that narrate the work."""
    return [(i, line.strip()) for i, line in enumerate(text.splitlines(), 1) if NARRATION.search(line)]


def test_narration_pattern_catches_the_words():
    for bad in ("re-run on the session-2 core", "a colleague's module", "other engineers' test suites",
                "in work round 3", "round 2 added it", "see DESIGN §4"):
        assert find_narration(bad), bad
    for fine in ("what a real-time engineer asks first", "rounding to the nearest", "the surrounding box",
                 "see docs/design.md"):
        assert not find_narration(fine), fine


def test_docs_and_docstrings_do_not_narrate_the_work():
    files = _text_files()
    assert len(files) > 30 and any(f.name == "paper-reproduction.md" for f in files)
    hits = [f"{f.relative_to(ROOT)}:{i}: {line}" for f in files
            for i, line in find_narration(f.read_text(errors="replace"))]
    assert not hits, "narration of the work (describe the product; cite commits):\n" + "\n".join(hits)


def test_every_docs_page_is_in_the_site_index():
    """sphinx-build -W refuses a page outside every toctree; say so before CI does."""
    index = (ROOT / "docs" / "index.md").read_text()
    listed = set(re.findall(r"^([\w-]+)$", index, re.MULTILINE))
    pages = {p.stem for p in (ROOT / "docs").glob("*.md")} - {"index"}
    assert pages <= listed, f"add {sorted(pages - listed)} to a toctree in docs/index.md"
