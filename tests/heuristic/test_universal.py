"""MOGHS's V(d, w) and GHS's V(d) (spec search.md §4.2, §4.7, §3)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from moghs.grammar import load_grammar
from moghs.heuristic import FeatureEncoder, ScalarHeuristic, UniversalHeuristic, pad_batch

RIDGED = [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8]
FROZEN_LAKE = [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8]


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny batches: one thread is as fast, and it does not crawl when other
    processes share the two cores (OpenMP threads spin on a busy machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def grammar():
    return load_grammar()


@pytest.fixture(scope="module")
def encoder(grammar):
    return FeatureEncoder(grammar)


@pytest.fixture(scope="module")
def graphs(grammar):
    seqs = [RIDGED, FROZEN_LAKE, RIDGED[:10], FROZEN_LAKE[:15], [0], [], [0, 1, 1]]
    return [grammar.derive(s) for s in seqs]


@pytest.mark.parametrize("m, params", [(2, 170_461), (3, 170_782)])
def test_universal_shapes(encoder, graphs, m, params):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, m)
    assert V.net.num_features == 41 + m and V.net.num_outputs == m
    assert V.num_parameters() == params
    w = np.random.default_rng(0).dirichlet(np.ones(m), size=len(graphs)).astype(np.float32)
    v = V.predict(graphs, w)
    assert isinstance(v, np.ndarray) and v.shape == (len(graphs), m) and v.dtype == np.float32
    # one shared weight vector (design phase)
    assert V.predict(graphs, w[0]).shape == (len(graphs), m)
    assert V.predict([], w[0]).shape == (0, m)
    with pytest.raises(ValueError):
        V.predict(graphs, w[:2])


def test_predict_accepts_graphs_or_encodings(encoder, graphs):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    w = np.array([0.3, 0.7], dtype=np.float32)
    encs = [encoder.encode(g) for g in graphs]
    np.testing.assert_array_equal(V.predict(graphs, w), V.predict(encs, w))
    mixed = [graphs[0], encs[1], graphs[2]]
    np.testing.assert_array_equal(V.predict(mixed, w), V.predict(encs[:3], w))


def test_factored_equals_appended_weights(encoder, graphs):
    """The per-design first layer + w bias equals appending w to every real row."""
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    literal = UniversalHeuristic(encoder, 2, factored=False)
    literal.load_state_dict(V.state_dict())
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(2), size=len(graphs)).astype(np.float32)
    np.testing.assert_allclose(V.predict(graphs, w), literal.predict(graphs, w), atol=1e-6)
    # and equals the bare network on pad_batch(encodings, w)
    x, adj, mask = pad_batch([encoder.encode(g) for g in graphs], w)
    with torch.no_grad():
        direct = V.net.forward_reference(x, adj, mask)[0].numpy()
    np.testing.assert_allclose(V.predict(graphs, w), direct, atol=1e-6)
    index = [0, 0, 3, 6, 6, 1]
    wi = rng.dirichlet(np.ones(2), size=len(index)).astype(np.float32)
    np.testing.assert_allclose(V.predict(graphs, wi, index=index),
                               literal.predict(graphs, wi, index=index), atol=1e-6)
    np.testing.assert_allclose(V.predict(graphs, wi, index=index),
                               V.predict([graphs[i] for i in index], wi), atol=1e-6)


def test_scores_are_weighted_sums(encoder, graphs):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 3)
    w = np.array([0.2, 0.5, 0.3], dtype=np.float32)
    s = V.scores(graphs, w)
    assert s.shape == (len(graphs),)
    np.testing.assert_allclose(s, (V.predict(graphs, w) * w).sum(-1), rtol=1e-6)
    wb = np.random.default_rng(2).dirichlet(np.ones(3), size=len(graphs)).astype(np.float32)
    np.testing.assert_allclose(V.scores(graphs, torch.from_numpy(wb)),
                               (V.predict(graphs, wb) * wb).sum(-1), rtol=1e-6)


def test_weights_change_the_prediction(encoder, graphs):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    a = V.predict(graphs[:1], [1.0, 0.0])
    b = V.predict(graphs[:1], [0.0, 1.0])
    assert not np.allclose(a, b)


def test_loss_grid_equals_pairwise_loss(encoder, graphs):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    rng = np.random.default_rng(3)
    d, nw = 4, 5
    weights = rng.dirichlet(np.ones(2), size=nw).astype(np.float32)
    targets = rng.normal(size=(d, nw, 2)).astype(np.float32)
    grid = V.loss_grid(graphs[:d], weights, targets)
    pairs = [graphs[i] for i in range(d) for _ in range(nw)]
    flat = V.loss(pairs, np.tile(weights, (d, 1)), targets.reshape(-1, 2))
    torch.testing.assert_close(grid, flat, atol=1e-6, rtol=1e-5)
    pred = V.predict(pairs, np.tile(weights, (d, 1)))
    np.testing.assert_allclose(float(grid.detach()), ((pred - targets.reshape(-1, 2)) ** 2).mean(),
                               rtol=1e-5)


def _fit(model, loss_fn, steps=30):
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(steps):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def test_adam_reduces_universal_loss(encoder, graphs):
    def run():
        torch.manual_seed(0)
        V = UniversalHeuristic(encoder, 2)
        rng = np.random.default_rng(4)
        weights = rng.dirichlet(np.ones(2), size=3).astype(np.float32)
        targets = rng.uniform(-1, 2, size=(len(graphs), 3, 2)).astype(np.float32)
        return _fit(V, lambda: V.loss_grid(graphs, weights, targets))

    losses = run()
    assert losses[-1] < 0.5 * losses[0]
    assert run() == losses  # deterministic under torch.manual_seed


def test_train_step(encoder, graphs):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    opt = torch.optim.Adam(V.parameters(), lr=1e-3)
    w = np.full((len(graphs), 2), 0.5, dtype=np.float32)
    t = np.ones((len(graphs), 2), dtype=np.float32)
    first = V.train_step(opt, graphs, w, t)
    for _ in range(20):
        last = V.train_step(opt, graphs, w, t)
    assert isinstance(first, float) and last < first


def test_scalar_heuristic(encoder, graphs):
    torch.manual_seed(0)
    S = ScalarHeuristic(encoder)
    assert S.net.num_features == 41  # GHS: no weights appended
    assert S.num_parameters() == 169_884
    v = S.predict(graphs)
    assert v.shape == (len(graphs),) and v.dtype == np.float32
    with torch.no_grad():
        direct = S.net(*pad_batch([encoder.encode(g) for g in graphs]))[:, 0].numpy()
    np.testing.assert_allclose(v, direct, atol=1e-7)
    with torch.no_grad():
        rep = S(graphs, index=[2, 2, 0])[:, 0].numpy()
    np.testing.assert_allclose(rep, v[[2, 2, 0]], atol=1e-6)
    targets = np.linspace(-1, 1, len(graphs)).astype(np.float32)
    losses = _fit(S, lambda: S.loss(graphs, targets))
    assert losses[-1] < 0.5 * losses[0]
    opt = torch.optim.Adam(S.parameters(), lr=1e-3)
    assert isinstance(S.train_step(opt, graphs, targets), float)


def test_repeat_equals_index(encoder, graphs):
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    rng = np.random.default_rng(5)
    w = rng.dirichlet(np.ones(2), size=3 * len(graphs)).astype(np.float32)
    index = np.repeat(np.arange(len(graphs)), 3)
    a = V.predict(graphs, w, repeat=3)
    np.testing.assert_allclose(a, V.predict(graphs, w, index=index), atol=1e-6)
    V.factored = False
    np.testing.assert_allclose(a, V.predict(graphs, w, repeat=3), atol=1e-6)
    V.factored = True
    with pytest.raises(ValueError):
        V.predict(graphs, w, index=index, repeat=3)


def test_grouped_padding_equals_one_padded_batch(encoder, graphs, monkeypatch):
    """Designs padded in size groups give one padded batch's values and gradients."""
    import moghs.heuristic.universal as universal
    torch.manual_seed(0)
    V = UniversalHeuristic(encoder, 2)
    rng = np.random.default_rng(0)
    w = rng.dirichlet(np.ones(2), size=4).astype(np.float32)
    targets = rng.normal(size=(len(graphs), 4, 2)).astype(np.float32)
    index = [6, 0, 0, 3, 1, 5, 2, 2, 4]
    wi = rng.dirichlet(np.ones(2), size=len(index)).astype(np.float32)
    calls = []
    real = universal.size_groups

    def spy(sizes, per_design, *a, **k):
        groups = real(sizes, per_design, 4, 0)  # split wherever it saves a padded row
        calls.append(len(groups))
        return groups

    def run(split):
        monkeypatch.setattr(universal, "size_groups", spy if split else
                            (lambda sizes, *a, **k: [np.arange(len(sizes))]))
        V.zero_grad()
        loss = V.loss_grid(graphs, w, targets)
        loss.backward()
        grads = [p.grad.clone() for p in V.parameters()]
        return (loss.detach(), grads, V.predict(graphs, w[0]), V.predict(graphs, wi, index=index),
                V.predict(graphs, wi[:len(graphs)]))

    one, grouped = run(False), run(True)
    assert calls and min(calls) > 1
    torch.testing.assert_close(grouped[0], one[0], atol=1e-6, rtol=1e-5)
    for a, b in zip(grouped[1], one[1]):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    for a, b in zip(grouped[2:], one[2:]):
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_scalar_grouped_padding(encoder, graphs, monkeypatch):
    import moghs.heuristic.universal as universal
    torch.manual_seed(0)
    S = ScalarHeuristic(encoder)
    one = S.predict(graphs)
    # every design padded alone
    monkeypatch.setattr(universal, "size_groups",
                        lambda sizes, *a, **k: [np.array([i]) for i in np.argsort(sizes)])
    np.testing.assert_allclose(S.predict(graphs), one, atol=1e-6)
    np.testing.assert_allclose(S(graphs, index=[2, 2, 0])[:, 0].detach().numpy(), one[[2, 2, 0]],
                               atol=1e-6)
