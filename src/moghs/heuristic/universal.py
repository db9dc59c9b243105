"""Heuristics built on the DiffPool network: MOGHS's V(d, w) and GHS's V(d).

* :class:`UniversalHeuristic` (spec search.md §4.2): input features
  ``[X(d), w]`` (w appended to every real node, F = encoder.num_features + m),
  m outputs. The scalar score of a design under w is ``w · V(d, w)``.
* :class:`ScalarHeuristic` (GHS, §3): the same network with one output and
  no weights appended (F = encoder.num_features).

Both accept designs as graphs or as ``(X, A)`` encodings (anything the
encoder returned). Batches are padded to their largest graph.

Learning-phase speed (§7): the M·N_w (design, weight) pairs of a step share
designs, so ``loss(encodings, weights, targets, index=idx)`` (or
``repeat=r``) pads the D distinct designs once and evaluates the
w-independent part of the first layer once per design (see
``GraphHeuristic.forward``); ``loss_grid`` builds the all-pairs form of §4.7
directly. Designs are padded in groups of similar size (``size_groups``), so
that a pool batch of 2- to 31-link states does not run level 1 on 31 rows
each: on one core that made a learning phase about 1.4 times faster
(benchmarks/search_overhead.py ``--padding``).

Threads: a learning step is compute-bound (about 5.4 GFLOP for 320 pairs of
~20 links). On a machine whose cores are shared with other busy processes,
torch's default OpenMP threads (spin-waiting) can slow it down many times
over; use ``torch.set_num_threads(1)`` there, or set
``OMP_WAIT_POLICY=PASSIVE`` before torch is imported.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from moghs.grammar.types import Graph

from .features import Encoding, FeatureEncoder, pad_batch, size_groups
from .network import GraphHeuristic

DesignLike = Graph | Encoding


def _as_tensor(a, device, dtype=torch.float32) -> Tensor:
    if isinstance(a, Tensor):
        return a.to(device=device, dtype=dtype)
    return torch.as_tensor(np.asarray(a), dtype=dtype, device=device)


class _Heuristic(nn.Module):
    def __init__(self, encoder: FeatureEncoder, net: GraphHeuristic):
        super().__init__()
        self.encoder = encoder
        self.net = net

    @property
    def device(self) -> torch.device:
        return next(self.net.parameters()).device

    def encodings(self, designs: Sequence[DesignLike]) -> list[Encoding]:
        """Encodings of graphs (cached by the encoder); encodings pass through."""
        enc = self.encoder.encode
        return [enc(d) if isinstance(d, Graph) else d for d in designs]

    def _padded(self, designs: Sequence[DesignLike]):
        x, adj, mask = pad_batch(self.encodings(designs))
        dev = self.device
        if dev.type != "cpu":
            x, adj, mask = x.to(dev), adj.to(dev), mask.to(dev)
        return x, adj, mask

    def _values(self, encs: list[Encoding], cond: Tensor | None, index: Tensor | None,
                repeat: int | None) -> Tensor:
        """The network's rows (as ``GraphHeuristic.forward``) with designs of similar size
        padded together (``size_groups``): level 1 runs per group, the rest once on all
        rows in their order. The values are those of one padded batch up to float rounding
        (the network is padding-invariant)."""
        r = 1 if repeat is None else repeat
        per_design = r if index is None else max(1, round(index.numel() / len(encs)))
        groups = size_groups([e[0].shape[0] for e in encs], per_design)
        if len(groups) <= 1:
            x, adj, mask = self._padded(encs)
            return self.net(x, adj, mask, cond=cond, index=index, repeat=repeat)
        group_of = np.empty(len(encs), dtype=np.int64)
        local = np.empty(len(encs), dtype=np.int64)
        for g, members in enumerate(groups):
            group_of[members] = g
            local[members] = np.arange(len(members))
        dev = self.device
        design = None if index is None else index.cpu().numpy()
        hs, adjs, rows = [], [], []
        for g, members in enumerate(groups):
            x, adj, mask = self._padded([encs[i] for i in members])
            if design is not None:
                sel = np.flatnonzero(group_of[design] == g)
                if sel.size == 0:
                    continue
                where = torch.as_tensor(sel, device=dev)
                h, a, _, _ = self.net.level1(
                    x, adj, mask, None if cond is None else cond[where],
                    index=torch.as_tensor(local[design[sel]], device=dev))
            else:
                sel = (members[:, None] * r + np.arange(r)).reshape(-1)
                where = torch.as_tensor(sel, device=dev)
                h, a, _, _ = self.net.level1(x, adj, mask, None if cond is None else cond[where],
                                             repeat=repeat)
            hs.append(h)
            adjs.append(a)
            rows.append(sel)
        order = np.concatenate(rows)
        back = torch.as_tensor(np.argsort(order, kind="stable"), device=dev)
        return self.net.upper(torch.cat(hs)[back], torch.cat(adjs)[back])

    def num_parameters(self) -> int:
        return self.net.num_parameters()


class UniversalHeuristic(_Heuristic):
    """V_θ(d, w) ∈ R^m for MOGHS.

    ``index`` arguments (optional, long [B]) let B (design, weight) pairs
    share D distinct designs: row b is design ``designs[index[b]]`` under
    ``weights[b]``. Without it, ``weights`` has one row per design, or is a
    single vector ``[m]`` shared by all designs (the design phase).
    """

    def __init__(self, encoder: FeatureEncoder, num_objectives: int, max_nodes: int = 80,
                 hidden: int = 64, factored: bool = True):
        if num_objectives < 1:
            raise ValueError("num_objectives must be at least 1")
        super().__init__(encoder, GraphHeuristic(encoder.num_features + num_objectives,
                                                 num_objectives, max_nodes, hidden))
        self.num_objectives = num_objectives
        # factored=False appends w to the padded node features literally
        # (reference path; same values up to rounding, slower for shared designs).
        self.factored = factored

    def _weights(self, weights, rows: int) -> Tensor:
        w = _as_tensor(weights, self.device)
        if w.dim() == 1:
            w = w.unsqueeze(0).expand(rows, -1)
        if w.shape != (rows, self.num_objectives):
            raise ValueError(f"weights must be [{rows}, {self.num_objectives}] or "
                             f"[{self.num_objectives}], got {tuple(w.shape)}")
        return w

    def forward(self, designs: Sequence[DesignLike], weights, index=None,
                repeat: int | None = None) -> Tensor:
        """Values ``[B, m]`` (with autograd).

        ``repeat = r``: each design r times in a row (B = D·r), the same as
        ``index = arange(D).repeat_interleave(r)`` but cheaper.
        """
        encs = self.encodings(designs)
        if index is not None and repeat is not None:
            raise ValueError("give index or repeat, not both")
        if index is not None:
            index = torch.as_tensor(index, dtype=torch.long, device=self.device)
            rows = index.numel()
        else:
            rows = len(encs) * (1 if repeat is None else repeat)
        w = self._weights(weights, rows)
        if self.factored:
            return self._values(encs, w, index, repeat)
        if index is not None:
            encs = [encs[i] for i in index.tolist()]
        elif repeat is not None:
            encs = [e for e in encs for _ in range(repeat)]
        x, adj, mask = pad_batch(encs, w.cpu().numpy())
        dev = self.device
        return self.net(x.to(dev), adj.to(dev), mask.to(dev))

    @torch.no_grad()
    def predict(self, designs: Sequence[DesignLike], weights, index=None,
                repeat: int | None = None) -> np.ndarray:
        """Values ``[B, m]`` as float32 numpy, without autograd."""
        if len(designs) == 0:
            return np.zeros((0, self.num_objectives), dtype=np.float32)
        return self.forward(designs, weights, index, repeat).cpu().numpy()

    def scores(self, designs: Sequence[DesignLike], weights, index=None,
               repeat: int | None = None) -> np.ndarray:
        """Scalarised values ``w · V(d, w)``, shape ``[B]``."""
        v = self.predict(designs, weights, index, repeat)
        w = np.asarray(weights.cpu() if isinstance(weights, Tensor) else weights, dtype=np.float32)
        return (v * w).sum(-1)

    def loss(self, designs: Sequence[DesignLike], weights, targets, index=None,
             repeat: int | None = None) -> Tensor:
        """Mean squared error between V(d, w) and the target vectors ``[B, m]``."""
        pred = self.forward(designs, weights, index, repeat)
        return F.mse_loss(pred, _as_tensor(targets, pred.device).reshape(pred.shape))

    def loss_grid(self, designs: Sequence[DesignLike], weights, targets) -> Tensor:
        """All-pairs loss of §4.7: D designs × W weights ``[W, m]``, targets ``[D, W, m]``.

        Row order of the pairs: design-major (design 0 with every weight, then design 1 …).
        """
        w = _as_tensor(weights, self.device)
        d, nw = len(designs), w.shape[0]
        return self.loss(designs, w.repeat(d, 1),
                         _as_tensor(targets, self.device).reshape(d * nw, -1), repeat=nw)

    def train_step(self, optimizer: torch.optim.Optimizer, designs, weights, targets,
                   index=None, repeat: int | None = None) -> float:
        """One optimiser step on the MSE loss; returns the loss value."""
        optimizer.zero_grad(set_to_none=True)
        loss = self.loss(designs, weights, targets, index, repeat)
        loss.backward()
        optimizer.step()
        return float(loss.detach())


class ScalarHeuristic(_Heuristic):
    """GHS's V_θ(d) ∈ R: one output, no preference weights (F = encoder.num_features)."""

    def __init__(self, encoder: FeatureEncoder, max_nodes: int = 80, hidden: int = 64):
        super().__init__(encoder, GraphHeuristic(encoder.num_features, 1, max_nodes, hidden))
        self.num_objectives = 1

    def forward(self, designs: Sequence[DesignLike], index=None) -> Tensor:
        """Values ``[B, 1]`` (with autograd)."""
        if index is not None:
            index = torch.as_tensor(index, dtype=torch.long, device=self.device)
        return self._values(self.encodings(designs), None, index, None)

    @torch.no_grad()
    def predict(self, designs: Sequence[DesignLike]) -> np.ndarray:
        """Values ``[B]`` as float32 numpy, without autograd."""
        if len(designs) == 0:
            return np.zeros((0,), dtype=np.float32)
        return self.forward(designs)[:, 0].cpu().numpy()

    def loss(self, designs: Sequence[DesignLike], targets) -> Tensor:
        pred = self.forward(designs)
        return F.mse_loss(pred, _as_tensor(targets, pred.device).reshape(pred.shape))

    def train_step(self, optimizer: torch.optim.Optimizer, designs, targets) -> float:
        optimizer.zero_grad(set_to_none=True)
        loss = self.loss(designs, targets)
        loss.backward()
        optimizer.step()
        return float(loss.detach())
