"""``inspect_design``: memory stays linear in the sequence, and the size limits apply.

Holding every prefix's graph (each with its own matching index) made memory grow with
the square of the sequence length: 10,000 rules reached 24 GB.
"""

from __future__ import annotations

import tracemalloc

import pytest

from moghs.grammar import DesignTooLargeError, load_grammar
from moghs.robot.inspect import inspect_design


@pytest.fixture(scope="module")
def terrestrial():
    return load_grammar()


def test_inspect_does_not_keep_every_prefix_graph(terrestrial):
    seq = [0] + [1] * 299
    inspect_design(terrestrial, [0, 1])  # warm the grammar's per-rule memos
    tracemalloc.start()
    try:
        info = inspect_design(terrestrial, seq)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert info["node_count"] == 302 and len(info["applicable"]) == 301
    # keeping all 301 graphs peaked at about 20 MB; one graph at a time at about 2.5 MB
    assert peak < 8e6, f"peak {peak / 1e6:.1f} MB"


def test_inspect_applicable_after_every_prefix(terrestrial):
    info = inspect_design(terrestrial, [0, 7, 6, 3])
    assert info["applicable"] == [terrestrial.applicable(g)
                                  for g in terrestrial.derivation([0, 7, 6, 3])]
    assert info["applicable"][-1] == [] and info["terminal"]


def test_inspect_applies_the_size_limits(terrestrial):
    with pytest.raises(DesignTooLargeError, match="max_rules=3"):
        inspect_design(terrestrial, [0, 1, 1, 1], max_rules=3)
    with pytest.raises(DesignTooLargeError, match="max_nodes=4"):
        inspect_design(terrestrial, [0, 1, 1], max_nodes=4)
    assert inspect_design(terrestrial, [0, 1, 1], max_rules=3, max_nodes=5)["node_count"] == 5
