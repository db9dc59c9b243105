"""What the heuristic-learning algorithms (GHS, MOGHS) share: the network with its optimiser,
design encodings, the two ε schedules and the learning loop.

Kept apart from any one algorithm so that a new learning algorithm imports these
pieces, not another algorithm's private names (brax's one module per algorithm).
Torch's thread count is a process-wide setting, so it is not set here: the driver
applies an algorithm's ``torch_threads`` for the length of a run
(:func:`torch_threads`), and a library caller keeps its own.

Torch is imported where it is used, not with this module: importing the algorithms (to
list them in ``--help``, to read a run's settings in ``runs show``) would otherwise take
seconds of torch's import.
"""

from __future__ import annotations

import contextlib
import copy
import os
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from ..evaluator import EvalRequest
from ..schedule import epsilon
from .base import Algorithm, Proposal

if TYPE_CHECKING:
    import torch


class Learner:
    """A heuristic network and its Adam optimiser, checkpointed as tensors only."""

    def __init__(self, net, lr: float):
        import torch
        self.net = net
        self.opt = torch.optim.Adam(net.parameters(), lr=lr)

    def state(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load(self, st: dict) -> None:
        self.net.load_state_dict(st["net"])
        self.opt.load_state_dict(st["opt"])


@contextlib.contextmanager
def torch_threads(n: int):
    """Run a block with ``n`` torch threads (0 or more than the cores: all cores), then restore
    the caller's count."""
    import torch
    cores = os.cpu_count() or 1
    before = torch.get_num_threads()
    torch.set_num_threads(n if 0 < n <= cores else cores)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def encodings(space, encoder, keys):
    return [encoder.encode_key(k, space.graph) for k in keys]


def schedules(config, j: int) -> tuple[float, float]:
    """(ε, ε_sample) at episode ``j`` of the config's own episode budget."""
    c = config
    return (epsilon(j, c.episodes, c.eps_start, c.eps_end, c.eps_decay, c.eps_schedule),
            epsilon(j, c.episodes, c.eps_sample_start, c.eps_sample_end, c.eps_sample_decay,
                    c.eps_sample_schedule))


class LearningAlgorithm(Algorithm):
    """An algorithm with a heuristic network (``self.learner``) trained after each episode on
    states sampled from ``self.pool``; checkpoints hold the network, the optimiser and both
    RNG states. Subclasses supply :meth:`batch_inputs` and :meth:`inputs_loss`."""

    learner: Learner
    pool: list[str]
    _eps: tuple[float, float] = (1.0, 1.0)

    def state(self):
        import torch
        state = {"rng": self.rng.bit_generator.state, "learner": self.learner.state(),
                 "torch_rng": torch.get_rng_state()}
        if self.designs_ahead:  # the next episode's batch, designed before this checkpoint
            state["ahead"] = _ahead_state(getattr(self, "_ahead", None))
        return state

    def load_state(self, state):
        import torch
        self.rng.bit_generator.state = state["rng"]
        self.learner.load(state["learner"])
        torch.set_rng_state(state["torch_rng"])
        if self.overlaps_learning:  # a checkpoint is taken with the two nets alike
            self.designer.load_state_dict(self.learner.net.state_dict())
        self._ahead = _ahead_from(state.get("ahead"))

    def progress(self) -> dict:
        return {"eps": self._eps[0]}

    def batch_inputs(self, keys: list[str]):
        """What the loss on these pool states needs, drawn and looked up now (may draw from
        ``self.rng``): the part of a learning step that reads the search's state."""
        raise NotImplementedError

    def inputs_loss(self, inputs) -> torch.Tensor:
        """The training loss on :meth:`batch_inputs`' result; reads nothing else but the
        network, so that it may run beside the next design phase (``overlap_learning``)."""
        raise NotImplementedError

    def learning_batches(self) -> list:
        """The inputs of the ``opt_iter`` Adam steps of one learning phase: batches drawn
        uniformly from the pool, in the order (and with the draws) the steps always made."""
        c, pool = self.config, self.pool
        if not pool or c.opt_iter == 0:
            return []
        out = []
        for _ in range(c.opt_iter):
            n = min(len(pool), c.batch_size)
            idx = self.rng.choice(len(pool), size=n, replace=False)
            out.append(self.batch_inputs([pool[i] for i in idx]))
        return out

    def train(self, batches: list) -> float | None:
        """One Adam step per batch; the mean loss. Touches only the learner."""
        if not batches:
            return None
        net, opt = self.learner.net, self.learner.opt
        net.train()
        losses = []
        for inputs in batches:
            opt.zero_grad(set_to_none=True)  # before the forward pass: last step's grads freed
            loss = self.inputs_loss(inputs)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        return float(np.mean(losses))

    def learn(self) -> float | None:
        """``opt_iter`` Adam steps on batches drawn uniformly from the pool; the mean loss."""
        return self.train(self.learning_batches())

    # -- learning beside the next episode (``overlap_learning``) --------------------
    @property
    def overlaps_learning(self) -> bool:
        return bool(getattr(self.config, "overlap_learning", False))

    @property
    def designer(self):
        """The network the design phase asks: the learner's own, or with
        ``overlap_learning`` a copy that lags one learning phase behind it."""
        net = getattr(self, "_designer", None)
        if net is None:
            net = self.learner.net
            if self.overlaps_learning:  # the weights copied; the encoder and its cache shared
                shared = getattr(net, "encoder", None)
                net = self._designer = copy.deepcopy(net, {id(shared): shared})
                net.requires_grad_(False)
        return net

    def start_learning(self) -> None:
        """Draw the episode's learning batches here, then train on them in a thread while
        the driver designs and evaluates the next episode; the designer keeps the weights
        it had, so nothing the next episode does depends on how far the thread got."""
        self.finish_learning()
        batches = self.learning_batches()
        self._learning = _Background("moghs-learning", lambda: self.train(batches))

    def finish_learning(self) -> float | None:
        """Wait for the learning thread (if any); give the designer its weights; the loss."""
        pending = getattr(self, "_learning", None)
        if pending is None:
            return None
        self._learning = None
        loss = pending.join()
        self.designer.load_state_dict(self.learner.net.state_dict())
        return loss

    # -- designing the next episode beside this one's evaluation (``design_ahead``) ---------
    @property
    def designs_ahead(self) -> bool:
        return bool(getattr(self.config, "design_ahead", False))

    def design_batch(self, episode: int) -> list[Proposal]:
        """The design phase itself (what ``propose_batch`` runs when nothing was designed
        ahead); an algorithm that designs ahead implements it."""
        raise NotImplementedError

    def designed_ahead(self, episode: int) -> list[Proposal] | None:
        """The batch designed for ``episode`` during the episode before (or restored with the
        checkpoint that followed it), handed out once; None where there is none."""
        ahead, self._ahead = getattr(self, "_ahead", None), None
        if ahead is None or ahead[0] != episode:
            return None
        return ahead[1]

    def start_design_ahead(self, episode: int) -> None:
        """Design ``episode``'s batch in a thread while the driver evaluates the one before;
        the driver waits for it (:meth:`finish_design_ahead`) before it observes, so the
        design phase never sees the running episode's results or its learning, whatever
        the thread's timing, and a run stays a function of its seed."""
        self.finish_design_ahead()
        self._designing = (episode, _Background("moghs-design",
                                                lambda: self.design_batch(episode)))

    def finish_design_ahead(self) -> float:
        """Wait for the design thread (if any) and keep its batch for ``propose_batch``; the
        seconds it designed for (0.0 where none ran)."""
        pending = getattr(self, "_designing", None)
        if pending is None:
            return 0.0
        episode, work = pending
        self._designing = None
        self._ahead = (episode, work.join())
        return work.seconds


class _Background:
    """A call in a daemon thread, started at once: :meth:`join` waits for it and returns
    its value or raises its error; ``seconds`` is how long it ran."""

    def __init__(self, name: str, call):
        self._result: dict = {}
        self.seconds = 0.0

        def work():
            start = time.perf_counter()
            try:
                self._result["value"] = call()
            except BaseException as exc:  # noqa: BLE001 - re-raised by join
                self._result["error"] = exc
            self.seconds = time.perf_counter() - start

        self._thread = threading.Thread(target=work, name=name, daemon=True)
        self._thread.start()

    def join(self):
        self._thread.join()
        if "error" in self._result:
            raise self._result["error"]
        return self._result["value"]


def _ahead_state(ahead) -> dict | None:
    """A batch designed ahead as checkpoint data (plain values, see search/checkpoint.py)."""
    if ahead is None:
        return None
    episode, proposals = ahead
    return {"episode": episode,
            "proposals": [{"key": p.request.key, "rules": list(p.request.rules),
                           "seeds": list(p.request.seeds), "info": p.info, "path": list(p.path)}
                          for p in proposals]}


def _ahead_from(data) -> tuple[int, list[Proposal]] | None:
    if data is None:
        return None
    return int(data["episode"]), [
        Proposal(EvalRequest(p["key"], tuple(p["rules"]), tuple(p["seeds"])), p["info"],
                 list(p["path"])) for p in data["proposals"]]
