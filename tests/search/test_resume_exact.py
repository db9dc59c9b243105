"""Exact resume after SIGKILL, with learning on and long enough to matter.

The repro of the issue (moghs, design,height, mock, 60 episodes, seed 7, opt_iter=3,
num_samples=4): killed and resumed, the evaluations used to differ from episode 52-54
on, because a resumed run knew only the design states on evaluated paths and met the
others by other routes (other node orders, other float sums in the heuristic). The
default suite checks that cause directly (every state a restored run knows has the
uninterrupted run's derivation and features), SIGKILLs a batched MOGHS run with a
learning thread, and replays the first half of each recorded fixture run; ``-m slow``
runs the 60-episode repro itself (about 160 s), ghs, two more seeds of each algorithm
and dweights (11 sub-runs, 66 episodes) on seed 1 too, the SIGKILLed forked slots and
the whole fixture (nsga2's SIGKILL resume is in test_nsga2.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from moghs.search import MemoryRecorder, SearchSettings, build, run_search

from sigkill import straight_and_killed  # tests/search/sigkill.py (pytest puts this folder on sys.path)

LEARNING = ["--set", "opt_iter=3", "--set", "num_samples=4", "--set", "torch_threads=1",
            "--workers", "1", "--mock"]
FIXTURE = Path(__file__).parent / "fixtures" / "episode_loop_v1.json"


def _args(algo: str, seed: int, episodes: int) -> list[str]:
    tasks = "design" if algo == "ghs" else "design,height"
    settings = (["--set", "pop_size=10", "--workers", "1", "--mock"] if algo == "nsga2"
                else LEARNING)  # nsga2 learns nothing; a small population makes generations
    return ["--algo", algo, "--tasks", tasks, "--episodes", str(episodes), "--seed", str(seed),
            *settings]


def _check(tmp_path, algo, seed, episodes=60, kills=(13, 29, 41, 52)):
    straight, resumed, landed = straight_and_killed(_args(algo, seed, episodes), tmp_path,
                                                    list(kills))
    assert landed == len(kills)
    assert len(straight) == episodes
    first = next((a[0] for a, b in zip(straight, resumed) if a != b), None)
    assert first is None, f"{algo} seed {seed}: resumed run differs from episode {first}"
    assert resumed == straight


@pytest.mark.slow  # 162 s of the default suite's 19 min on a fresh clone (21 December); its cause is
# checked directly by test_a_restored_run_knows_every_design_state_by_the_uninterrupted_run_s_route
def test_the_seed_7_repro_resumes_exactly(tmp_path):
    _check(tmp_path, "moghs", 7)


@pytest.mark.slow  # about 85 s; GHS resumes through the same LearningAlgorithm code as MOGHS,
# and the default suite checks its restored states directly (the test after the fixture's)
def test_sigkill_resume_is_exact_for_ghs(tmp_path):
    _check(tmp_path, "ghs", 3)


@pytest.mark.slow  # about 90 s on a loaded 2-core machine; tests/search/test_batch.py stops and
# resumes batched runs in-process at every slot boundary within the default suite
def test_sigkill_resume_is_exact_for_a_batched_run(tmp_path):
    """``--batch 3``: killed at three points (a kill can land inside a batch, between the
    commits of its slots), resumed each time, the run equals the straight one row for row."""
    args = [*_args("moghs", 5, 16), "--batch", "3"]
    straight, resumed, landed = straight_and_killed(args, tmp_path, [4, 8, 12])
    assert landed == 3
    assert len(straight) == 16 * 3
    assert resumed == straight


# Forked slots' SIGKILL run (77 s of the default suite on 21 December) is slow: their
# stop-and-resume is checked in-process in tests/search/test_forked.py. The learning
# thread, which a SIGKILL can stop in the middle of a step, stays in the default suite.
@pytest.mark.parametrize("mode", ["overlap_learning=true",
                                  pytest.param("design_workers=2", marks=pytest.mark.slow)])
def test_sigkill_resume_is_exact_with_overlapped_learning_or_forked_slots(tmp_path, mode):
    """Killed while a learning thread runs beside the next episode, or while forked slots
    design: the resumed run equals the straight one row for row."""
    args = [*_args("moghs", 5, 8), "--batch", "3", "--set", mode]
    straight, resumed, landed = straight_and_killed(args, tmp_path, [3, 6])
    assert landed == 2
    assert len(straight) == 8 * 3
    assert resumed == straight


@pytest.mark.slow
@pytest.mark.parametrize("algo, seed", [(a, s) for a in ("moghs", "ghs", "dweights", "nsga2")
                                        for s in (0, 11)] + [("dweights", 1)])
def test_sigkill_resume_is_exact_on_more_seeds(tmp_path, algo, seed):
    _check(tmp_path, algo, seed, episodes=66 if algo == "dweights" else 60,
           kills=(7, 19, 33, 47, 58))


def _fixture_run(name: str, episodes: int | None) -> list:
    """The first ``episodes`` (None: all) of one recorded run of the fixture, as its
    evaluations (in a worker process)."""
    data = json.loads(FIXTURE.read_text())
    case = data["runs"][name]
    overrides = {} if name == "random" else dict(data["overrides"])
    s = SearchSettings(evaluator="mock", workers=1, algo_overrides=overrides, **case["settings"])
    algo, evaluator = build(s)
    rec = MemoryRecorder()
    try:
        run_search(algo, evaluator, rec, stop_after=episodes)
    finally:
        evaluator.close()
    return [[e.episode, e.key, list(e.rules), list(e.seeds), e.outcome.rewards]
            for e in rec.evaluations()]


def _check_fixture(half: bool) -> None:
    """The fixture's runs (with ``half``: their first halves, every run still stopping
    part-way through its ε schedule, and dweights after its first sub-run) in two spawned
    processes: a fresh interpreter each, as a search's own process is, so nothing of this
    one's state can make them pass."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    data = json.loads(FIXTURE.read_text())
    names = list(data["runs"])
    stops = [data["runs"][n]["settings"]["episodes"] // 2 if half else None for n in names]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        for name, stop, got in zip(names, stops, pool.map(_fixture_run, names, stops)):
            want = [e for e in data["runs"][name]["evaluations"] if stop is None or e[0] < stop]
            assert len(got) == len(want), name
            assert got == want, name


def test_the_episode_loop_reproduces_the_first_half_of_its_recorded_fixture():
    """Short mock runs recorded with the loop as it was before the seam change (and before
    batched episodes): the same seeds must still give the same designs and rewards. The
    default suite runs the first half of each (57 s of CPU against 137 s for the whole)."""
    _check_fixture(half=True)


@pytest.mark.slow  # 132 s of the default suite's 19 min (21 December); the half above stays
def test_the_episode_loop_reproduces_its_recorded_fixture():
    _check_fixture(half=False)


@pytest.mark.parametrize("algo", ["moghs", "ghs"])
def test_a_restored_run_knows_every_design_state_by_the_uninterrupted_run_s_route(algo):
    """The cause of the seed-7 divergence, checked directly: after a restore, every state the
    uninterrupted run knew at that episode has the same first derivation, so the same graph
    (node order) and bit-identical features, not only the states on evaluated paths."""
    import numpy as np

    tasks = ["design"] if algo == "ghs" else ["design", "height"]
    s = SearchSettings(algo=algo, tasks=tasks, episodes=12, seed=7, evaluator="mock", workers=1,
                       algo_overrides={"opt_iter": 2, "num_samples": 4, "torch_threads": 1})
    straight, ev = build(s)
    recorder = MemoryRecorder()
    run_search(straight, ev, recorder, stop_after=9)
    known = dict(straight.space._derivation)
    assert len(known) > 100  # far more than the states on the nine evaluated paths
    resumed, ev = build(s)
    from moghs.search.run import restore
    from moghs.search.pareto import ParetoArchive
    assert restore(resumed, recorder, ParetoArchive(len(tasks)), -2.0) == 9
    for key, rules in known.items():
        assert resumed.space.derivation(key) == rules, key
    for key in list(known)[::7]:
        a = straight.encoder.encode_uncached(straight.space.graph(key))
        b = resumed.encoder.encode_uncached(resumed.space.graph(key))
        assert all(np.array_equal(x, y) for x, y in zip(a, b)), key
