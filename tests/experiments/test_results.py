"""The typed metrics result (``moghs.experiments.results``): metrics.json round trips through
``MetricsResult`` byte for byte (the committed design-height-2000 results included), the
tables read the object, single runs show no spread, and experiments of four and six
objectives give metrics, tables and plots for every objective.

The many-objective experiments are the mock ones of report_fixtures (random and moghs, one
seed, 5 episodes), shared with the report tests.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from report_fixtures import MANY_EPISODES, many_objective_experiment

from moghs.errors import MoghsError
from moghs.experiments import compare, results
from moghs.experiments import metrics as M
from moghs.experiments.compare import Experiment
from moghs.experiments.results import (
    METRIC_NAMES,
    MetricsFileError,
    MetricsResult,
    Stat,
    compute_metrics,
    json_safe,
    table_markdown,
    write_results,
)
from moghs.experiments.runs import read_run

COMMITTED = Path(__file__).resolve().parents[2] / "results" / "design-height-2000"


def committed_or_skip() -> Path:
    if not (COMMITTED / "metrics.json").is_file():
        pytest.skip(f"{COMMITTED} is not in this checkout")
    return COMMITTED


# ------------------------------------------------------------------ one vocabulary, two import paths

def test_compare_keeps_the_moved_names_importable():
    for name in ("compute_metrics", "table_markdown", "write_results", "write_plots",
                 "algorithm_fronts", "json_safe", "results_dir", "MetricsResult", "RunMetrics",
                 "AlgorithmSummary", "Stat"):
        assert getattr(compare, name) is getattr(results, name), name
        assert name in compare.__all__, name
    # compare.py still defines its own copies of the vocabulary: they must not drift apart
    assert compare.METRIC_NAMES == results.METRIC_NAMES
    assert compare.LOWER_IS_BETTER == results.LOWER_IS_BETTER
    assert compare.LABELS == results.LABELS
    assert compare.REFERENCE_RULE == results.REFERENCE_RULE


def test_reference_rule_is_made_of_its_sentences():
    pieces = (results.RULE_MAXIMISED, results.RULE_HV, results.RULE_DISTANCES,
              results.RULE_REEVALUATED, results.RULE_SPREAD)
    assert results.REFERENCE_RULE == " ".join(pieces)
    assert results.RUN_RULE == " ".join(pieces[:2])  # a single run: no R, no seeds
    assert "GD" not in results.RUN_RULE and "seeds" not in results.RUN_RULE
    assert results.REFERENCE_RULE_ONE_SEED == " ".join((*pieces[:4], results.RULE_ONE_SEED))
    assert all(p.endswith(".") and "  " not in p for p in (*pieces, results.RULE_ONE_SEED))


# ------------------------------------------------------------------ the committed results

def test_committed_metrics_json_round_trips_byte_for_byte():
    root = committed_or_skip()
    text = (root / "metrics.json").read_text()
    res = MetricsResult.read(root / "metrics.json")
    assert json.dumps(res.to_json(), indent=1, allow_nan=False) + "\n" == text
    assert table_markdown(res) == (root / "table.md").read_text()
    assert res.reference_rule == results.REFERENCE_RULE
    assert res.evaluator == "tasks" and "evaluator" not in json.loads(text)
    # its runs were made before runs recorded a world version: world version 1, written out
    assert res.world_versions == (1,) and json.loads(text)["world_versions"] == [1]
    assert {r["world_version"] for r in json.loads(text)["runs"]} == {1}
    assert res.reference_front.shape == (len(json.loads(text)["reference_front"]), 2)


def test_committed_results_are_recomputed_unchanged(tmp_path):
    """`moghs metrics results/design-height-2000` must rewrite the same table and metrics."""
    root = committed_or_skip()
    copy = tmp_path / "exp"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("report", "plots"))
    exp = Experiment.open(copy)
    res = compute_metrics(exp)
    write_results(exp, res, plots=False)
    assert (copy / "table.md").read_text() == (root / "table.md").read_text()
    # values to the last bit on this machine; approx keeps another CPU's last digit from failing it
    fresh, committed = (json.loads((d / "metrics.json").read_text()) for d in (copy, root))
    assert _same(fresh, committed)
    with (copy / "table.csv").open() as f, (root / "table.csv").open() as g:
        rows, want = list(csv.reader(f)), list(csv.reader(g))
    assert rows[0] == want[0]
    for a, b in zip(rows[1:], want[1:], strict=True):
        assert a[:2] == b[:2]
        assert [float(x) for x in a[2:]] == pytest.approx([float(x) for x in b[2:]], rel=1e-12)


def _same(a, b) -> bool:
    """Equal JSON trees, floats to 1e-12 relative, keys in the same order."""
    if isinstance(a, dict):
        assert list(a) == list(b)
        return all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        assert len(a) == len(b)
        return all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15)
        return True
    assert a == b
    return True


# ------------------------------------------------------------------ reading metrics.json

def test_unreadable_metrics_json_is_a_one_line_user_error(tmp_path):
    bad = tmp_path / "metrics.json"
    bad.write_text("{not json")
    with pytest.raises(MetricsFileError, match=f"{bad}: cannot read metrics") as info:
        MetricsResult.read(bad)
    assert isinstance(info.value, MoghsError) and "\n" not in str(info.value)
    root = committed_or_skip()
    data = json.loads((root / "metrics.json").read_text())
    del data["runs"]
    bad.write_text(json.dumps(data))
    with pytest.raises(MetricsFileError, match="not a metrics.json of this version.*runs"):
        MetricsResult.read(bad)
    with pytest.raises(MetricsFileError, match="no such file|No such file"):
        MetricsResult.read(tmp_path / "missing.json")


def test_json_safe_of_a_result_is_its_metrics_json():
    res = MetricsResult.read(committed_or_skip() / "metrics.json")
    assert json_safe(res) == res.to_json()
    assert json_safe({"a": [math.inf, 1.0, (math.nan,)]}) == {"a": [None, 1.0, [None]]}


# ------------------------------------------------------------------ statistics and their text

def test_stat_of_values():
    s = Stat.of([1.0, 2.0, 4.0])
    assert (s.n, s.mean, s.min, s.max) == (3, pytest.approx(7 / 3), 1.0, 4.0)
    assert s.std == pytest.approx(np.std([1, 2, 4], ddof=1))
    assert s.text(lambda v: f"{v:.2f}") == "2.33 ± 1.53"
    one = Stat.of([0.5])
    assert (one.n, one.mean, one.std) == (1, 0.5, 0.0)
    assert one.text(str) == "0.5"  # one run: no spread to show
    # an empty front (infinite distance) makes the mean infinite, not ignorable
    part = Stat.of([1.0, math.inf])
    assert part.mean == math.inf and (part.min, part.max, part.std) == (1.0, 1.0, 0.0)
    none = Stat.of([math.inf])
    assert none.mean == none.min == math.inf
    assert Stat.from_json(json_safe(part.as_dict())) == part


# ------------------------------------------------------------------ four and six objectives

@pytest.mark.parametrize("m", [4, 6])
def test_many_objective_experiment_metrics(tmp_path_factory, m):
    root = many_objective_experiment(tmp_path_factory, m)
    exp = Experiment.open(root)
    res = MetricsResult.read(root / "metrics.json")
    assert res.objectives == tuple(f"obj{i + 1}" for i in range(m)) and res.m == m
    assert res.reference_point.tolist() == [0.0] * m
    assert res.reference_front.ndim == 2 and res.reference_front.shape[1] == m
    # R is the non-dominated union of the run fronts, and each run is scored against it
    fronts = [read_run(exp.root / r.run).front for r in res.runs]
    assert np.array_equal(res.reference_front, M.reference_front(fronts))
    for r, front in zip(res.runs, fronts):
        assert r.front.shape == front.shape == (r.front_size, m)
        want = M.front_metrics(front, res.reference_front)
        for k, v in want.items():
            assert r.metric(k) == pytest.approx(v, rel=1e-12, abs=1e-12), (r.run, k)
        assert r.episodes_done == MANY_EPISODES and r.complete
        assert len(res.hv_curves[r.algo][r.seed]) == MANY_EPISODES
    assert res.summary["moghs"].stats["hv"].mean > 0
    assert {a: f.shape[1] for a, f in res.algorithm_fronts().items()} == {"random": m, "moghs": m}


@pytest.mark.parametrize("m", [4, 6])
def test_many_objective_experiment_tables_and_plots(tmp_path_factory, m):
    root = many_objective_experiment(tmp_path_factory, m)
    res = MetricsResult.read(root / "metrics.json")
    md = (root / "table.md").read_text()
    assert md == table_markdown(res)
    names = ", ".join(f"obj{i + 1}" for i in range(m))
    assert md.startswith(f"# {res.combo}: {names}\n")
    # one seed and the mock evaluator: no planner preset, no "± 0", the rule says so
    assert f"{MANY_EPISODES} episodes per run, seed 0, mock evaluator." in md
    assert "planner preset" not in md and "±" not in md
    assert res.reference_rule == results.REFERENCE_RULE_ONE_SEED and res.reference_rule in md
    for algo in ("random", "moghs"):
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {algo} | "))
        assert line.count("|") == len(METRIC_NAMES) + 4  # algorithm, runs, metrics, compute
    with (root / "table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["algorithm"] for r in rows] == ["random", "moghs"]
    assert all(float(r[f"{k}_std"]) == 0.0 for r in rows for k in METRIC_NAMES)  # one run: 0
    plots = sorted(p.name for p in (root / "plots").iterdir())
    assert plots == ["front.png", "front.svg", "hypervolume.png", "hypervolume.svg",
                     "parallel.png", "parallel.svg"]
