"""What the heuristic-learning algorithms (GHS, MOGHS) share: the network with its optimiser,
design encodings, the two ε schedules and the learning loop.

Kept apart from any one algorithm so that a new learning algorithm imports these
pieces, not another algorithm's private names (brax's one module per algorithm).
Torch's thread count is a process-wide setting, so it is not set here: the driver
applies an algorithm's ``torch_threads`` for the length of a run
(:func:`torch_threads`), and a library caller keeps its own.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np
import torch

from ..schedule import epsilon
from .base import Algorithm


class Learner:
    """A heuristic network and its Adam optimiser, checkpointed as tensors only."""

    def __init__(self, net, lr: float):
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
    RNG states. Subclasses supply :meth:`batch_loss`."""

    learner: Learner
    pool: list[str]
    _eps: tuple[float, float] = (1.0, 1.0)

    def state(self):
        return {"rng": self.rng.bit_generator.state, "learner": self.learner.state(),
                "torch_rng": torch.get_rng_state()}

    def load_state(self, state):
        self.rng.bit_generator.state = state["rng"]
        self.learner.load(state["learner"])
        torch.set_rng_state(state["torch_rng"])

    def progress(self) -> dict:
        return {"eps": self._eps[0]}

    def batch_loss(self, keys: list[str]) -> torch.Tensor:
        """The training loss on these pool states (may draw from ``self.rng``)."""
        raise NotImplementedError

    def learn(self) -> float | None:
        """``opt_iter`` Adam steps on batches drawn uniformly from the pool; the mean loss."""
        c, pool = self.config, self.pool
        if not pool or c.opt_iter == 0:
            return None
        net, opt = self.learner.net, self.learner.opt
        net.train()
        losses = []
        for _ in range(c.opt_iter):
            n = min(len(pool), c.batch_size)
            idx = self.rng.choice(len(pool), size=n, replace=False)
            opt.zero_grad(set_to_none=True)  # before the forward pass: last step's grads freed
            loss = self.batch_loss([pool[i] for i in idx])
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        return float(np.mean(losses))
