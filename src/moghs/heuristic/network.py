"""The DiffPool value network of GHS and MOGHS (spec search.md §3.3–§3.4).

Structure (RoboGrammar's ``Net.py``, ported to the modern PyG layer)::

    level 1 (N link nodes, self-loops added by hand, masked)
        assign: Block(F, 64, C1, final_lin)  -> S1 [B, N, C1]
        embed:  Block(F, 64, 64)             -> X1 [B, N, 192]
        dense_diff_pool(X1, A_orig, S1, mask) -> 20 clusters
    level 2 (C1 clusters, no self-loops, no mask)
        assign: Block(192, 64, C2, final_lin), embed: Block(192, 64, 64)
        dense_diff_pool -> 5 clusters
    level 3: Block(192, 64, 64)
    readout: mean over clusters -> Linear(192, 64) -> ReLU -> Linear(64, out)

``Block`` is three ``DenseSAGEConv`` layers with ReLU whose outputs are
concatenated (width 2·hid + out), optionally followed by ReLU(Linear). C1 =
ceil(0.25·max_nodes) = 20 and C2 = ceil(0.25·C1) = 5; ``max_nodes`` sets only
these, never the padding size (batches are padded to their largest graph).

``forward`` evaluates exactly these layers with less repeated work than
calling the PyG modules one after another: each level's row-normalised
adjacency is computed once, the two blocks of a level share the aggregate of
their common input, and level-1 layers skip PyG's per-layer mask product
(padding rows are never read by real rows and ``dense_diff_pool`` masks
them). ``forward_reference`` is the literal PyG composition; the two agree
to float rounding (tests), and both are padding-invariant.

Conditioning (MOGHS's V(d, w)): the network's input is ``[X, w]`` on every
real node. With self-loops every real node's neighbourhood mean of w is w
itself, so the first SAGE layer of both level-1 blocks splits into a
w-independent part, computed once per design, plus a per-pair bias
``(W_rel + W_root)·w``. ``forward(x, adj, mask, cond=w, index=idx)`` uses
this: ``x`` holds the D distinct designs without w, and row b of the output
is design ``idx[b]`` under weight ``w[b]`` (``repeat=r`` for design-major
grids). This saves about 5 % of the FLOPs of a learning step; the rest of
the network depends on w and runs on all pairs.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn import DenseSAGEConv, dense_diff_pool


def num_clusters(max_nodes: int) -> tuple[int, int]:
    c1 = math.ceil(0.25 * max_nodes)
    return c1, math.ceil(0.25 * c1)


def _add_self_loops(adj: Tensor) -> Tensor:
    adj = adj.clone()
    idx = torch.arange(adj.size(-1), device=adj.device)
    adj[..., idx, idx] = 1.0
    return adj


def _row_normalised(adj: Tensor) -> Tensor:
    """PyG's mean aggregation: adj / max(row sum, 1)."""
    return adj / adj.sum(dim=-1, keepdim=True).clamp(min=1)


def _two_linear(agg: Tensor, x: Tensor, w_rel: Tensor, w_root: Tensor, bias: Tensor | None) -> Tensor:
    """``agg @ w_rel^T + x @ w_root^T + bias`` as two fused GEMMs (no separate add pass)."""
    shape = x.shape[:-1]
    x2, a2 = x.reshape(-1, x.size(-1)), agg.reshape(-1, agg.size(-1))
    if bias is None:
        out = torch.mm(x2, w_root.t())
    else:
        out = torch.addmm(bias, x2, w_root.t())
    out = torch.addmm(out, a2, w_rel.t())
    return out.reshape(*shape, w_rel.size(0))


def _bias(conv: DenseSAGEConv) -> Tensor | None:
    """The layer's total bias (PyG puts it on ``lin_root``; ``lin_rel`` has none)."""
    b_rel, b_root = conv.lin_rel.bias, conv.lin_root.bias
    if b_rel is None:
        return b_root
    return b_rel if b_root is None else b_rel + b_root


def _sage(conv: DenseSAGEConv, x: Tensor, agg: Tensor, mask3: Tensor | None) -> Tensor:
    out = _two_linear(agg, x, conv.lin_rel.weight, conv.lin_root.weight, _bias(conv))
    if mask3 is not None:
        out = out * mask3
    return out


def _pool(x: Tensor, adj: Tensor, s: Tensor, mask: Tensor | None, with_losses: bool):
    """``dense_diff_pool``; without losses the same X' and A' are computed directly.

    The link and entropy losses are never trained on (spec search.md §2), and
    computing them (S·Sᵀ, a norm, a log) costs about a tenth of a learning step.
    """
    if with_losses:
        return dense_diff_pool(x, adj, s, mask)
    s = torch.softmax(s, dim=-1)
    if mask is not None:
        m = mask.view(x.size(0), x.size(1), 1).to(x.dtype)
        x, s = x * m, s * m
    st = s.transpose(1, 2)
    return torch.matmul(st, x), torch.matmul(torch.matmul(st, adj), s), None, None


class Block(nn.Module):
    """Three DenseSAGEConv layers (ReLU), concatenated; optional ReLU(Linear)."""

    def __init__(self, in_channels: int, hidden: int, out_channels: int, final_lin: bool):
        super().__init__()
        self.conv1 = DenseSAGEConv(in_channels, hidden, normalize=False)
        self.conv2 = DenseSAGEConv(hidden, hidden, normalize=False)
        self.conv3 = DenseSAGEConv(hidden, out_channels, normalize=False)
        self.lin = nn.Linear(2 * hidden + out_channels, out_channels) if final_lin else None

    @property
    def out_width(self) -> int:
        return self.lin.out_features if self.lin is not None else (
            2 * self.conv2.out_channels + self.conv3.out_channels)

    def forward_reference(self, x: Tensor, adj: Tensor, mask: Tensor | None = None) -> Tensor:
        """The plain PyG composition (adj already holds any self-loops)."""
        x1 = F.relu(self.conv1(x, adj, mask))
        x2 = F.relu(self.conv2(x1, adj, mask))
        x3 = F.relu(self.conv3(x2, adj, mask))
        h = torch.cat([x1, x2, x3], dim=-1)
        return F.relu(self.lin(h)) if self.lin is not None else h

    def tail(self, x1: Tensor, adj_norm: Tensor, mask3: Tensor | None) -> Tensor:
        """Layers 2, 3 and the head, given the first layer's activation x1."""
        x2 = F.relu(_sage(self.conv2, x1, torch.matmul(adj_norm, x1), mask3))
        x3 = F.relu(_sage(self.conv3, x2, torch.matmul(adj_norm, x2), mask3))
        h = torch.cat([x1, x2, x3], dim=-1)
        return F.relu(self.lin(h)) if self.lin is not None else h

    def forward(self, x: Tensor, adj_norm: Tensor, mask3: Tensor | None = None,
                agg: Tensor | None = None) -> Tensor:
        """Block output from a row-normalised adjacency (and optionally adj_norm @ x)."""
        if agg is None:
            agg = torch.matmul(adj_norm, x)
        x1 = F.relu(_sage(self.conv1, x, agg, mask3))
        return self.tail(x1, adj_norm, mask3)


class GraphHeuristic(nn.Module):
    """DiffPool value network: ``(x [B, N, F], adj [B, N, N], mask [B, N]) -> [B, out]``."""

    def __init__(self, num_features: int, num_outputs: int = 1, max_nodes: int = 80,
                 hidden: int = 64):
        super().__init__()
        self.num_features = num_features
        self.num_outputs = num_outputs
        self.max_nodes = max_nodes
        self.hidden = hidden
        self.c1, self.c2 = num_clusters(max_nodes)
        width = 3 * hidden
        self.gnn1_pool = Block(num_features, hidden, self.c1, final_lin=True)
        self.gnn1_embed = Block(num_features, hidden, hidden, final_lin=False)
        self.gnn2_pool = Block(width, hidden, self.c2, final_lin=True)
        self.gnn2_embed = Block(width, hidden, hidden, final_lin=False)
        self.gnn3_embed = Block(width, hidden, hidden, final_lin=False)
        self.lin1 = nn.Linear(width, hidden)
        self.lin2 = nn.Linear(hidden, num_outputs)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # -- level 1 ---------------------------------------------------------------
    @staticmethod
    def _level1_first(block: Block, x: Tensor, agg: Tensor, cond: Tensor | None,
                      gather) -> Tensor:
        """First SAGE layer of a level-1 block, computed per design, then gathered.

        With ``cond`` the weight columns of the conditioning features act as
        a per-row bias (their neighbourhood mean equals themselves).
        """
        conv = block.conv1
        f = x.size(-1)
        w_rel, w_root = conv.lin_rel.weight, conv.lin_root.weight
        if cond is None:
            pre = _two_linear(agg, x, w_rel, w_root, _bias(conv))
        else:
            pre = _two_linear(agg, x, w_rel[:, :f], w_root[:, :f], _bias(conv))
        pre = gather(pre)
        if cond is not None:
            pre = pre + F.linear(cond, w_rel[:, f:] + w_root[:, f:]).unsqueeze(1)
        return F.relu(pre)

    def forward(self, x: Tensor, adj: Tensor, mask: Tensor | None = None,
                cond: Tensor | None = None, index: Tensor | None = None,
                repeat: int | None = None, return_losses: bool = False):
        """Values ``[B, out]``.

        ``x [D, N, F']``, ``adj [D, N, N]`` (symmetric, no self-loops),
        ``mask [D, N]`` (None: all nodes real). Without ``cond`` F' = F and
        B = D. With ``cond [B, c]`` the last c input features are given
        per output row instead (F' = F - c, appended to every real node).
        ``index [B]`` (long) picks the design of each output row; ``repeat
        = r`` is the common case ``index = arange(D).repeat_interleave(r)``
        (each design r times in a row), done with a cheaper broadcast.
        Default: row b is design b. With ``return_losses`` also the summed
        DiffPool link and entropy losses are returned.

        Level-1 layers skip the per-layer mask multiplication of PyG's
        layer: real rows never read padding rows (their adjacency columns
        are zero) and ``dense_diff_pool`` masks both X and S, so the result
        is the same while padding rows just carry unused values.
        """
        if x.dim() == 2:
            x = x.unsqueeze(0)
            adj = adj.unsqueeze(0)
            mask = None if mask is None else mask.unsqueeze(0)
        expected = self.num_features - (0 if cond is None else cond.size(-1))
        if x.size(-1) != expected:
            raise ValueError(f"expected {expected} node features, got {x.size(-1)}")
        d, n, _ = x.shape
        if mask is None:
            mask = torch.ones(d, n, dtype=torch.bool, device=x.device)
        if index is not None and repeat is not None:
            raise ValueError("give index or repeat, not both")
        if repeat is not None:
            def gather(t: Tensor) -> Tensor:
                return t.unsqueeze(1).expand(t.size(0), repeat, *t.shape[1:]).reshape(
                    t.size(0) * repeat, *t.shape[1:])
            rows = d * repeat
        elif index is not None:
            def gather(t: Tensor) -> Tensor:
                return t[index]
            rows = index.numel()
        else:
            def gather(t: Tensor) -> Tensor:
                return t
            rows = d
        if cond is not None and cond.size(0) != rows:
            raise ValueError(f"cond has {cond.size(0)} rows for {rows} outputs")
        adj_norm = _row_normalised(_add_self_loops(adj))
        agg = torch.matmul(adj_norm, x)
        adj_g, adj_norm_g, mask_g = gather(adj), gather(adj_norm), gather(mask)
        s = self.gnn1_pool.tail(self._level1_first(self.gnn1_pool, x, agg, cond, gather),
                                adj_norm_g, None)
        h = self.gnn1_embed.tail(self._level1_first(self.gnn1_embed, x, agg, cond, gather),
                                 adj_norm_g, None)
        h, a, l1, e1 = _pool(h, adj_g, s, mask_g, return_losses)
        # level 2: no self-loops, no mask
        a_norm = _row_normalised(a)
        agg = torch.matmul(a_norm, h)
        s = self.gnn2_pool(h, a_norm, None, agg)
        h = self.gnn2_embed(h, a_norm, None, agg)
        h, a, l2, e2 = _pool(h, a, s, None, return_losses)
        h = self.gnn3_embed(h, _row_normalised(a))
        h = h.mean(dim=1)
        out = self.lin2(F.relu(self.lin1(h)))
        if return_losses:
            return out, l1 + l2, e1 + e2
        return out

    def forward_reference(self, x: Tensor, adj: Tensor, mask: Tensor | None = None):
        """The literal PyG composition of §3.3: ``(value, link_loss, entropy_loss)``.

        Slower than ``forward``; kept to test that the two agree.
        """
        adj_loop = _add_self_loops(adj)
        s = self.gnn1_pool.forward_reference(x, adj_loop, mask)
        h = self.gnn1_embed.forward_reference(x, adj_loop, mask)
        h, a, l1, e1 = dense_diff_pool(h, adj, s, mask)
        s = self.gnn2_pool.forward_reference(h, a)
        h = self.gnn2_embed.forward_reference(h, a)
        h, a, l2, e2 = dense_diff_pool(h, a, s)
        h = self.gnn3_embed.forward_reference(h, a)
        h = h.mean(dim=1)
        out = self.lin2(F.relu(self.lin1(h)))
        return out, l1 + l2, e1 + e2
