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

Learning-step layout (the arithmetic of a learning phase is what a batched
search's driver waits for): level 1 holds the r weight copies of a design
side by side, ``[D, N, r, H]``, so a neighbourhood mean is one
``[N, N] @ [N, r·H]`` product per design and the first pooling's ``A·S`` one
per design too; level 2's two first layers, which read the same input, are
one GEMM of their stacked weights, their neighbour part projected before it
is averaged. :meth:`level1` and :meth:`upper` split the network at the first
pooling, after which every design has C1 clusters, so designs padded apart
(``UniversalHeuristic`` pads designs of similar size together) join there.
These change the order of float sums, not the function: a learning run
agrees with one made before them to rounding at first, and Adam's steps
then carry the difference on, as they would a change of torch build or
thread count.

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


def _bias_vector(conv: DenseSAGEConv) -> Tensor:
    b = _bias(conv)
    return b if b is not None else conv.lin_rel.weight.new_zeros(conv.lin_rel.weight.size(0))


def _neighbour_mean(adj_norm: Tensor, t: Tensor) -> Tensor:
    """``adj_norm [B, N, N]`` applied to ``t [B, N, ..., H]``: at level 1 the r weight copies
    of a design share its adjacency, so their mean is one ``[N, N] @ [N, r·H]`` product per
    design instead of r small ones."""
    return torch.matmul(adj_norm, t.reshape(t.size(0), t.size(1), -1)).view(t.shape)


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


class _Rows:
    """Which design each output row is, as groups of r rows that share one design.

    ``repeat = r``: G = D groups (design-major rows). ``index``: one group per
    row (r = 1), the design gathered. Neither: one group per design.
    """

    def __init__(self, d: int, index: Tensor | None, repeat: int | None):
        if index is not None and repeat is not None:
            raise ValueError("give index or repeat, not both")
        self.index = index
        self.r = 1 if repeat is None else repeat
        self.count = index.numel() if index is not None else d * self.r

    def per_group(self, t: Tensor) -> Tensor:
        return t if self.index is None else t[self.index]


def _pool_groups(x: Tensor, adj: Tensor, s: Tensor, mask: Tensor):
    """``dense_diff_pool``'s X' and A' (no losses) for groups of pairs that share a graph:
    ``x [G, N, r, W]``, ``s [G, N, r, C]``, ``adj [G, N, N]``, ``mask [G, N]`` give
    ``[G·r, C, W]`` and ``[G·r, C, C]``, A·S as one product per group."""
    g, n, r, c = s.shape
    s = torch.softmax(s, dim=-1)
    m = mask.view(g, n, 1, 1).to(x.dtype)
    x, s = x * m, s * m
    # per pair, as one batched product over G·r contiguous matrices (a strided batch makes
    # bmm copy matrix by matrix, forwards and backwards)
    st = s.permute(0, 2, 3, 1).reshape(g * r, c, n)
    x_out = torch.bmm(st, x.transpose(1, 2).reshape(g * r, n, -1))  # [G·r, C, W]
    adj_s = torch.matmul(adj, s.reshape(g, n, r * c)).view(g, n, r, c)
    a_out = torch.bmm(st, adj_s.transpose(1, 2).reshape(g * r, n, c))  # [G·r, C, C]
    return x_out, a_out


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
        """Layers 2, 3 and the head, given the first layer's activation ``x1 [B, N, ..., H]``
        (``[G, N, r, H]`` at level 1: see ``_neighbour_mean``)."""
        x2 = F.relu(_sage(self.conv2, x1, _neighbour_mean(adj_norm, x1), mask3))
        x3 = F.relu(_sage(self.conv3, x2, _neighbour_mean(adj_norm, x2), mask3))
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
                      rows: _Rows) -> Tensor:
        """First SAGE layer of a level-1 block, computed per design, then laid out per pair.

        With ``cond`` the weight columns of the conditioning features act as
        a per-pair bias (their neighbourhood mean equals themselves).
        """
        conv = block.conv1
        f = x.size(-1)
        w_rel, w_root = conv.lin_rel.weight, conv.lin_root.weight
        if cond is None:
            pre = _two_linear(agg, x, w_rel, w_root, _bias(conv))
        else:
            pre = _two_linear(agg, x, w_rel[:, :f], w_root[:, :f], _bias(conv))
        pre = rows.per_group(pre).unsqueeze(2)  # [G, N, 1, H]
        if cond is not None:
            bias = F.linear(cond, w_rel[:, f:] + w_root[:, f:])  # [G·r, H]
            pre = pre + bias.view(pre.size(0), 1, rows.r, -1)
        return F.relu(pre)

    def level1(self, x: Tensor, adj: Tensor, mask: Tensor | None = None,
               cond: Tensor | None = None, index: Tensor | None = None,
               repeat: int | None = None, return_losses: bool = False):
        """Level 1 and the first pooling: ``(X' [B, C1, 3·hid], A' [B, C1, C1])``, with the
        pooling's link and entropy losses when asked (else None, None).

        Arguments as :meth:`forward`. What follows the first pooling depends
        only on X' and A', so groups of designs padded apart (``UniversalHeuristic``
        pads designs of similar size together) can each run this, and
        :meth:`upper` runs once on their rows joined.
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
        rows = _Rows(d, index, repeat)
        if cond is not None and cond.size(0) != rows.count:
            raise ValueError(f"cond has {cond.size(0)} rows for {rows.count} outputs")
        adj_norm = _row_normalised(_add_self_loops(adj))
        agg = torch.matmul(adj_norm, x)
        adj_g, adj_norm_g, mask_g = rows.per_group(adj), rows.per_group(adj_norm), rows.per_group(mask)
        s = self.gnn1_pool.tail(self._level1_first(self.gnn1_pool, x, agg, cond, rows),
                                adj_norm_g, None)
        h = self.gnn1_embed.tail(self._level1_first(self.gnn1_embed, x, agg, cond, rows),
                                 adj_norm_g, None)
        if return_losses:  # PyG's pooling, on the pairs laid out one after another
            g, r = h.size(0), rows.r
            def pairs(t: Tensor) -> Tensor:
                return t.unsqueeze(1).expand(g, r, *t.shape[1:]).reshape(g * r, *t.shape[1:])
            return dense_diff_pool(h.transpose(1, 2).reshape(g * r, n, -1), pairs(adj_g),
                                   s.transpose(1, 2).reshape(g * r, n, -1), pairs(mask_g))
        return (*_pool_groups(h, adj_g, s, mask_g), None, None)

    def upper(self, h: Tensor, a: Tensor) -> Tensor:
        """Levels 2 and 3 and the readout, from the first pooling's ``X'`` and ``A'``."""
        return self._upper(h, a, False)[0]

    def _upper(self, h: Tensor, a: Tensor, with_losses: bool):
        a_norm = _row_normalised(a)
        s, h = self._level2_blocks(h, a_norm)
        h, a, link, entropy = _pool(h, a, s, None, with_losses)
        h = self.gnn3_embed(h, _row_normalised(a))
        return self.lin2(F.relu(self.lin1(h.mean(dim=1)))), link, entropy

    def _level2_blocks(self, h: Tensor, a_norm: Tensor) -> tuple[Tensor, Tensor]:
        """The pool and embed blocks of level 2, whose first layers read the same input:
        one GEMM of both layers' root weights and one of their neighbour weights, the
        neighbour part projected before it is averaged (``A (H W) = (A H) W`` at 2·hid
        columns instead of 3·hid)."""
        pool, embed = self.gnn2_pool.conv1, self.gnn2_embed.conv1
        w_rel = torch.cat([pool.lin_rel.weight, embed.lin_rel.weight])
        w_root = torch.cat([pool.lin_root.weight, embed.lin_root.weight])
        bias = torch.cat([_bias_vector(pool), _bias_vector(embed)])
        shape, h2 = h.shape[:-1], h.reshape(-1, h.size(-1))
        root = torch.addmm(bias, h2, w_root.t())
        rel = torch.mm(h2, w_rel.t()).view(*shape, -1)
        x1 = F.relu(torch.baddbmm(root.view(*shape, -1), a_norm, rel))
        hid = pool.lin_rel.weight.size(0)
        return (self.gnn2_pool.tail(x1[..., :hid], a_norm, None),
                self.gnn2_embed.tail(x1[..., hid:], a_norm, None))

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
        h, a, l1, e1 = self.level1(x, adj, mask, cond, index, repeat, return_losses)
        out, l2, e2 = self._upper(h, a, return_losses)
        return (out, l1 + l2, e1 + e2) if return_losses else out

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
