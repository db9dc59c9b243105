"""The Ray executor on a real two-node cluster on this machine (``ray.cluster_utils.Cluster``:
a head and a second node, each its own raylet, started and stopped here).

Skipped where Ray is not installed (it is the optional extra ``moghs[ray]``). One cluster
serves the module (starting one costs seconds); the test that removes a node adds a third
of its own. What is checked: a design scored on the cluster scores as on this machine; a
B = 4 search on it makes the evaluations of the same search on this machine, each handed
to the store once, also when a worker process is SIGKILLed while it plans and a whole
node is removed while it plans (Ray re-runs the unit elsewhere); a driver SIGKILLed and
resumed continues exactly; compare drives its runs at once, each as it would run alone;
no Ray process outlives the cluster.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

from ray.cluster_utils import Cluster  # noqa: E402

from moghs.control.config import planner_preset  # noqa: E402
from moghs.search.executors import ExecutorError, RayExecutor, connect_ray  # noqa: E402
from moghs.tasks import evaluate_design  # noqa: E402

from moghs.grammar.examples import README_DESIGNS  # noqa: E402

# a planner task long enough to be killed in the middle of (a second or so), short enough
# for CI's two cores
PLANNER = planner_preset("tiny", {"episode_len": 48})
TASKS = ["flat", "frozen", "design"]
SEEDS = [5, 6, 7]
RAY_SERVICES = ("raylet", "gcs_server")


def _ray_processes(root: psutil.Process) -> list[psutil.Process]:
    """The Ray services and workers below ``root`` (this test process)."""
    out = []
    for p in root.children(recursive=True):
        try:
            line = " ".join(p.cmdline())
        except psutil.Error:
            continue
        if any(s in line for s in RAY_SERVICES) or "default_worker.py" in line \
                or line.startswith("ray::"):
            out.append(p)
    return out


class LoopbackCluster:
    """A head node (1 CPU) and a second node (2 CPUs) on this machine, and a Ray executor
    joined to it by the address a user would type (127.0.0.1:PORT)."""

    def __init__(self):
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        self.cluster = Cluster(initialize_head=True,
                               head_node_args={"num_cpus": 1, "include_dashboard": False})
        self.second = self.cluster.add_node(num_cpus=2)
        self.cluster.wait_for_nodes()
        self.address = "127.0.0.1:" + self.cluster.address.rsplit(":", 1)[1]
        self.executor = RayExecutor(self.address)
        self.down = False

    def raylet_pid(self, node) -> int:
        return node.all_processes["raylet"][0].process.pid

    def shutdown(self) -> list[psutil.Process]:
        """Stop everything; the Ray processes still alive 20 s later (none, we hope)."""
        if self.down:
            return []
        me = psutil.Process()
        started = _ray_processes(me)
        self.executor.close()
        self.cluster.shutdown()
        self.down = True
        _, alive = psutil.wait_procs(started, timeout=20)
        return [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.fixture(scope="module")
def cluster():
    c = LoopbackCluster()
    try:
        yield c
    finally:
        c.shutdown()


def _reference():
    return [r.reward for r in evaluate_design(README_DESIGNS["Flat"], TASKS, seed=SEEDS,
                                              planner=PLANNER, threads=1, parallel=False)]


@pytest.fixture(scope="module")
def reference():
    """The README Flat design scored on this machine, planner tasks one after the other."""
    return _reference()


def _on_cluster(executor, slot, run="run"):
    return [r.reward for r in evaluate_design(README_DESIGNS["Flat"], TASKS, seed=SEEDS,
                                              planner=PLANNER,
                                              pool=executor.bind(run, 0, slot, threads=1))]


def _workers_running(pattern: str, raylet: int | None = None) -> list[psutil.Process]:
    """Ray workers whose title says they run a unit matching ``pattern`` (Ray titles a busy
    worker ``ray::<task name>``), optionally only those of one node's raylet."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            title = " ".join(p.cmdline())
            if title.startswith("ray::moghs") and pattern in title and (
                    raylet is None or p.ppid() == raylet):
                out.append(p)
        except psutil.Error:
            continue
    return out


class Killer(threading.Thread):
    """Kills the first worker that runs a unit matching ``pattern``, once."""

    def __init__(self, pattern, raylet=None, action=None, timeout=240):
        super().__init__(daemon=True)
        self.pattern, self.raylet, self.timeout = pattern, raylet, timeout
        self.action = action or (lambda p: p.send_signal(signal.SIGKILL))
        self.killed: list[str] = []

    def run(self):
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline and not self.killed:
            for p in _workers_running(self.pattern, self.raylet):
                time.sleep(0.2)  # well inside the unit, not at its first line
                try:
                    title = " ".join(p.cmdline())
                except psutil.Error:
                    continue
                if self.pattern in title:
                    self.action(p)
                    self.killed.append(title)
                    return
            time.sleep(0.02)


def test_a_design_scored_on_the_cluster_scores_as_on_this_machine(cluster, reference):
    assert cluster.executor.cpus() == 3 and cluster.executor.largest_node() == 2
    assert _on_cluster(cluster.executor, 0) == reference


def test_a_worker_killed_mid_planning_is_rerun_and_its_result_handed_on_once(cluster,
                                                                             reference):
    killer = Killer("e0 s1 frozen")
    killer.start()
    got = _on_cluster(cluster.executor, 1)
    killer.join()
    assert killer.killed, "no worker was seen planning the frozen task"
    assert got == reference
    # the unit kept its one future: asking for it again gives that result, not a new run
    again = cluster.executor.submit(("run", 0, 1, "frozen"), None)
    assert again.done() and again.result().reward == reference[1]


def test_no_cluster_at_the_address_is_one_line_that_says_how_to_start_one(cluster):
    """(Checked in a fresh process: this one is joined to the module's cluster.)"""
    import socket
    import subprocess
    import sys
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = ("from moghs.search.executors import connect_ray\n"
            f"connect_ray('127.0.0.1:{port}')")
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert time.monotonic() - start < 60  # not Ray's endless retries
    last = proc.stderr.strip().splitlines()[-1]
    assert "ExecutorError: no Ray cluster answers at" in last
    assert "ray start --head" in last and "--ray-address 127.0.0.1:6379" in last
    assert connect_ray("auto") is ray  # joined already: nothing to do
    assert issubclass(ExecutorError, Exception)


# -- searches on the cluster ---------------------------------------------------------------
# B = 4 designs per episode, MOGHS learning (a few steps), the real evaluator with a small
# planner: flat (planned, one Ray task per design) and design (here, in the driver)
SEARCH = dict(algo="moghs", tasks=["flat", "design"], episodes=3, seed=2, preset="tiny",
              planner_overrides={"episode_len": 24}, batch=4, workers=1,
              algo_overrides=dict(num_samples=4, opt_iter=2, batch_size=8, depth=15,
                                  num_weights=3, torch_threads=1))


def _drive(path, executor=None, **algo_overrides):
    """A search driven into a run store as ``moghs search`` does; its evaluations as rows,
    and how many times each (episode, slot) was handed to the store."""
    from moghs.experiments.runs import drive
    from moghs.experiments.store import RunStore
    from moghs.search import SearchSettings
    settings = SearchSettings(**dict(SEARCH, algo_overrides={**SEARCH["algo_overrides"],
                                                             **algo_overrides}))
    store = RunStore.create(path, settings.to_json())
    commits: dict[tuple[int, int], int] = {}
    record = store.record_evaluation

    def counting(episode, slot, proposal, outcome):
        commits[episode, slot] = commits.get((episode, slot), 0) + 1
        record(episode, slot, proposal, outcome)

    store.record_evaluation = counting
    try:
        drive(store, settings, executor=executor)
        rows = [(e.episode, e.slot, e.key, e.rules, e.seeds, e.outcome.rewards)
                for e in store.evaluations()]
    finally:
        store.close()
    return rows, commits


@pytest.fixture(scope="module")
def local_search(tmp_path_factory):
    """The search on this machine (its worker pool): what every cluster run must equal."""
    rows, commits = _drive(tmp_path_factory.mktemp("local") / "run")
    assert len(rows) == SEARCH["episodes"] * SEARCH["batch"]
    return rows


def _check(rows, commits, local_search):
    assert rows == local_search
    assert sorted(commits) == [(e, s) for e, s, *_ in local_search]
    assert set(commits.values()) == {1}  # each evaluation handed to the store once


def test_a_batched_search_on_the_cluster_makes_the_local_evaluations(cluster, local_search,
                                                                      tmp_path):
    _check(*_drive(tmp_path / "run", cluster.executor), local_search)


def test_forked_design_slots_drive_the_cluster_as_they_drive_this_machine(cluster, tmp_path):
    """MOGHS's forked design workers (children of a Ray driver, which touch nothing of
    Ray) under the Ray executor: the evaluations of the same search on this machine."""
    local, _ = _drive(tmp_path / "local", design_workers=2)
    _check(*_drive(tmp_path / "ray", cluster.executor, design_workers=2), local)


def test_a_search_survives_a_worker_killed_and_a_node_removed(cluster, local_search,
                                                               tmp_path):
    """Episode 1: a worker is SIGKILLed while it plans; episode 2: a third node is removed
    while it plans. The run completes with the evaluations of the fault-free run."""
    third = cluster.cluster.add_node(num_cpus=2)
    cluster.cluster.wait_for_nodes()
    removed = threading.Event()

    def remove(_worker):
        cluster.cluster.remove_node(third, allow_graceful=False)
        removed.set()

    run = str(tmp_path / "run")
    kill = Killer(" e1 s")
    kill.start()
    unplug = Killer(" e2 s", raylet=cluster.raylet_pid(third), action=remove)
    unplug.start()
    rows, commits = _drive(run, cluster.executor)
    kill.join(), unplug.join()
    assert kill.killed and removed.is_set(), (kill.killed, removed.is_set())
    _check(rows, commits, local_search)


def test_a_killed_driver_resumed_on_the_cluster_continues_exactly(cluster, tmp_path):
    """``moghs search --executor ray`` SIGKILLed mid-run (mock evaluations, each a Ray task),
    continued by ``moghs resume RUN --executor ray``: the evaluations of an uninterrupted
    run on this machine, each once."""
    import subprocess

    from sigkill import ENV, _kill_at, evaluations, moghs
    args = ["--algo", "moghs", "--tasks", "design,height", "--episodes", "6", "--seed", "7",
            "--batch", "4", "--mock", "--workers", "1", "--set", "opt_iter=1",
            "--set", "num_samples=2", "--set", "batch_size=8", "--set", "depth=15",
            "--set", "torch_threads=1"]
    ray_args = ["--executor", "ray", "--ray-address", cluster.address]
    straight = subprocess.Popen(moghs("search", *args, "--out", str(tmp_path / "straight"),
                                      "--quiet"), env=ENV, stderr=subprocess.PIPE)
    run = tmp_path / "killed"
    proc = subprocess.Popen(moghs("search", *args, *ray_args, "--out", str(run), "--quiet"),
                            env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _kill_at(proc, run, 3, timeout=300), "the search ended before the kill"
    proc = subprocess.Popen(moghs("resume", str(run), *ray_args, "--quiet"), env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()
    _, err = straight.communicate(timeout=300)
    assert straight.returncode == 0, err.decode()
    assert evaluations(run) == evaluations(tmp_path / "straight")
    assert len(evaluations(run)) == 24


def test_compare_on_the_cluster_runs_every_run_at_once_and_each_as_alone(cluster, tmp_path):
    """Four runs (MOGHS learning, random) driven together from one process on the cluster:
    each run's evaluations are those of the same run driven alone on this machine."""
    from moghs.experiments.compare import CompareSpec, Experiment
    from sigkill import evaluations
    spec = dict(combo="design-height", tasks=["design", "height"], algos=["moghs", "random"],
                seeds=[0, 1], episodes=3, evaluator="mock", workers=1, batch=2,
                algo_overrides=dict(opt_iter=1, num_samples=2, batch_size=8, depth=15,
                                    torch_threads=1))
    together = Experiment.create(tmp_path / "together", CompareSpec(**spec))
    started, finished = {}, {}

    def on_start(k, n, algo, seed, done):
        started[algo, seed] = time.monotonic()

        def progress(p):
            if p.episode == p.total:
                finished[algo, seed] = time.monotonic()
        return progress

    together.run(on_start, executor=cluster.executor)
    alone = Experiment.create(tmp_path / "alone", CompareSpec(**spec))
    alone.run()
    assert sorted(started) == sorted(finished) == sorted(together.spec.planned())
    # at once: every run had started before the first of them finished
    assert max(started.values()) < min(finished.values())
    for algo, seed in together.spec.planned():
        rows = evaluations(together.run_dir(algo, seed))
        assert len(rows) == 6 and rows == evaluations(alone.run_dir(algo, seed)), (algo, seed)
    assert cluster.executor.turns is None


def test_shutdown_leaves_no_ray_process(cluster):
    assert _ray_processes(psutil.Process()), "the cluster's processes were not found"
    assert cluster.shutdown() == []
    assert not _ray_processes(psutil.Process())
