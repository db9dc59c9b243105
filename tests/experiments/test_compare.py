"""The comparison protocol (``moghs.experiments.compare``, ``combos``, ``runs``): registered
combinations, the run plan, experiment directories, the metrics of a finished experiment
checked independently (brute-force reference front, numpy statistics), the written tables,
resuming an interrupted experiment, and which run settings make a run "the same run".

Experiments use the mock evaluator and tiny learning settings (one Adam step, batch 4,
one torch thread); one finished experiment is shared by the module.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import sqlite3
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is first imported, if it is not yet

from moghs.config import ConfigError  # noqa: E402
from moghs.experiments import metrics as M  # noqa: E402
from moghs.experiments.combos import COMBOS, UnknownComboError, register_combo, resolve_combo  # noqa: E402
from moghs.experiments.compare import (  # noqa: E402
    CompareSpec,
    Experiment,
    ExperimentError,
    compute_metrics,
    table_markdown,
    write_results,
)
from moghs.experiments.results import METRIC_NAMES, MetricsResult  # noqa: E402
from moghs.experiments.runs import identity, open_or_create, read_run  # noqa: E402
from moghs.experiments.store import RunError, RunStore  # noqa: E402
from moghs.search import SearchSettings  # noqa: E402
from moghs.search.algorithms.base import UnknownAlgorithmError  # noqa: E402
from moghs.tasks import TASKS, UnknownTaskError  # noqa: E402

TINY = {"opt_iter": 1, "num_samples": 2, "batch_size": 4, "torch_threads": 1}
EPISODES = 5


def tiny_spec(**changes) -> CompareSpec:
    base = dict(combo="mock_a-mock_b", tasks=["mock_a", "mock_b"], algos=["random", "moghs"],
                seeds=[0, 1], episodes=EPISODES, evaluator="mock", algo_overrides=dict(TINY))
    base.update(changes)
    return CompareSpec(**base)


def eval_rows(run_dir: Path) -> list[tuple]:
    """The evaluations table of a run, every column but the wall-clock ones (seconds, created)."""
    conn = sqlite3.connect(run_dir / "run.sqlite", timeout=30)
    try:
        return conn.execute("SELECT episode, design_key, rules, rewards, reasons, seeds, valid, "
                            "physics_steps FROM evaluations ORDER BY episode").fetchall()
    finally:
        conn.close()


def brute_nd(points) -> set[tuple[float, ...]]:
    """The non-dominated points of a set (maximisation), as a set of tuples."""
    pts = {tuple(float(x) for x in p) for p in points}
    return {p for p in pts
            if not any(all(a >= b for a, b in zip(q, p)) and q != p for q in pts)}


def brute_front(run_dir: Path, sentinel: float = -2.0) -> set[tuple[float, ...]]:
    """A run's front from its evaluations alone: best vector per design, then non-dominated."""
    best: dict[str, np.ndarray] = {}
    for _, key, _, rewards, *_ in eval_rows(run_dir):
        v = np.array([sentinel if r is None else r for r in json.loads(rewards)], dtype=float)
        best[key] = np.maximum(best[key], v) if key in best else v
    return brute_nd(best.values())


def as_set(arr) -> set[tuple[float, ...]]:
    return {tuple(float(x) for x in p) for p in np.asarray(arr, dtype=float)}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 2 algorithms x 2 seeds mock experiment, its metrics and its written results."""
    root = tmp_path_factory.mktemp("compare") / "exp"
    exp = Experiment.create(root, tiny_spec())
    calls = []
    exp.run(lambda k, n, algo, seed, done: calls.append((k, n, algo, seed, done)))
    res = compute_metrics(exp)
    paths = write_results(exp, res, plots=True)
    return exp, res, paths, calls


# ------------------------------------------------------------------ combos

def test_registered_combos_resolve_to_their_tasks():
    expected = {"design-height": ("design", "height"), "flat-design": ("flat", "design"),
                "flat-spin": ("flat", "spin"), "flat-lowpower": ("flat", "lowpower"),
                "wall-jump": ("wall", "jump"), "flat-jump-spin": ("flat", "jump", "spin")}
    for name, tasks in expected.items():
        assert (resolve_combo(name).name, resolve_combo(name).tasks) == (name, tasks)
        assert resolve_combo(f"  {name} ") == resolve_combo(name)
        # the mock evaluator takes registered names too
        assert resolve_combo(name, known_tasks=False).tasks == tasks
    for name, combo in COMBOS.items():  # every registered combo names registered tasks
        assert all(t in TASKS for t in combo.tasks), (name, combo)


def test_ad_hoc_combo_is_named_after_its_tasks():
    def named(text, **kw):
        c = resolve_combo(text, **kw)
        return c.name, c.tasks
    assert named("flat,gap") == ("flat-gap", ("flat", "gap"))
    assert named(" flat , gap ,jump") == ("flat-gap-jump", ("flat", "gap", "jump"))
    assert named("design,height,") == ("design-height", ("design", "height"))
    assert named("m1,m2,m3,m4", known_tasks=False) == ("m1-m2-m3-m4", ("m1", "m2", "m3", "m4"))


def test_unknown_combo_names_the_registered_ones():
    with pytest.raises(UnknownComboError) as info:
        resolve_combo("flat-desing")
    msg = str(info.value)
    assert "flat-desing" in msg
    for name in COMBOS:
        assert name in msg
    assert "comma" in msg  # and says that task lists work too


def test_unknown_task_in_a_task_list_names_the_known_tasks():
    with pytest.raises(UnknownTaskError) as info:
        resolve_combo("flat,nope")
    msg = str(info.value)
    assert "nope" in msg
    for t in ("flat", "design", "height", "jump"):
        assert t in msg


@pytest.mark.parametrize("text, fragment", [("flat,flat", "twice"), ("flat,", "at least two")])
def test_bad_task_lists(text, fragment):
    with pytest.raises(UnknownComboError, match=fragment):
        resolve_combo(text)


def test_register_combo_refuses_to_redefine_a_name():
    register_combo("flat-design", ("flat", "design"))  # the same definition again: fine
    with pytest.raises(ValueError, match="already registered as flat,design"):
        register_combo("flat-design", ("flat", "jump"))
    assert COMBOS["flat-design"].tasks == ("flat", "design")


# ------------------------------------------------------------------ the plan

def test_the_paper_combo_skips_dweights_for_three_objectives_with_a_reason():
    spec = tiny_spec(combo="flat-jump-spin", tasks=["flat", "jump", "spin"],
                     algos=["moghs", "dweights", "random"])
    skipped = spec.skipped()
    assert list(skipped) == ["dweights"]
    assert "two objectives" in skipped["dweights"]
    assert all(a != "dweights" for a, _ in spec.planned())
    spec.validate()  # the rest is runnable
    # the rule is the combination's, not the algorithm's: three other objectives run it
    other = tiny_spec(tasks=["mock_a", "mock_b", "mock_c"], algos=["moghs", "dweights", "random"],
                      episodes=30)
    assert other.skipped() == {}


def test_an_algorithm_that_does_not_fit_is_skipped_with_its_own_reason():
    spec = tiny_spec(tasks=["mock_a", "mock_b"], algos=["ghs", "random"])
    assert list(spec.skipped()) == ["ghs"] and "one objective" in spec.skipped()["ghs"]
    two = tiny_spec(algos=["moghs", "dweights", "random"])
    assert two.skipped() == {}
    assert ("dweights", 0) in two.planned()
    only = tiny_spec(tasks=["mock_a", "mock_b"], algos=["ghs"])
    with pytest.raises(ConfigError, match="nothing to run.*one objective"):
        only.validate()


def test_planned_order_is_seed_major():
    spec = tiny_spec(algos=["moghs", "dweights", "random"], seeds=[3, 5, 4])
    assert spec.planned() == [("moghs", 3), ("dweights", 3), ("random", 3),
                              ("moghs", 5), ("dweights", 5), ("random", 5),
                              ("moghs", 4), ("dweights", 4), ("random", 4)]


def test_experiment_runs_in_planned_order(finished):
    exp, _, _, calls = finished
    plan = exp.spec.planned()
    assert [(k, n, a, s, d) for k, n, a, s, d in calls] == [
        (k, len(plan), a, s, 0) for k, (a, s) in enumerate(plan)]


def test_algorithm_settings_go_only_to_algorithms_that_have_them():
    spec = tiny_spec(algos=["random", "moghs"])
    assert spec.settings("random", 0).algo_overrides == {}  # random has no learning settings
    assert spec.settings("moghs", 1).algo_overrides == TINY
    s = spec.settings("moghs", 1)
    assert (s.algo, s.tasks, s.seed, s.episodes, s.evaluator) == ("moghs", ["mock_a", "mock_b"], 1,
                                                                  EPISODES, "mock")
    with pytest.raises(ConfigError, match="no algorithm of random has the setting .*opt_iter"):
        tiny_spec(algos=["random"]).validate()


@pytest.mark.parametrize("changes, error, fragment", [
    ({"episodes": 0}, ConfigError, "episodes must be at least 1"),
    ({"tasks": ["mock_a"]}, ConfigError, "at least two tasks, got mock_a"),
    ({"tasks": ["mock_a", "mock_a"]}, ConfigError, "named twice"),
    ({"seeds": []}, ConfigError, "at least one seed"),
    ({"algos": []}, ConfigError, "at least one algorithm"),
    ({"algos": ["moghs", "moghs"]}, ConfigError, "named twice"),
    ({"algos": ["moghs", "nope"]}, UnknownAlgorithmError, "known algorithms"),
    ({"algo_overrides": {"no_such_field": 1}}, ConfigError, "no_such_field"),
])
def test_spec_validation(changes, error, fragment):
    with pytest.raises(error, match=fragment):
        tiny_spec(**changes).validate()


# ------------------------------------------------------------------ experiment directories

def test_create_refuses_an_existing_experiment(finished):
    exp, *_ = finished
    with pytest.raises(ExperimentError, match="already holds an experiment") as info:
        Experiment.create(exp.root, tiny_spec())
    assert f"moghs compare --resume {exp.root}" in str(info.value)


def test_extend_adds_algorithms_and_seeds_after_the_existing_ones(tmp_path):
    exp = Experiment.create(tmp_path / "e", tiny_spec(algos=["random"], seeds=[0], algo_overrides={}))
    assert exp.extend(["random"], [0]) == ""  # nothing new: the plan stays
    assert exp.extend(["moghs", "random", "moghs"], [2, 0, 1]) == "algorithms moghs and seeds 2, 1"
    assert exp.spec.algos == ["random", "moghs"] and exp.spec.seeds == [0, 2, 1]
    again = Experiment.open(exp.root)  # written: a later --resume plans the same runs
    assert again.spec == exp.spec
    assert again.spec.planned() == [("random", 0), ("moghs", 0), ("random", 2), ("moghs", 2),
                                    ("random", 1), ("moghs", 1)]
    assert not list(exp.root.glob("*.tmp"))


def test_extend_with_an_unknown_algorithm_leaves_the_plan(tmp_path):
    exp = Experiment.create(tmp_path / "e", tiny_spec())
    before = (exp.root / "compare.json").read_text()
    with pytest.raises(UnknownAlgorithmError):
        exp.extend(["nope"], [])
    assert (exp.root / "compare.json").read_text() == before
    assert exp.spec == Experiment.open(exp.root).spec


def test_create_refuses_a_non_empty_directory_or_a_file(tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ExperimentError, match="not an empty directory"):
        Experiment.create(tmp_path / "busy", tiny_spec())
    assert sorted(p.name for p in (tmp_path / "busy").iterdir()) == ["notes.txt"]
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ExperimentError, match="not an empty directory"):
        Experiment.create(tmp_path / "afile", tiny_spec())
    # an empty directory is fine, and so is a new one; an invalid spec creates nothing
    (tmp_path / "empty").mkdir()
    Experiment.create(tmp_path / "empty", tiny_spec())
    assert (tmp_path / "empty" / "compare.json").is_file()
    with pytest.raises(ConfigError):
        Experiment.create(tmp_path / "never", tiny_spec(episodes=0))
    assert not (tmp_path / "never").exists()


def test_open_refuses_a_non_experiment_directory(tmp_path, finished):
    with pytest.raises(ExperimentError) as info:
        Experiment.open(tmp_path)
    assert str(info.value) == f"{tmp_path} is not an experiment directory (no compare.json)"
    # a run directory is not an experiment either
    exp, *_ = finished
    with pytest.raises(ExperimentError, match="not an experiment directory"):
        Experiment.open(exp.run_dir("moghs", 0))
    (tmp_path / "compare.json").write_text("{not json")
    with pytest.raises(ExperimentError, match="not readable by this version"):
        Experiment.open(tmp_path)
    (tmp_path / "compare.json").write_text(json.dumps({"combo": "x", "unknown_field": 1}))
    with pytest.raises(ExperimentError, match="not readable by this version"):
        Experiment.open(tmp_path)


def test_open_reads_back_the_spec(finished):
    exp, *_ = finished
    again = Experiment.open(exp.root)
    assert again.spec == exp.spec
    assert [(a, s, d) for a, s, _, d in again.status()] == [
        (a, s, EPISODES) for a, s in exp.spec.planned()]


def test_metrics_of_an_experiment_without_runs(tmp_path):
    exp = Experiment.create(tmp_path / "e", tiny_spec())
    with pytest.raises(ExperimentError, match="no run has started yet"):
        compute_metrics(exp)


# ------------------------------------------------------------------ metrics of a finished experiment

def test_reference_front_is_the_nd_union_of_the_run_fronts(finished):
    exp, res, *_ = finished
    fronts = {}
    for algo, seed in exp.spec.planned():
        run_dir = exp.run_dir(algo, seed)
        front = read_run(run_dir).front
        # the stored front equals one rebuilt from the evaluations alone, as a set without copies
        assert as_set(front) == brute_front(run_dir)
        assert len(as_set(front)) == len(front)
        fronts[(algo, seed)] = front
    union = set().union(*(as_set(f) for f in fronts.values()))
    reference = res.reference_front
    assert as_set(reference) == brute_nd(union)
    assert len(as_set(reference)) == len(reference)  # no copies
    assert res.reference_point.tolist() == [0.0, 0.0]
    assert len(reference) >= 2  # a non-trivial front for the checks below


def test_each_run_scores_its_front_against_the_reference(finished):
    exp, res, *_ = finished
    reference = res.reference_front
    assert [(r.algo, r.seed) for r in res.runs] == exp.spec.planned()
    for r in res.runs:
        s = read_run(exp.root / r.run)
        assert r.run == f"runs/{r.algo}-s{r.seed}"
        assert r.episodes_done == EPISODES and r.complete is True
        assert r.front_size == len(s.front) == len(r.front)
        assert as_set(r.front) == as_set(s.front)
        expected = M.front_metrics(s.front, reference)
        for k in (*METRIC_NAMES, "hv_min_ref"):
            assert r.metric(k) == pytest.approx(expected[k], rel=1e-12, abs=1e-12), (r.run, k)
        assert r.compute_s == pytest.approx(s.compute_s)
        # a run whose front is part of the reference has GD 0
        if as_set(s.front) <= as_set(reference):
            assert r.gd == pytest.approx(0.0, abs=1e-12)
    assert res.incomplete == [] and res.missing == () and not res.preliminary
    assert res.skipped == {}


def test_summary_is_mean_and_sample_std_over_seeds(finished):
    exp, res, *_ = finished
    assert list(res.summary) == exp.spec.algos
    for algo, summ in res.summary.items():
        mine = [r for r in res.runs if r.algo == algo]
        assert summ.runs == len(mine) == len(exp.spec.seeds)
        for k in (*METRIC_NAMES, "hv_min_ref", "compute_s"):
            vals = np.array([getattr(r, k) for r in mine], dtype=float)
            st = summ.compute_s if k == "compute_s" else summ.stats[k]
            assert st.n == len(vals)
            assert st.mean == pytest.approx(np.mean(vals), rel=1e-12, abs=1e-15), (algo, k)
            assert st.std == pytest.approx(np.std(vals, ddof=1), rel=1e-12, abs=1e-15), (algo, k)
            assert st.min == vals.min() and st.max == vals.max()


def test_best_picks_the_right_algorithm(finished):
    _, res, *_ = finished
    summary = res.summary
    for k in (*METRIC_NAMES, "hv_min_ref"):
        means = {a: summary[a].stats[k].mean for a in summary}
        want = max(means, key=means.get) if k.startswith("hv") else min(means, key=means.get)
        assert res.best[k] == want, (k, means)


def test_hv_curves_rise_to_the_final_hypervolume(finished):
    exp, res, *_ = finished
    curves = res.hv_curves
    assert set(curves) == set(exp.spec.algos)
    for r in res.runs:
        curve = curves[r.algo][r.seed]
        assert len(curve) == r.episodes_done == EPISODES
        assert (np.diff(curve) >= -1e-12).all(), curve
        assert curve[-1] == pytest.approx(r.hv, rel=1e-12)
        # the first point is the hypervolume of the first evaluation alone
        first = json.loads(eval_rows(exp.root / r.run)[0][3])
        assert curve[0] == pytest.approx(M.hypervolume([first]), rel=1e-12)


def test_results_files_are_written_and_consistent(finished):
    exp, res, paths, _ = finished
    root = exp.root
    names = {p.relative_to(root).as_posix() for p in paths}
    assert {"metrics.json", "table.md", "table.csv", "plots/front.png", "plots/hypervolume.png"} <= names
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    on_disk = json.loads((root / "metrics.json").read_text())
    assert on_disk == res.to_json()  # what compute_metrics returned
    # and it reads back into the same result: every field, and the same table
    back = MetricsResult.from_json(on_disk)
    assert back.to_json() == on_disk
    assert [f.name for f in dataclasses.fields(back)] == [f.name for f in dataclasses.fields(res)]
    for f in dataclasses.fields(res):
        a, b = getattr(back, f.name), getattr(res, f.name)
        if f.name == "runs":
            assert [x.as_dict() for x in a] == [x.as_dict() for x in b]
        elif f.name == "hv_curves":
            assert {k: {s: c.tolist() for s, c in v.items()} for k, v in a.items()} == \
                {k: {s: c.tolist() for s, c in v.items()} for k, v in b.items()}
        elif isinstance(b, np.ndarray):
            assert a.shape == b.shape and (a == b).all(), f.name
        else:
            assert a == b, f.name
    assert MetricsResult.read(root / "metrics.json").to_json() == on_disk
    assert list(on_disk) == ["combo", "objectives", "episodes", "seeds", "preset", "evaluator",
                             "current_world_version", "world_versions", "upto", "skipped", "reference_point", "reference_rule",
                             "reference_front", "runs", "summary", "best", "incomplete", "missing",
                             "hv_curves"]

    with (root / "table.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["algorithm"] for r in rows] == list(on_disk["summary"])
    for row in rows:
        summ = on_disk["summary"][row["algorithm"]]
        assert int(row["runs"]) == summ["runs"]
        for k in (*METRIC_NAMES, "hv_min_ref"):
            for stat in ("mean", "std", "min", "max"):
                assert float(row[f"{k}_{stat}"]) == summ[k][stat], (row["algorithm"], k, stat)
        assert float(row["compute_s_mean"]) == summ["compute_s"]["mean"]

    md = (root / "table.md").read_text()
    assert md == table_markdown(MetricsResult.from_json(on_disk))
    assert md.startswith("# mock_a-mock_b: mock_a, mock_b")
    # the mock evaluator has no planner, so no planner preset is named
    assert f"seeds 0, 1, mock evaluator. Reference set: {len(res.reference_front)} designs" in md
    assert "planner preset" not in md
    assert "Preliminary" not in md
    assert on_disk["reference_rule"] in md
    for algo, summ in on_disk["summary"].items():
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {algo} | "))
        assert f"| {algo} | {summ['runs']} |" in line
        if on_disk["best"]["hv"] == algo:
            assert line.split("|")[3].strip().startswith("**")
        else:
            assert "**" not in line.split("|")[3]
    for r in on_disk["runs"]:
        assert f"| {r['run']} | {r['episodes_done']} | {r['front_size']} |" in md


# ------------------------------------------------------------------ resume

def test_interrupted_experiment_resumes_without_repeating_or_losing_work(tmp_path, capsys, finished):
    from moghs.cli.main import main
    reference_exp = finished[0]
    root = tmp_path / "exp"
    exp = Experiment.create(root, tiny_spec())
    plan = exp.spec.planned()

    def stop_in_second_run(k, n, algo, seed, done):
        if k == 1:
            def progress(p):
                if p.episode == 2:
                    raise KeyboardInterrupt
            return progress
        return None

    with pytest.raises(KeyboardInterrupt):
        exp.run(stop_in_second_run)
    first = exp.run_dir(*plan[0])
    first_rows = eval_rows(first)
    first_bytes = (first / "run.sqlite").read_bytes()
    assert [r[0] for r in first_rows] == list(range(EPISODES))
    assert [d for *_, d in exp.status()] == [EPISODES, 2, 0, 0]

    # the partial results say what is missing
    partial = compute_metrics(exp)
    assert partial.incomplete == [f"runs/{plan[1][0]}-s{plan[1][1]}"]
    assert list(partial.missing) == [f"{a}-s{s}" for a, s in plan[2:]]
    assert partial.preliminary and "Preliminary" in table_markdown(partial)
    missing = ", ".join(f"{a}-s{s}" for a, s in plan[2:])
    assert (f"**Preliminary**: incomplete runs runs/{plan[1][0]}-s{plan[1][1]}; "
            f"not started {missing}.") in table_markdown(partial)

    # complete_only (moghs metrics --complete-only): the run still going is set aside and named,
    # and moves neither a mean nor the reference front: the one complete run is then its own R
    going = f"{plan[1][0]}-s{plan[1][1]}"
    done = compute_metrics(exp, complete_only=True)
    assert [r.run for r in done.runs] == [f"runs/{plan[0][0]}-s{plan[0][1]}"]
    assert done.left_out == (going,) and done.incomplete == []
    assert list(done.missing) == [f"{a}-s{s}" for a, s in plan[2:]]
    assert done.runs[0].gd == 0.0 and done.runs[0].igd == 0.0
    assert partial.left_out == () and "left out" not in table_markdown(partial)
    assert (f"**Preliminary**: unfinished runs left out {going}; not started {missing}."
            in table_markdown(done))
    assert MetricsResult.from_json(done.to_json()).left_out == (going,)
    assert "left_out" not in partial.to_json()  # other files keep their layout

    # a second interruption, this time before the third run starts (its directory exists, empty)
    def stop_before_third(k, n, algo, seed, done):
        if k == 2:
            raise KeyboardInterrupt
        return None

    with pytest.raises(KeyboardInterrupt):
        Experiment.open(root).run(stop_before_third)
    assert [d for *_, d in exp.status()] == [EPISODES, EPISODES, 0, 0]
    assert (first / "run.sqlite").read_bytes() == first_bytes
    partial = compute_metrics(exp)  # a created but never started run counts as incomplete
    third = f"runs/{plan[2][0]}-s{plan[2][1]}"
    assert partial.incomplete == [third]
    assert list(partial.missing) == [f"{a}-s{s}" for a, s in plan[3:]]
    # only what applies is said: no "not started -" once every run has started
    started = dataclasses.replace(partial, missing=())
    assert started.preliminary_note == f"incomplete runs {third}"
    assert f"**Preliminary**: incomplete runs {third}.\n" in table_markdown(started)
    (empty,) = [r for r in partial.runs if r.run == third]
    assert empty.episodes_done == 0 and empty.front_size == 0 and empty.front.shape == (0, 2)
    assert empty.hv == 0.0 and empty.gd == math.inf
    # metrics.json stays strict JSON (no Infinity) for browsers and other readers
    write_results(exp, partial, plots=False)

    def no_constants(name):
        raise AssertionError(f"metrics.json holds the non-JSON constant {name}")

    strict = json.loads((root / "metrics.json").read_text(), parse_constant=no_constants)
    (empty_json,) = [r for r in strict["runs"] if r["run"] == third]
    assert empty_json["gd"] is None and empty_json["hv"] == 0.0
    # null reads back as inf, so the table of the file is the table of the computation
    back = MetricsResult.from_json(strict)
    (empty_back,) = [r for r in back.runs if r.run == third]
    assert empty_back.gd == math.inf and empty_back.front.shape == (0, 2)
    assert table_markdown(back) == table_markdown(partial)

    code = main(["compare", "--resume", str(root), "--quiet"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "(resumed)" in err and f"[1/{len(plan)}] {plan[0][0]} seed {plan[0][1]}: complete" in err
    assert (root / "table.md").is_file() and (root / "metrics.json").is_file()

    for algo, seed in plan:
        rows = eval_rows(exp.run_dir(algo, seed))
        # exactly one evaluation per episode: none repeated, none lost
        assert [r[0] for r in rows] == list(range(EPISODES)), (algo, seed)
        # and the same evaluations an uninterrupted experiment made
        assert rows == eval_rows(reference_exp.run_dir(algo, seed)), (algo, seed)
    assert eval_rows(first) == first_rows
    res = json.loads((root / "metrics.json").read_text())
    assert res["incomplete"] == [] and res["missing"] == []
    assert res["reference_front"] == finished[1].reference_front.tolist()


# ------------------------------------------------------------------ identity of run settings

def _settings(**changes) -> SearchSettings:
    base = dict(algo="moghs", tasks=["mock_a", "mock_b"], episodes=3, seed=0, evaluator="mock",
                algo_overrides={"opt_iter": 1, "torch_threads": 1}, workers=1)
    base.update(changes)
    return SearchSettings(**base)


@pytest.mark.parametrize("changes, field", [
    ({"episodes": 4}, "episodes"),
    ({"seed": 1}, "seed"),
    ({"algo": "random", "algo_overrides": {}}, "algo"),
    ({"tasks": ["mock_b", "mock_a"]}, "tasks"),
    ({"preset": "tiny"}, "preset"),
    ({"planner_overrides": {"samples": 8}}, "planner_overrides"),
    ({"evaluator": "tasks", "tasks": ["design", "height"]}, "evaluator"),
    ({"algo_overrides": {"opt_iter": 2, "torch_threads": 1}}, "algo_overrides"),
])
def test_open_or_create_refuses_a_run_with_other_identity_settings(tmp_path, changes, field):
    path = tmp_path / "run"
    open_or_create(path, _settings()).close()
    with pytest.raises(RunError, match=rf"holds a different run \(.*{field}: ") as info:
        open_or_create(path, _settings(**changes))
    assert str(path) in str(info.value)
    store = RunStore.open(path)  # the run is untouched
    try:
        assert store.settings == _settings().to_json()
    finally:
        store.close()


def test_open_or_create_accepts_other_execution_settings(tmp_path):
    path = tmp_path / "run"
    open_or_create(path, _settings()).close()
    faster = _settings(workers=8, algo_overrides={"opt_iter": 1, "torch_threads": 4},
                       checkpoint_every=5)
    store = open_or_create(path, faster)
    try:
        assert store.path == path
        assert store.settings == _settings().to_json()  # the stored settings are kept
    finally:
        store.close()
    assert identity(faster) == identity(_settings())
    assert identity(_settings(algo_overrides={"opt_iter": 1})) == identity(_settings())


def test_open_or_create_new_and_refused_directories(tmp_path):
    store = open_or_create(tmp_path / "new" / "run", _settings())
    store.close()
    assert (tmp_path / "new" / "run" / "run.sqlite").is_file()
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x.txt").write_text("x")
    with pytest.raises(RunError, match="not an empty directory"):
        open_or_create(tmp_path / "busy", _settings())
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "run.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(RunError, match="not a readable run database"):
        open_or_create(tmp_path / "broken", _settings())


def test_spec_round_trips_through_compare_json(finished):
    exp, *_ = finished
    data = json.loads((exp.root / "compare.json").read_text())
    assert data == dataclasses.asdict(exp.spec)
    assert CompareSpec(**data) == exp.spec


def test_a_run_held_by_another_process_is_skipped_then_waited_for(tmp_path):
    """Two `moghs compare --resume` processes can share one experiment: runs are locked."""
    import subprocess
    import sys
    import textwrap

    from moghs.experiments.store import RunBusyError
    spec = CompareSpec(combo="mock_a-mock_b", tasks=["mock_a", "mock_b"], algos=["random"],
                       seeds=[0, 1], episodes=4, evaluator="mock")
    exp = Experiment.create(tmp_path / "exp", spec)
    held = exp.run_dir("random", 0)
    store = open_or_create(held, spec.settings("random", 0))
    store.lock()
    # another process sees the run as busy, and `moghs resume` says so in one line
    code = textwrap.dedent(f"""
        from moghs.experiments.store import RunStore, RunBusyError
        s = RunStore.open({str(held)!r})
        try:
            s.lock()
        except RunBusyError as exc:
            print("busy:", exc)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert f"busy: {held} is being run by another process" in out.stdout, out.stderr
    cli = subprocess.run([sys.executable, "-m", "moghs.cli.main", "resume", str(held), "--quiet"],
                         capture_output=True, text=True, timeout=60)
    assert cli.returncode == 2 and "being run by another process" in cli.stderr

    order = []

    def on_start(k, n, algo, seed, done):
        order.append(("start", seed))
        return None

    def on_wait(algo, seed, path):
        order.append(("wait", seed))
        store.close()  # the "other process" lets go; the waiting run then finishes here

    Experiment.open(exp.root).run(on_start, on_wait)
    assert order == [("start", 1), ("wait", 0), ("start", 0)]
    assert [d for *_, d in exp.status()] == [4, 4]
    with pytest.raises(RunBusyError):
        held_again = open_or_create(held, spec.settings("random", 0))
        held_again.lock()
        other = open_or_create(held, spec.settings("random", 0))
        try:
            other.lock()
        finally:
            other.close()
            held_again.close()


def test_equal_budget_cut_uses_only_the_first_k_episodes(finished):
    """`upto=k`: each run's front is that of its first k evaluations; R is their union."""
    exp, full, _, _ = finished
    k = max(1, exp.spec.episodes // 2)
    cut = compute_metrics(exp, upto=k)
    assert cut.upto == k and cut.episodes == k and cut.incomplete == []
    fronts = []
    for r in cut.runs:
        rows = [row for row in eval_rows(exp.root / r.run) if row[0] < k]
        best: dict[str, np.ndarray] = {}
        for _, key, _, rewards, *_ in rows:
            v = np.array([-2.0 if x is None else x for x in json.loads(rewards)], dtype=float)
            best[key] = np.maximum(best[key], v) if key in best else v
        front = brute_nd(best.values())
        assert as_set(r.front) == front
        assert r.episodes_done == k
        fronts.append(front)
    assert as_set(cut.reference_front) == brute_nd(set().union(*fronts))
    for r in cut.runs:
        assert r.hv == pytest.approx(M.hypervolume(r.front))
        assert r.hv <= next(f.hv for f in full.runs if f.run == r.run) + 1e-12
    paths = write_results(exp, cut, plots=False)
    assert all(p.parent == exp.root / f"upto-{k}" for p in paths)
    assert f"{k} episodes per run (each run cut at this budget)" in (exp.root / f"upto-{k}" / "table.md").read_text()
    with pytest.raises(ExperimentError):
        compute_metrics(exp, upto=exp.spec.episodes + 1)


def test_complete_only_with_no_complete_run_says_so(tmp_path):
    exp = Experiment.create(tmp_path / "exp", tiny_spec())

    def stop_in_first_run(k, n, algo, seed, done):
        def progress(p):
            if p.episode == 2:
                raise KeyboardInterrupt
        return progress

    with pytest.raises(KeyboardInterrupt):
        exp.run(stop_in_first_run)
    algo, seed = exp.spec.planned()[0]
    with pytest.raises(ExperimentError, match=f"no run is complete yet \\({algo}-s{seed} still going\\)"):
        compute_metrics(exp, complete_only=True)
    assert len(compute_metrics(exp).runs) == 1  # without it the partial run is counted
