"""The DiffPool network against spec search.md §3.3–§3.4, §8 pitfalls 1 and 4, §9 item 2."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.nn import dense_diff_pool

from moghs.grammar import load_grammar
from moghs.heuristic import FeatureEncoder, GraphHeuristic, num_clusters, pad_batch

FROZEN_LAKE = [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8]


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny batches: one thread is as fast, and it does not crawl when other
    processes share the two cores (OpenMP threads spin on a busy machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def random_tree(n: int, f: int, gen: torch.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = torch.rand(n, f, generator=gen).numpy().astype(np.float32)
    a = np.zeros((n, n), dtype=np.float32)
    for i in range(1, n):
        p = int(torch.randint(0, i, (1,), generator=gen))
        a[p, i] = a[i, p] = 1.0
    return x, a


@pytest.mark.parametrize("f, out, expected", [(41, 1, 169_884), (43, 2, 170_461),
                                              (44, 3, 170_782)])
def test_parameter_counts(f, out, expected):
    net = GraphHeuristic(f, out)
    assert net.num_parameters() == expected
    assert all(p.dtype == torch.float32 for p in net.parameters())


def test_cluster_counts():
    assert num_clusters(80) == (20, 5)
    net = GraphHeuristic(41)
    assert (net.c1, net.c2) == (20, 5)
    assert net.gnn1_pool.lin.out_features == 20 and net.gnn2_pool.lin.out_features == 5
    assert net.gnn1_embed.out_width == net.gnn2_embed.out_width == 192
    assert net.gnn1_embed.lin is None and net.gnn3_embed.lin is None


def test_layers_are_modern_pyg():
    from torch_geometric.nn import DenseSAGEConv
    net = GraphHeuristic(41)
    convs = [m for m in net.modules() if isinstance(m, DenseSAGEConv)]
    assert len(convs) == 15
    assert all(not c.normalize for c in convs)
    # the modern layer has a root term (pitfall 1)
    assert all(c.lin_root.weight.shape == c.lin_rel.weight.shape for c in convs)


def _batch(gen, sizes, f=41):
    return pad_batch([random_tree(n, f, gen) for n in sizes])


def test_forward_matches_literal_pyg_composition():
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    net = GraphHeuristic(41, 3)
    x, adj, mask = _batch(gen, [5, 12, 1, 30, 7])
    out, ll, el = net(x, adj, mask, return_losses=True)
    ref, ll_ref, el_ref = net.forward_reference(x, adj, mask)
    assert out.shape == (5, 3)
    torch.testing.assert_close(out, ref, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(ll, ll_ref, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(el, el_ref, atol=1e-6, rtol=1e-5)
    # gradients agree too
    g1 = torch.autograd.grad(out.sum(), list(net.parameters()))
    g2 = torch.autograd.grad(ref.sum(), list(net.parameters()))
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_loss_free_pooling_equals_pyg_dense_diff_pool():
    """Without losses the network pools by itself; X' and A' must be PyG's."""
    from moghs.heuristic.network import _pool
    gen = torch.Generator().manual_seed(4)
    x = torch.randn(3, 7, 5, generator=gen)
    adj = (torch.rand(3, 7, 7, generator=gen) > 0.5).float()
    s = torch.randn(3, 7, 4, generator=gen)
    mask = torch.rand(3, 7, generator=gen) > 0.3
    for m in (mask, None):
        ours = _pool(x, adj, s, m, with_losses=False)
        ref = dense_diff_pool(x, adj, s, m)
        torch.testing.assert_close(ours[0], ref[0])
        torch.testing.assert_close(ours[1], ref[1])
        assert ours[2] is None and ours[3] is None


def test_self_loops_only_at_level1_and_pool1_gets_original_adjacency(monkeypatch):
    """Pool 1 must receive A without the hand-added self-loops (pitfall 1)."""
    import moghs.heuristic.network as network
    seen = []
    real = network.dense_diff_pool

    def spy(x, adj, s, mask=None):
        seen.append(adj.detach().clone())
        return real(x, adj, s, mask)

    monkeypatch.setattr(network, "dense_diff_pool", spy)
    gen = torch.Generator().manual_seed(2)
    x, adj, mask = _batch(gen, [6, 9])
    GraphHeuristic(41)(x, adj, mask, return_losses=True)
    assert len(seen) == 2
    assert torch.equal(seen[0], adj)
    assert torch.all(torch.diagonal(seen[0], dim1=-2, dim2=-1) == 0)
    assert adj.sum() == 2 * (5 + 8)  # the caller's adjacency was not modified


def test_padding_invariance_12_to_30():
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(3)
    net = GraphHeuristic(41, 2).eval()
    small = random_tree(12, 41, gen)
    big = random_tree(30, 41, gen)
    mid = random_tree(20, 41, gen)
    with torch.no_grad():
        x, adj, mask = pad_batch([small])
        alone = net(x, adj, mask)
        # all-True mask when none is given
        torch.testing.assert_close(net(x, adj), alone, atol=0, rtol=0)
        # padded by hand to 30
        xp = torch.zeros(1, 30, 41)
        ap = torch.zeros(1, 30, 30)
        mp = torch.zeros(1, 30, dtype=torch.bool)
        xp[0, :12], ap[0, :12, :12], mp[0, :12] = x[0], adj[0], True
        padded = net(xp, ap, mp)
        # within a mixed batch padded to the largest graph (30)
        xb, ab, mb = pad_batch([big, small, mid])
        assert xb.shape[1] == 30
        mixed = net(xb, ab, mb)
        ref_padded = net.forward_reference(xp, ap, mp)[0]
    assert (padded - alone).abs().max() <= 1e-6
    assert (mixed[1] - alone[0]).abs().max() <= 1e-6
    assert (ref_padded - alone).abs().max() <= 1e-6
    # the other graphs of the batch are unaffected by their neighbours too
    with torch.no_grad():
        for i, g in ((0, big), (2, mid)):
            xi, ai, mi = pad_batch([g])
            assert (net(xi, ai, mi)[0] - mixed[i]).abs().max() <= 1e-6


def test_padding_invariance_real_design():
    g = load_grammar()
    enc = FeatureEncoder(g)
    torch.manual_seed(0)
    net = GraphHeuristic(41).eval()
    small = enc.encode(g.derive([0] + [1] * 9))  # head, 10 bodies, tail: 12 links
    large = enc.encode(g.derive([0] + [1] * 27))  # 30 links
    frozen = enc.encode(g.derive(FROZEN_LAKE))  # 14 links, complete
    assert small[0].shape[0] == 12 and large[0].shape[0] == 30
    with torch.no_grad():
        alone = net(*pad_batch([small]))
        mixed = net(*pad_batch([large, small, frozen]))
        frozen_alone = net(*pad_batch([frozen]))
    assert (mixed[1] - alone[0]).abs().max() <= 1e-6
    assert (mixed[2] - frozen_alone[0]).abs().max() <= 1e-6


def test_graphs_larger_than_max_nodes():
    gen = torch.Generator().manual_seed(4)
    net = GraphHeuristic(41)
    x, adj, mask = _batch(gen, [100, 3])
    out = net(x, adj, mask)
    assert out.shape == (2, 1) and torch.isfinite(out).all()


def test_unbatched_input_and_width_check():
    gen = torch.Generator().manual_seed(5)
    net = GraphHeuristic(41)
    x, a = random_tree(4, 41, gen)
    out = net(torch.from_numpy(x), torch.from_numpy(a))
    assert out.shape == (1, 1)
    with pytest.raises(ValueError):
        net(torch.zeros(1, 4, 40), torch.zeros(1, 4, 4))


def test_conditioned_forward_equals_appended_features():
    """forward(x, cond=w, index=idx) == forward on [x, w] with w on every real row."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(6)
    net = GraphHeuristic(43, 2)
    encs = [random_tree(n, 41, gen) for n in (3, 9, 14, 1)]
    x, adj, mask = pad_batch(encs)
    index = torch.tensor([0, 0, 1, 2, 3, 3, 2])
    w = torch.rand(len(index), 2, generator=gen)
    xw, aw, mw = pad_batch([encs[i] for i in index.tolist()], w.numpy())
    out = net(x, adj, mask, cond=w, index=index)
    ref = net.forward_reference(xw, aw, mw)[0]
    torch.testing.assert_close(out, ref, atol=1e-6, rtol=1e-5)
    g1 = torch.autograd.grad(out.square().sum(), list(net.parameters()))
    g2 = torch.autograd.grad(ref.square().sum(), list(net.parameters()))
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    # without index: one weight row per design
    out2 = net(x, adj, mask, cond=w[:4])
    xw2, aw2, mw2 = pad_batch(encs, w[:4].numpy())
    torch.testing.assert_close(out2, net(xw2, aw2, mw2), atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError):
        net(x, adj, mask, cond=w)  # 7 rows for 4 designs and no index


def test_level1_then_upper_is_forward():
    """Level 1 of two groups padded apart, joined, then the rest: the values of one batch."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(7)
    net = GraphHeuristic(43, 2)
    small = [random_tree(n, 41, gen) for n in (2, 4)]
    large = [random_tree(n, 41, gen) for n in (17, 25)]
    w = torch.rand(4 * 3, 2, generator=gen)
    x, adj, mask = pad_batch(small + large)
    whole = net(x, adj, mask, cond=w, repeat=3)
    parts = [net.level1(*pad_batch(g), cond=c, repeat=3) for g, c in ((small, w[:6]), (large, w[6:]))]
    joined = net.upper(torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts]))
    torch.testing.assert_close(joined, whole, atol=1e-6, rtol=1e-5)
    assert parts[0][0].shape == (6, net.c1, 3 * net.hidden)
