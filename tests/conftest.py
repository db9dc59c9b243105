"""Shared fixtures for the moghs test-suite.

Reference material (specs, RoboGrammar's original grammar files) lives in the
``shared`` folder next to the repository root. The project never copies it;
tests read it from there and skip when it is not present.
"""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DIR = Path(__file__).resolve().parents[1].parent / "shared"

# Short names of RoboGrammar's five grammar files and their expected rule counts.
REFERENCE_GRAMMARS = {
    "apr24": 20,
    "apr30": 20,
    "apr30_asym": 20,
    "apr30_wheel": 21,
    "jan21": 22,
}


# The four README designs of RoboGrammar (spec grammar.md §8), by task name.
README_DESIGNS = {
    "Ridged": [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8],
    "Flat": [0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, 2,
             12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3],
    "Gap": [0, 1, 1, 7, 1, 6, 10, 3, 2, 4, 10, 10, 3, 16, 4, 16, 18, 2, 5, 16, 8, 4, 8, 8, 18, 4,
            5, 15, 9, 8, 8],
    "FrozenLake": [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8],
}


def shared_path(*parts: str) -> Path:
    """A path inside ``shared/``; skips the calling test when it does not exist."""
    path = SHARED_DIR.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"reference data not available: {path}")
    return path


def reference_grammar_path(name: str) -> Path:
    """Path of a reference grammar: ``"apr30"``, ``"grammar_apr30"`` or ``"grammar_apr30.dot"``."""
    stem = name[:-4] if name.endswith(".dot") else name
    if not stem.startswith("grammar_"):
        stem = "grammar_" + stem
    return shared_path("data", "grammars", stem + ".dot")


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED_DIR.is_dir():
        pytest.skip(f"reference data folder not available: {SHARED_DIR}")
    return SHARED_DIR


@pytest.fixture(name="reference_grammar_path", scope="session")
def _reference_grammar_path_fixture():
    """The :func:`reference_grammar_path` helper, as a fixture."""
    return reference_grammar_path


@pytest.fixture(scope="session")
def terrestrial():
    """The built-in ``terrestrial`` grammar (RoboGrammar's apr30)."""
    from moghs.grammar import load_grammar
    return load_grammar("terrestrial")
