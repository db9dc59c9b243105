"""Where the work of evaluations runs: this machine's cores, or a Ray cluster.

An executor runs *units* of evaluation work and hands back futures
(:class:`concurrent.futures.Future`). A unit is one planner task of one design,
a :class:`moghs.tasks.evaluate.PlannerJob` (what a :class:`TaskPool` worker runs
today), or, for the mock evaluator, which has no planner tasks, one whole
evaluation. The caller keeps the rest of a design's evaluation: deriving it,
presimulating it and scoring its design-only objectives take milliseconds,
where one planner task takes seconds to minutes.

Why a unit is a planner task and not a whole design: the objectives of one
design are independent (the paper plans "MPC in parallel for each task"), so
on a cluster they can run on different nodes at once, each reserving only the
cores it plans with; a node that dies costs the planning of one objective, not
of the design; and ``moghs evaluate``, a search on this machine and a search on
a cluster all score a design by the same code (:func:`moghs.tasks.evaluate_design`
with a pool).

Every unit has a key, ``(run, episode, slot, unit)``: the run (its directory),
the episode and the design's slot in that episode's batch, and the task's name
(``*`` for a whole evaluation). Submitting a key that is in flight or done
returns the future it already has, so a unit is never started twice by this
driver and its result is handed on once; whatever the cluster does underneath
(Ray re-runs a unit whose worker process or node died, up to ``max_retries``
times; this machine's executor re-runs one whose worker process died, in a fresh
process pool) ends in that one future. The run loop then commits each design's
outcome once, under (episode, slot), and a resumed run reuses what is committed
(moghs.search.run). Planning is deterministic on one kind of CPU, so a re-run
unit gives what the first run of it would have given; on a cluster of mixed CPU
types it may differ in the last digits, as a resume on another machine may.

:class:`LocalExecutor` is the default and needs nothing installed beyond
moghs. :class:`RayExecutor` needs the optional Ray extra (``pip install
'moghs[ray]'``), imported only when it is chosen, and a running cluster: it
joins one and never starts one, since a cluster started by a search would die
with it, and fails with one line saying how to start one.
"""

from __future__ import annotations

import concurrent.futures as futures
from concurrent.futures.process import BrokenProcessPool
import contextlib
import dataclasses
import logging
import os
import socket
import threading
import time
from typing import Any, Callable, Iterator

from moghs.errors import MoghsError

EXECUTORS = ("local", "ray")
WHOLE = "*"  # the unit name of a whole evaluation (the mock evaluator's)
RAY_EXTRA = "pip install 'moghs[ray]'"
START_HINT = ("start one with `ray start --head` (and `ray start --address HEAD_IP:6379` on each "
              "other machine), then pass --ray-address 127.0.0.1:6379 (or auto on a machine of "
              "the cluster)")

Key = tuple[str, int, int, str]  # (run, episode, slot, unit)
RETRY_PAUSE = 0.5  # seconds before a unit whose worker process died runs again here


class ExecutorError(MoghsError, RuntimeError):
    """An executor that cannot be used as asked (Ray missing, no cluster), or work that the
    cluster lost beyond its retries."""


@dataclasses.dataclass(frozen=True)
class ExecutorConfig:
    """How a search runs its evaluations (``--executor``, ``--ray-address``). Not part of a
    run's identity: a run started on a cluster can be continued on this machine, and back.

    ``max_retries``: how many times a unit runs again when its worker process dies (on
    this machine, in a fresh process pool) or its node does (on Ray; Ray's own default is
    3); past that the search stops with one line and stays resumable.
    """
    kind: str = "local"
    ray_address: str = "auto"
    max_retries: int = 3

    def __post_init__(self):
        from moghs.config import ConfigError
        if self.kind not in EXECUTORS:
            raise ConfigError(f"unknown executor '{self.kind}'; known: {', '.join(EXECUTORS)}")
        if not isinstance(self.ray_address, str) or not self.ray_address.strip():
            raise ConfigError(f"the Ray address must be HOST:PORT or auto, got {self.ray_address!r}")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) \
                or self.max_retries < 0:
            raise ConfigError(f"max_retries must be a whole number, 0 or more, got "
                              f"{self.max_retries!r}")


def make_executor(config: ExecutorConfig | None = None, workers: int = 0) -> "Executor":
    """The executor ``config`` asks for; ``workers`` is the local executor's process count
    (0: all cores). A Ray executor joins its cluster here, so a missing cluster fails before
    any work."""
    config = config or ExecutorConfig()
    if config.kind == "ray":
        return RayExecutor(config.ray_address, config.max_retries)
    return LocalExecutor(workers, config.max_retries)


class Executor:
    """Runs keyed units and hands back their futures; subclasses say where.

    The ledger of keys is what makes :meth:`submit` idempotent. It keeps each run's
    latest episode only (a run moves to episode e + 1 after committing every slot of
    episode e), so it holds one batch of results per run, not a whole search's.
    """

    kind = "?"

    def __init__(self):
        self._ledger: dict[Key, futures.Future] = {}
        self._latest: dict[str, int] = {}
        self._guard = threading.Lock()
        self._interrupted = False
        self.turns: Turns | None = None  # set when several runs share this executor (compare)

    # -- what subclasses provide --------------------------------------------
    def _start(self, key: Key, fn: Callable, args: tuple, num_cpus: int) -> futures.Future:
        raise NotImplementedError

    def cpus(self) -> int:
        """The cores that units can run on at once."""
        raise NotImplementedError

    def unit_threads(self, planner_threads: int, units: int) -> int | None:
        """The planner threads (and reserved cores) of each of ``units`` planner tasks in
        flight, or None where the caller shares out the cores itself (this machine)."""
        return None

    def close(self) -> None:
        pass

    # -- the keyed interface --------------------------------------------------
    def submit(self, key: Key, fn: Callable, *args, num_cpus: int = 1) -> futures.Future:
        """``fn(*args)`` as a unit of work under ``key`` (reserving ``num_cpus`` cores);
        the same future again for a key already submitted, unless that one failed."""
        run, episode = key[0], key[1]
        with self._guard:
            if self._interrupted:
                return _failed(KeyboardInterrupt())
            known = self._ledger.get(key)
            if known is not None and not (known.done() and (
                    known.cancelled() or known.exception() is not None)):
                return known
            if episode > self._latest.get(run, -1):
                self._latest[run] = episode
                for old in [k for k in self._ledger if k[0] == run and k[1] < episode]:
                    del self._ledger[old]
            fut = self._start(key, fn, args, max(1, int(num_cpus)))
            self._ledger[key] = fut
            return fut

    def bind(self, run: str, episode: int, slot: int, threads: int | None = None) -> "BoundPool":
        """A pool for one design's planner tasks (what :func:`moghs.tasks.evaluate_design`
        takes as ``pool``): each job becomes the unit (run, episode, slot, task name)."""
        return BoundPool(self, run, episode, slot, threads)

    def interrupt(self) -> None:
        """Stop: every unit not finished fails with KeyboardInterrupt in the threads that
        wait for it (a compare driving several runs stops them all this way), and so does
        every later submission."""
        with self._guard:
            self._interrupted = True
            pending = [f for f in self._ledger.values() if not f.done()]
        self._stop(pending)

    def _stop(self, pending: list[futures.Future]) -> None:
        for fut in pending:  # this executor's own futures: failed at once
            _end(fut, exc=KeyboardInterrupt())

    def clear_interrupt(self) -> None:
        """Take submissions again after :meth:`interrupt` (once the runs it stopped are)."""
        with self._guard:
            self._interrupted = False

    def driving(self, torch_threads: int = 0):
        """Held around one run's episode loop: its turn at the driver's own work where several
        runs share this executor (:class:`Turns`), nothing otherwise."""
        return self.turns.turn(torch_threads) if self.turns else contextlib.nullcontext()

    def waiting(self):
        """Held while a run waits for its units: the other runs take their turns meanwhile."""
        return self.turns.away() if self.turns else contextlib.nullcontext()


class BoundPool:
    """One design's view of an executor: ``submit(run_planner_job, job)`` as a process pool
    has it, keyed by the job's task name, with the threads the executor gives each unit."""

    def __init__(self, executor: Executor, run: str, episode: int, slot: int,
                 threads: int | None):
        self.executor, self.run, self.episode, self.slot = executor, run, episode, slot
        self.threads = threads

    def submit(self, fn: Callable, job) -> futures.Future:
        if self.threads is not None:
            job = job._replace(threads=self.threads)
        return self.executor.submit((self.run, self.episode, self.slot, job.name), fn, job,
                                    num_cpus=job.threads)


def _failed(exc: BaseException) -> futures.Future:
    fut: futures.Future = futures.Future()
    fut.set_exception(exc)
    return fut


def _end(fut: futures.Future, value: Any = None, exc: BaseException | None = None) -> None:
    """End a unit's future with ``exc``, or else ``value``, unless it has ended already: an
    interrupt fails the units in flight at once, before their pool or cluster answers."""
    with contextlib.suppress(futures.InvalidStateError):
        if exc is not None:
            fut.set_exception(exc)
        else:
            fut.set_result(value)


# -- this machine -------------------------------------------------------------
@dataclasses.dataclass(eq=False)
class _Try:
    """One try of a unit in one process pool (:class:`LocalExecutor`)."""
    out: futures.Future  # the unit's future, the one the ledger holds
    key: Key
    fn: Callable
    args: tuple
    died: int  # how many earlier tries lost their worker process
    pool: Any = None


class LocalExecutor(Executor):
    """Worker processes on this machine (a :class:`moghs.tasks.evaluate.TaskPool`, started at
    the first unit and kept for the run), as searches always ran. A whole evaluation (the
    mock's) runs in the calling thread: it takes microseconds, less than a process hop.

    A worker process that dies (killed, or by the system when memory runs out) breaks the
    process pool and fails every unit in it, as a node lost from a cluster would. As Ray
    does there, each of those units runs again, in a fresh pool, up to ``max_retries``
    times; planning is deterministic, so a unit run again gives what it would have given,
    and the run goes on as if nothing happened. Past its retries a unit fails the search
    with one line, and the run stays resumable. A unit that raises is a bug or a bad input
    and is not run again."""

    kind = "local"

    def __init__(self, workers: int = 0, max_retries: int = 3):
        super().__init__()
        from moghs.tasks.evaluate import TaskPool
        self.workers = workers if workers > 0 else (os.cpu_count() or 1)
        self.max_retries = max_retries
        self._pool = TaskPool(self.workers)
        self._closed = False
        self._open: set[_Try] = set()  # tries sent to a pool and not yet over
        self._tries = threading.Lock()  # not _guard, which submit holds as it starts a unit

    def _start(self, key, fn, args, num_cpus):
        out: futures.Future = futures.Future()
        if key[3] == WHOLE:
            try:
                out.set_result(fn(*args))
            except Exception as exc:  # noqa: BLE001 - handed to whoever waits, as a pool does
                out.set_exception(exc)
            return out
        self._attempt(_Try(out, key, fn, args, 0))
        return out

    def _attempt(self, t: _Try) -> None:
        """Send a try to the current pool."""
        try:
            t.pool = self._pool.executor()
        except RuntimeError:  # closed meanwhile; no one else knows of this try yet
            t.out.cancel()
            return
        with self._tries:
            self._open.add(t)
        try:
            inner = t.pool.submit(t.fn, *t.args)
        except BrokenProcessPool:  # a worker died while none of ours ran
            if self._claim(t):
                self._again(t)
            return
        except RuntimeError:  # closed meanwhile
            if self._claim(t):
                t.out.cancel()
            return
        inner.add_done_callback(lambda done: self._settle(t, done))

    def _claim(self, t: _Try) -> bool:
        """True for the one caller that may end an open try (its pool's callback, or the
        sweep of :meth:`_later`), which is then no longer open."""
        with self._tries:
            if t not in self._open:
                return False
            self._open.remove(t)
            return True

    def _settle(self, t: _Try, done: futures.Future) -> None:
        if not self._claim(t) or t.out.done():  # swept, or interrupted meanwhile
            return
        if done.cancelled():  # the pool was shut down before the unit started
            t.out.cancel()
            return
        exc = done.exception()
        if isinstance(exc, BrokenProcessPool):
            self._again(t)
            return
        if exc is not None:
            _end(t.out, exc=exc)
        else:
            _end(t.out, done.result())

    def _again(self, t: _Try) -> None:
        """After a lost worker: the unit once more, in a fresh pool, unless it is out of
        retries or the executor is stopping."""
        self._pool.replace(t.pool)
        died = t.died + 1
        if died > self.max_retries:
            run, episode, slot, unit = t.key
            _end(t.out, exc=ExecutorError(
                f"a worker process died {died} times running the evaluation of episode "
                f"{episode}, slot {slot} ({unit}): killed, or out of memory? What was "
                f"committed is intact: continue with `moghs resume {run}`"))
            return
        # from a thread of its own: this may be the dying pool's own thread, which must not
        # wait for a new pool's processes to start
        threading.Thread(target=self._later,
                         args=(t.pool, _Try(t.out, t.key, t.fn, t.args, died)),
                         daemon=True, name=f"moghs-retry-e{t.key[1]}s{t.key[2]}").start()

    def _later(self, lost: Any, t: _Try) -> None:
        # Ctrl-C reaches every process of the terminal's group: the workers die of it as the
        # search begins to close. A moment's wait lets the close come first, so that closing
        # does not wait for a unit started again in a fresh pool.
        time.sleep(RETRY_PAUSE)
        # A unit submitted while the pool broke can be lost by the pool without ever
        # failing (Python's pool fails the units it knows of, then forgets them all): by now
        # every unit of that pool has failed or is such a one, which runs again too.
        with self._tries:
            orphans = [o for o in self._open if o.pool is lost]
        for o in orphans:
            if self._claim(o):
                self._again(o)
        if self._interrupted or self._closed:
            _end(t.out, exc=KeyboardInterrupt())
            return
        self._attempt(t)

    def cpus(self) -> int:
        return self.workers

    def close(self) -> None:
        self._closed = True
        self._pool.close()


# -- a Ray cluster -----------------------------------------------------------
def import_ray():
    """The ``ray`` module, or one line saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ExecutorError(f"the Ray executor needs Ray, which is not installed here: "
                            f"{RAY_EXTRA}") from None
    return ray


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _bootstrap(address: str) -> tuple[str, int] | None:
    """(host, port) that ``ray.init(address)`` will dial, or None where Ray would find no
    cluster; Ray's own resolution (RAY_ADDRESS, the last cluster started on this machine,
    127.0.0.1 meaning this machine's address), so that the check dials what Ray dials."""
    text = address.split("://", 1)[1] if "://" in address else address
    try:
        from ray._private import services
        resolved = services.canonicalize_bootstrap_address(text)
    except (ConnectionError, ValueError):
        return None
    except Exception:  # noqa: BLE001 - a Ray without this helper: dial what was given
        resolved = None if text in ("auto", "local") else text
    if resolved is None:
        return None
    host, _, port = resolved.rpartition(":")
    try:
        return host.strip("[]"), int(port)
    except ValueError:
        raise ExecutorError(f"--ray-address {address}: expected HOST:PORT or auto") from None


def _reachable(host: str, port: int, timeout: float = 5.0) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def connect_ray(address: str = "auto"):
    """Join the Ray cluster at ``address`` (``auto``: the one this machine belongs to); the
    ``ray`` module. Fails with one line when there is none: an unreachable address would
    otherwise make ``ray.init`` retry for ever."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    where = _bootstrap(address)
    if where is None:
        raise ExecutorError(f"no Ray cluster found (--ray-address {address}): {START_HINT}")
    if not _reachable(*where):
        raise ExecutorError(f"no Ray cluster answers at {where[0]}:{where[1]} (--ray-address "
                            f"{address}): {START_HINT}")
    try:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False,
                 namespace="moghs")
    except Exception as exc:  # noqa: BLE001 - every way of failing to join is one line here
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        if type(exc).__name__ == "AuthenticationError":
            first += (" (token authentication: copy ~/.ray/auth_token from the head node, "
                      "`ray get-auth-token` prints it)")
        raise ExecutorError(f"cannot join the Ray cluster at {address}: {first}") from None
    return ray


class RayExecutor(Executor):
    """Units as Ray tasks on a running cluster: ``num_cpus`` = the unit's planner threads
    (what it reserves on its node), ``max_retries`` re-runs of a unit whose worker process
    or node died. A unit that raises is a bug or a bad design input and is not re-run
    (``retry_exceptions`` off): it fails the search with its own traceback, as it would on
    this machine.

    Results travel back inline (a planner task's result is its reward and the planned
    inputs, kilobytes), so they live with this driver and not on the node that made them:
    a node that dies after finishing a unit loses nothing.
    """

    kind = "ray"

    def __init__(self, address: str = "auto", max_retries: int = 3):
        super().__init__()
        self.address, self.max_retries = address, max_retries
        ray = import_ray()
        self._joined = not ray.is_initialized()  # leave a connection made by the caller open
        self.ray = connect_ray(address)
        if self.cpus() < 1:  # every unit would wait for ever
            self.close()
            raise ExecutorError(f"the Ray cluster at {address} has no CPUs to run evaluations "
                                "on: add a node with `ray start --address HEAD_IP:6379` (a head "
                                "started with --num-cpus 0 runs none itself)")
        # one Ray function per unit function, made once: a worker then imports only that
        # function's module (moghs.tasks.evaluate for planner tasks, not torch's search layer)
        self._remotes: dict[Callable, Any] = {}
        self._refs: dict[Key, Any] = {}

    def _start(self, key, fn, args, num_cpus):
        run, episode, slot, unit = key
        label = f"moghs {os.path.basename(run) or run} e{episode} s{slot} {unit}"
        import inspect
        if not inspect.isfunction(fn):  # a builtin, a partial, a bound method: through _invoke
            fn, args = _invoke, (fn, *args)
        remote = self._remotes.get(fn)
        if remote is None:
            remote = self._remotes[fn] = self.ray.remote(fn)
        ref = remote.options(num_cpus=num_cpus, max_retries=self.max_retries,
                             retry_exceptions=False, name=label).remote(*args)
        self._refs = {k: r for k, r in self._refs.items() if k in self._ledger}
        self._refs[key] = ref
        out: futures.Future = futures.Future()
        ref.future().add_done_callback(lambda f: _settle(out, f, key, self.max_retries))
        return out

    def cpus(self) -> int:
        return int(self.ray.cluster_resources().get("CPU", 0))

    def largest_node(self) -> int:
        """The most CPUs of one live node: a unit cannot reserve more (it would never start)."""
        sizes = [n.get("Resources", {}).get("CPU", 0) for n in self.ray.nodes() if n.get("Alive")]
        return int(max(sizes, default=0))

    def unit_threads(self, planner_threads: int, units: int) -> int:
        """The planner's ``threads`` where set, else the cluster's CPUs shared out among the
        units in flight; never more than the largest node has (nor fewer than one)."""
        share = planner_threads if planner_threads > 0 else self.cpus() // max(1, units)
        return max(1, min(share, self.largest_node() or 1))

    def _stop(self, pending: list[futures.Future]) -> None:
        super()._stop(pending)  # this executor's own futures (see _settle)
        for ref in list(self._refs.values()):
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._joined and self.ray.is_initialized():
            self.ray.shutdown()


def _invoke(fn: Callable, *args) -> Any:
    """The Ray task of a unit whose callable Ray cannot wrap itself (a builtin, a partial)."""
    return fn(*args)


def _settle(out: futures.Future, done: futures.Future, key: Key, retries: int) -> None:
    """Hand a Ray task's end on to the unit's future: the value; the unit's own exception
    (a bug keeps its traceback); or, where the cluster lost the unit beyond its retries,
    one line that says which unit and that the run is intact."""
    if out.done():  # interrupted meanwhile
        return
    try:
        value = done.result()
    except BaseException as exc:  # noqa: BLE001 - sorted below
        from ray import exceptions as rex
        if isinstance(exc, rex.RayTaskError):
            cause = getattr(exc, "cause", None)
            err: BaseException = cause if isinstance(cause, BaseException) else exc
        elif isinstance(exc, (rex.RayError, futures.CancelledError)):
            run, episode, slot, unit = key
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            err = ExecutorError(
                f"the cluster lost the evaluation of episode {episode}, slot {slot} ({unit}) "
                f"after {retries} retries ({type(exc).__name__}: {first}); what was committed "
                f"is intact: continue with `moghs resume {run}`")
        else:
            err = exc
        _end(out, exc=err)
        return
    _end(out, value)


# -- several runs from one process ---------------------------------------------
class Turns:
    """Several runs driven at once from one process (``moghs compare --executor ray``) take
    turns at the driver's own work, proposing designs, learning and writing their stores,
    and wait for the cluster side by side.

    Why turns and not free threads: torch's random generator and its thread count are one
    per process, and the learning algorithms draw from that generator (seeded when the
    algorithm is built, kept in its checkpoints) and set that count for their whole loop,
    so free threads would draw each other's numbers and learn with each other's counts;
    and the driver's Python work holds the interpreter lock anyway, so taking turns costs
    nothing while the cluster works. A run that hands over its turn keeps its generator's
    state and gets it back, with its thread count, when its turn comes again: each run
    draws exactly the numbers it would draw alone.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._mine = threading.local()

    @contextlib.contextmanager
    def turn(self, torch_threads: int = 0) -> Iterator[None]:
        import torch
        cores = os.cpu_count() or 1
        self._lock.acquire()
        self._mine.threads = torch_threads if 0 < torch_threads <= cores else cores
        self._mine.held = True
        torch.set_num_threads(self._mine.threads)
        try:
            yield
        finally:
            self._mine.held = False
            self._lock.release()

    @contextlib.contextmanager
    def away(self) -> Iterator[None]:
        if not getattr(self._mine, "held", False):
            yield
            return
        import torch
        generator = torch.get_rng_state()
        self._mine.held = False
        self._lock.release()
        try:
            yield
        finally:
            self._lock.acquire()
            self._mine.held = True
            torch.set_rng_state(generator)
            torch.set_num_threads(self._mine.threads)


def unit_key(run: str, episode: int, slot: int, unit: str = WHOLE) -> Key:
    return (str(run), int(episode), int(slot), str(unit))


def gather(executor: Executor, keys: list[Key], fn: Callable, args: list[tuple],
           on_done: Callable[[int, Any], None] | None = None, num_cpus: int = 1) -> list:
    """Run ``fn(*args[i])`` under ``keys[i]`` for every i and wait (letting other runs take
    their turns); ``on_done(i, value)`` as each finishes, in finishing order; the values in
    the order given. The first failure stops the wait and is raised."""
    running: dict[futures.Future, int] = {}
    for i, (key, a) in enumerate(zip(keys, args)):
        running[executor.submit(key, fn, *a, num_cpus=num_cpus)] = i
    out: list[Any] = [None] * len(keys)
    with executor.waiting():
        for fut in futures.as_completed(running):
            i = running[fut]
            out[i] = fut.result()
            if on_done is not None:
                on_done(i, out[i])
    return out


__all__ = ["EXECUTORS", "ExecutorConfig", "ExecutorError", "Executor", "LocalExecutor",
           "RayExecutor", "BoundPool", "Turns", "make_executor", "connect_ray", "import_ray",
           "ray_available", "unit_key", "gather", "WHOLE", "Key"]
