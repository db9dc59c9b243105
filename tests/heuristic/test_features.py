"""GNN input features against spec search.md §3.1–§3.2 and grammar.md §6.

Checks the two Preprocessor test vectors of grammar.md §6, the feature count
per grammar, the Ridged README design (link count, mass normalisation,
mirrored joints, world frames against the robot layer's kinematics), the
adjacency, the encoding cache and ``pad_batch``.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import REFERENCE_GRAMMARS
from moghs.grammar import load_grammar
from moghs.heuristic import FeatureEncoder, pad_batch
from moghs.heuristic import features as fx
from moghs.robot import build_normalized_robot, link_frames
from moghs.robot.kinematics import quat_to_mat

RIDGED = [0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8]
FROZEN_LAKE = [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8]
TERRESTRIAL_LABELS = ["", "body", "head", "limb", "limb_link", "robot", "tail"]

INITIAL_ROW = [0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 1.0, 0.05, 1.0, 0.9, 0, 0, 1, 1, 0,
               0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0]


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


@pytest.fixture()
def encoder(grammar):
    return FeatureEncoder(grammar)


def test_terrestrial_vocabulary_and_width(encoder):
    assert encoder.labels == TERRESTRIAL_LABELS
    assert encoder.num_features == 41 == fx.NUM_BASE_FEATURES + len(TERRESTRIAL_LABELS)


@pytest.mark.parametrize("name", sorted(REFERENCE_GRAMMARS))
def test_reference_grammar_widths(name, reference_grammar_path):
    g = load_grammar(reference_grammar_path(name))
    enc = FeatureEncoder(g)
    assert enc.labels == list(g.label_vocabulary)
    assert enc.num_features == 34 + len(g.label_vocabulary)
    # every RoboGrammar grammar uses the same LHS require_labels (pitfall 3: not LHS `label`)
    assert enc.num_features == 41
    x, a = enc.encode(g.derive([0]))
    assert x.shape == (3, 41) and a.shape == (3, 3)


def test_initial_graph_vector(encoder, grammar):
    x, a = encoder.encode(grammar.initial())
    assert x.dtype == np.float32 and a.dtype == np.float32
    assert x.shape == (1, 41)
    np.testing.assert_array_equal(x[0], np.asarray(INITIAL_ROW, dtype=np.float32))
    np.testing.assert_array_equal(a, [[0.0]])


def test_after_rule0_vector(encoder, grammar):
    x, a = encoder.encode(grammar.derive([0]))
    assert x.shape == (3, 41)
    np.testing.assert_array_equal(a, [[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    np.testing.assert_allclose(x[:, fx.COL_WORLD_POS:fx.COL_WORLD_POS + 3],
                               [[0, 0, 0], [1, 0, 0], [2, 0, 0]], atol=1e-7)
    # root (head): FREE, pos 0, identity, zero axis, kp 0, kd 0, torque 1, POSITION
    np.testing.assert_array_equal(x[0, :12], [0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(x[0, fx.COL_KP:fx.COL_WORLD_POS], [0, 0, 1, 1, 0])
    for i in (1, 2):
        row = x[i]
        np.testing.assert_array_equal(row[0:4], [1, 0, 0, 0])  # joint NONE
        assert row[fx.COL_JOINT_POS] == 1.0
        np.testing.assert_array_equal(row[fx.COL_JOINT_ROT:fx.COL_JOINT_ROT + 4], [1, 0, 0, 0])
        np.testing.assert_array_equal(row[fx.COL_JOINT_AXIS:fx.COL_JOINT_AXIS + 3], [0, 0, 1])
        np.testing.assert_allclose(row[fx.COL_KP:fx.COL_TORQUE + 1], [0.01, 0.5, 1.0], rtol=1e-6)
        np.testing.assert_array_equal(row[fx.COL_CONTROL_MODE:fx.COL_CONTROL_MODE + 2], [1, 0])
        # world rotation identity, world axis = joint axis
        np.testing.assert_array_equal(row[fx.COL_WORLD_ROT:fx.COL_WORLD_ROT + 4], [1, 0, 0, 0])
        np.testing.assert_array_equal(row[fx.COL_WORLD_AXIS:fx.COL_WORLD_AXIS + 3], [0, 0, 1])
    for row in x:  # nonterminal nodes: shape NONE, L 1.0, r 0.05, density 1.0, friction 0.9
        np.testing.assert_array_equal(row[fx.COL_SHAPE:fx.COL_SHAPE + 3], [1, 0, 0])
        np.testing.assert_allclose(row[fx.COL_LENGTH:fx.COL_FRICTION + 1], [1.0, 0.05, 1.0, 0.9],
                                   rtol=1e-6)
    labels = x[:, fx.COL_LABEL:]
    assert labels.sum(axis=1).tolist() == [1, 1, 1]
    assert labels.argmax(axis=1).tolist() == [2, 1, 6]  # head, body, tail


def _check_adjacency(robot, a):
    n = len(robot.links)
    assert a.shape == (n, n)
    np.testing.assert_array_equal(a, a.T)
    assert np.all(np.diag(a) == 0)
    assert set(np.unique(a)) <= {0.0, 1.0}
    assert a.sum() == 2 * (n - 1)
    for link in robot.links[1:]:
        assert a[link.parent, link.index] == 1


def test_ridged_design(encoder, grammar):
    g = grammar.derive(RIDGED)
    x, a = encoder.encode(g)
    robot = build_normalized_robot(g)
    assert x.shape == (17, 41)
    _check_adjacency(robot, a)
    # body links (r 0.045): 3 segments, density normalised to 3/3 = 1.0, body mass 0.45
    body = np.isclose(x[:, fx.COL_RADIUS], 0.045)
    assert body.sum() == 3
    np.testing.assert_allclose(x[body, fx.COL_DENSITY], 1.0, rtol=1e-6)
    np.testing.assert_allclose((x[body, fx.COL_LENGTH] * x[body, fx.COL_DENSITY]).sum(), 0.45,
                               rtol=1e-6)
    # 12 hinges, one FREE root, the rest FIXED; all shapes are set in a terminal design
    assert x[:, 2].sum() == 12 and x[:, 1].sum() == 1 and x[0, 1] == 1
    assert x[:, fx.COL_SHAPE].sum() == 0
    # terminal nodes have lost their labels -> the '' entry
    np.testing.assert_array_equal(x[:, fx.COL_LABEL], 1.0)


def test_ridged_mirrored_joints(encoder, grammar):
    g = grammar.derive(RIDGED)
    x, _ = encoder.encode(g)
    robot = build_normalized_robot(g)
    by_node: dict[int, list] = {}
    for link in robot.links:
        by_node.setdefault(link.node, []).append(link)
    pairs = 0
    for links in by_node.values():
        if len(links) != 2:
            continue
        plain, mirrored = sorted(links, key=lambda k: k.mirrored)
        assert not plain.mirrored and mirrored.mirrored
        w, qx, qy, qz = x[plain.index, fx.COL_JOINT_ROT:fx.COL_JOINT_ROT + 4]
        np.testing.assert_allclose(x[mirrored.index, fx.COL_JOINT_ROT:fx.COL_JOINT_ROT + 4],
                                   [w, -qx, -qy, qz], atol=1e-7)
        ax, ay, az = x[plain.index, fx.COL_JOINT_AXIS:fx.COL_JOINT_AXIS + 3]
        np.testing.assert_allclose(x[mirrored.index, fx.COL_JOINT_AXIS:fx.COL_JOINT_AXIS + 3],
                                   [ax, ay, -az], atol=1e-7)
        pairs += 1
    assert pairs == 7  # two mounts + five limb links, each in a left and a right copy
    # the left/right mount joints: (.7071, 0, ±.7071, 0)
    mounts = [i for i in range(17) if np.isclose(x[i, fx.COL_JOINT_POS], 0.5)]
    assert len(mounts) == 4
    np.testing.assert_allclose(sorted(x[mounts, fx.COL_JOINT_ROT + 2]),
                               [-0.70710677] * 2 + [0.70710677] * 2, atol=1e-6)


@pytest.mark.parametrize("rules", [RIDGED, FROZEN_LAKE, RIDGED[:12], FROZEN_LAKE[:17]])
def test_world_frames_match_robot_kinematics(encoder, grammar, rules):
    """Preprocessor FK = Bullet FK with an identity root, shifted to link start points."""
    g = grammar.derive(rules)
    x, _ = encoder.encode(g)
    robot = build_normalized_robot(g)
    centres, rots = link_frames(robot, root_pos=(0.0, 0.0, 0.0), root_quat=(1.0, 0.0, 0.0, 0.0))
    root_start = centres[0] - rots[0] @ np.array([robot.links[0].length / 2, 0, 0])
    for link in robot.links:
        i = link.index
        start = centres[i] - rots[i] @ np.array([link.length / 2, 0, 0])
        np.testing.assert_allclose(x[i, fx.COL_WORLD_POS:fx.COL_WORLD_POS + 3], start - root_start,
                                   atol=1e-6)
        q = x[i, fx.COL_WORLD_ROT:fx.COL_WORLD_ROT + 4].astype(float)
        assert np.isclose(np.linalg.norm(q), 1.0, atol=1e-6)
        np.testing.assert_allclose(quat_to_mat(q), rots[i], atol=1e-6)
        np.testing.assert_allclose(x[i, fx.COL_WORLD_AXIS:fx.COL_WORLD_AXIS + 3],
                                   rots[i] @ np.asarray(link.joint_axis), atol=1e-6)


def test_world_rotation_is_quaternion_product(encoder, grammar):
    """rot_child = rot_parent ⊗ conj(joint_rot), as a quaternion product (sign included)."""
    g = grammar.derive(FROZEN_LAKE)
    x, _ = encoder.encode(g)
    robot = build_normalized_robot(g)
    for link in robot.links[1:]:
        p = x[link.parent, fx.COL_WORLD_ROT:fx.COL_WORLD_ROT + 4].astype(float)
        q = np.asarray(link.joint_rot, dtype=float) * [1, -1, -1, -1]
        expected = fx._qmul(tuple(p), tuple(q))
        np.testing.assert_allclose(x[link.index, fx.COL_WORLD_ROT:fx.COL_WORLD_ROT + 4], expected,
                                   atol=1e-6)


def test_partial_designs_adjacency(encoder, grammar):
    for k in range(len(FROZEN_LAKE) + 1):
        g = grammar.derive(FROZEN_LAKE[:k])
        x, a = encoder.encode(g)
        robot = build_normalized_robot(g)
        assert x.shape == (len(robot.links), 41)
        _check_adjacency(robot, a)
        # every label of a partial apr30 design is in the vocabulary: exactly one hot
        np.testing.assert_array_equal(x[:, fx.COL_LABEL:].sum(axis=1), 1.0)


def test_unknown_labels_get_zero_one_hot(grammar):
    enc = FeatureEncoder(["", "body"])
    assert enc.num_features == 36
    x, _ = enc.encode(grammar.derive([0]))
    np.testing.assert_array_equal(x[:, fx.COL_LABEL:], [[0, 0], [0, 1], [0, 0]])


def test_cache_hits_and_bound(grammar):
    enc = FeatureEncoder(grammar, cache_size=2)
    g1 = grammar.derive([0, 1])
    x1, a1 = enc.encode(g1)
    x2, a2 = enc.encode(grammar.derive([0, 1]))  # another object, same design key
    assert x2 is x1 and a2 is a1
    assert enc.hits == 1 and enc.misses == 1
    assert not x1.flags.writeable  # cached arrays are shared: read-only
    # 0 1 7 6 3 3 10 and 0 1 6 7 3 3 10 are the same design (grammar.md §5)
    ea = enc.encode(grammar.derive([0, 1, 7, 6, 3, 3, 10]))
    eb = enc.encode(grammar.derive([0, 1, 6, 7, 3, 3, 10]))
    assert ea[0] is eb[0]
    assert len(enc) == 2
    enc.encode(grammar.derive([0]))
    assert len(enc) == 2  # bounded: the least recently used entry was evicted
    misses = enc.misses
    enc.encode(g1)
    assert enc.misses == misses + 1
    uncached = FeatureEncoder(grammar, cache_size=0)
    assert uncached.encode(g1)[0] is not uncached.encode(g1)[0]
    np.testing.assert_array_equal(uncached.encode(g1)[0], x1)


def test_encode_key_builds_the_graph_only_on_a_miss(grammar):
    """A search rebuilds an evicted state's graph from its derivation; a cached
    encoding must not pay for that."""
    from moghs.grammar import design_key
    enc = FeatureEncoder(grammar, cache_size=2)
    g = grammar.derive([0, 1])
    key = design_key(g)
    built = []

    def graph(k):
        built.append(k)
        return g
    first = enc.encode_key(key, graph)
    again = enc.encode_key(key, graph)
    assert built == [key] and again[0] is first[0]
    assert enc.hits == 1 and enc.misses == 1
    np.testing.assert_array_equal(first[0], FeatureEncoder(grammar, cache_size=0).encode(g)[0])
    uncached = FeatureEncoder(grammar, cache_size=0)
    uncached.encode_key(key, graph)
    uncached.encode_key(key, graph)
    assert built == [key, key, key]


def test_pad_batch_shapes_and_weights(encoder, grammar):
    graphs = [grammar.initial(), grammar.derive([0]), grammar.derive(RIDGED)]
    encs = encoder.encode_many(graphs)
    x, adj, mask = pad_batch(encs)
    assert x.dtype == torch.float32 and adj.dtype == torch.float32 and mask.dtype == torch.bool
    assert x.shape == (3, 17, 41) and adj.shape == (3, 17, 17) and mask.shape == (3, 17)
    assert mask.sum(1).tolist() == [1, 3, 17]
    for i, (xi, ai) in enumerate(encs):
        n = xi.shape[0]
        np.testing.assert_array_equal(x[i, :n].numpy(), xi)
        np.testing.assert_array_equal(adj[i, :n, :n].numpy(), ai)
        assert x[i, n:].abs().sum() == 0 and adj[i, n:].abs().sum() == 0
        assert adj[i, :, n:].abs().sum() == 0
    w = np.array([[0.1, 0.9], [0.5, 0.5], [1.0, 0.0]], dtype=np.float32)
    xw, adj_w, mask_w = pad_batch(encs, w)
    assert xw.shape == (3, 17, 43)
    torch.testing.assert_close(xw[..., :41], x)
    torch.testing.assert_close(adj_w, adj)
    assert torch.equal(mask_w, mask)
    for i in range(3):
        n = int(mask[i].sum())
        np.testing.assert_array_equal(xw[i, :n, 41:].numpy(), np.broadcast_to(w[i], (n, 2)))
        assert xw[i, n:].abs().sum() == 0  # padding rows stay zero
    # one vector shared by the whole batch
    xs, _, _ = pad_batch(encs, np.array([0.25, 0.75]))
    np.testing.assert_array_equal(xs[2, :, 41:].numpy(), np.broadcast_to([0.25, 0.75], (17, 2)))
    with pytest.raises(ValueError):
        pad_batch(encs, w[:2])
    with pytest.raises(ValueError):
        pad_batch([])


def _padded_rows(sizes, groups, per_design):
    return sum(len(g) * per_design * max(sizes[i] for i in g) for g in groups)


def test_size_groups_partition_in_size_order():
    sizes = [5, 31, 30, 6, 12, 12, 29]
    groups = fx.size_groups(sizes, rows_per_design=10)
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(sizes)))
    flat = [sizes[i] for g in groups for i in g]
    assert flat == sorted(sizes)  # contiguous runs of increasing size
    assert len(groups) > 1
    # padding each group to its own largest saves rows over one padded batch
    assert _padded_rows(sizes, groups, 10) < _padded_rows(sizes, [range(len(sizes))], 10)


def test_size_groups_do_not_split_when_it_does_not_pay():
    assert [g.tolist() for g in fx.size_groups([5, 31, 30, 6], rows_per_design=1)] == [[0, 3, 2, 1]]
    assert [g.tolist() for g in fx.size_groups([7, 7, 7], rows_per_design=100)] == [[0, 1, 2]]
    assert fx.size_groups([]) == []


@pytest.mark.parametrize("seed", range(5))
def test_size_groups_are_optimal(seed):
    """Against brute force over every split of the sorted sizes into at most 3 runs."""
    import itertools
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 40, size=9).tolist()
    groups = fx.size_groups(sizes, rows_per_design=10, max_groups=3, overhead=50)
    order = np.argsort(sizes, kind="stable")

    def cost(parts):
        return sum(50 + _padded_rows(sizes, [p], 10) for p in parts)

    best = min(cost(np.split(order, list(cuts)))
               for k in range(3) for cuts in itertools.combinations(range(1, 9), k))
    assert cost(groups) == best
