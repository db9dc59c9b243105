"""MPPI episodes against spec evaluation.md §6.3–§6.8, §10.4 item 1 and §12 items 3 and 7.

- physics-step counts: first_samples·H·interval + episode_len·(samples·H·interval + interval),
  plus one step per rollout for sensor tasks; the paper configuration (H = 16, 512/64
  samples) counts 2,230,272, checked with the rollouts replaced by a stub so the test does
  not run 2.2 M physics steps;
- determinism: same seed → identical inputs and rewards (also across thread counts);
  another seed → other inputs; replaying the saved inputs repeats the rewards exactly;
- a zero-DOF robot (``0, 7, 6, 3``) scores 4.0 per step on flat;
- post-step rewards: the main simulation's rewards equal rewards computed in an
  independent ``mj_step`` + ``mj_forward`` loop; the link sensors that the jump reward reads
  (main simulation and planner rollouts) describe the same post-step state as the states.
"""

from __future__ import annotations

import types

import mujoco
import numpy as np
import pytest
from mujoco import rollout as mj_rollout

import moghs.control.planner as planner_mod
from moghs.control import MPPI, PlannerConfig, planner_preset, plan_episode, replay_episode
from moghs.control.mppi import MainSimulation, default_threads
from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot, presimulate
from moghs.sim.world import STATE_SPEC
from moghs.tasks import get_task
from moghs.tasks.base import make_reward
from moghs.tasks.rewards import LinkExtent

SINGLE_LINK = [0, 7, 6, 3]
BIPED = [0, 7, 6, 2, 17, 8, 5]  # one body segment with a mirrored pair of legs: 5 links, 2 DOF
TINY = PlannerConfig(first_samples=8, samples=6, horizon=4, interval=4, episode_len=5)


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


@pytest.fixture(scope="module")
def biped(grammar):
    return build_normalized_robot(grammar.derive(BIPED))


@pytest.fixture(scope="module")
def single_link(grammar):
    return build_normalized_robot(grammar.derive(SINGLE_LINK))


def task_world(task_name, robot):
    task = get_task(task_name)
    world = task.build_world(robot, presimulate(robot))
    return world, task.reward_fn(world)


def expected_steps(cfg: PlannerConfig, horizon: int, sensors: bool = False) -> int:
    steps = (cfg.first_samples * horizon * cfg.interval
             + cfg.episode_len * (cfg.samples * horizon * cfg.interval + cfg.interval))
    if sensors:  # one extra physics step per planner rollout
        steps += cfg.first_samples + cfg.episode_len * cfg.samples
    return steps


# --------------------------------------------------------------------------- step counts


def test_paper_step_count_formula():
    cfg = planner_preset("paper")
    assert (cfg.first_samples, cfg.samples, cfg.interval, cfg.episode_len) == (512, 64, 16, 128)
    assert expected_steps(cfg, 16) == 2_230_272
    # with RoboGrammar's 64 redundant "advance" copies (§6.8): 2,361,344
    assert expected_steps(cfg, 16) + cfg.episode_len * cfg.samples * cfg.interval == 2_361_344
    assert expected_steps(cfg, 32) == 4_458_496


@pytest.mark.parametrize("task_name", ["flat", "jump"])
def test_step_count_small_config(biped, task_name):
    world, fn = task_world(task_name, biped)
    ep = plan_episode(world, fn, TINY, TINY.horizon, seed=0, threads=1)
    assert ep.valid, ep.reason
    assert ep.physics_steps == expected_steps(TINY, TINY.horizon, sensors=fn.needs_sensors)
    assert fn.needs_sensors == (task_name == "jump")
    assert ep.inputs.shape == (TINY.episode_len, biped.dof)
    assert ep.rewards.shape == (TINY.episode_len * TINY.interval,)
    assert ep.result == pytest.approx(ep.rewards.mean(), rel=1e-15)


class _StubRollout:
    """Stands in for mujoco.rollout.Rollout: zero states, right shapes, no physics."""

    calls: list = []

    def __init__(self, nthread=None):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def rollout(self, model, datas, initial_state, control, initial_warmstart=None):
        n, steps = control.shape[0], control.shape[1]
        type(self).calls.append((n, steps))
        nstate = mujoco.mj_stateSize(model, STATE_SPEC)
        return np.zeros((n, steps, nstate)), np.zeros((n, steps, model.nsensordata))


@pytest.mark.parametrize("task_name, expected", [("flat", 2_230_272), ("jump", 2_230_272 + 512 + 128 * 64)])
def test_paper_step_count_with_stubbed_rollouts(biped, monkeypatch, task_name, expected):
    """The paper preset end to end (129 updates, 128 control steps) with stubbed planner
    rollouts; the main simulation is real. Counts the steps the planner asks for."""
    _StubRollout.calls = []
    # only the planner's runner is stubbed: the main simulation (moghs.control.simulation)
    # keeps the real rollout()
    monkeypatch.setattr(planner_mod, "mj_rollout", types.SimpleNamespace(Rollout=_StubRollout))
    world, fn = task_world(task_name, biped)
    cfg = planner_preset("paper")
    ep = plan_episode(world, fn, cfg, 16, seed=0, threads=1)
    extra = 1 if fn.needs_sensors else 0
    assert _StubRollout.calls[0] == (512, 256 + extra)
    assert _StubRollout.calls[1:] == [(64, 256 + extra)] * 128
    assert ep.physics_steps == expected
    assert len(ep.rewards) == 2048


def test_zero_dof_episode_counts_only_main_steps(single_link):
    world, fn = task_world("flat", single_link)
    ep = plan_episode(world, fn, TINY, TINY.horizon, seed=0)
    assert ep.physics_steps == TINY.episode_len * TINY.interval
    assert ep.inputs.shape == (TINY.episode_len, 0)


# --------------------------------------------------------------------------- determinism, replay


@pytest.fixture(scope="module")
def biped_episodes(biped):
    world, fn = task_world("flat", biped)
    return {
        (0, 1): plan_episode(world, fn, TINY, TINY.horizon, seed=0, threads=1),
        (0, 2): plan_episode(world, fn, TINY, TINY.horizon, seed=0, threads=2),
        (1, 2): plan_episode(world, fn, TINY, TINY.horizon, seed=1, threads=2),
    }


def test_same_seed_same_episode(biped, biped_episodes):
    world, fn = task_world("flat", biped)
    again = plan_episode(world, fn, TINY, TINY.horizon, seed=0, threads=2)
    first = biped_episodes[(0, 2)]
    np.testing.assert_array_equal(again.inputs, first.inputs)
    np.testing.assert_array_equal(again.rewards, first.rewards)
    assert again.result == first.result


def test_thread_count_does_not_change_the_episode(biped_episodes):
    a, b = biped_episodes[(0, 1)], biped_episodes[(0, 2)]
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.rewards, b.rewards)


def test_other_seed_other_episode(biped_episodes):
    a, b = biped_episodes[(0, 2)], biped_episodes[(1, 2)]
    assert not np.array_equal(a.inputs, b.inputs)
    assert a.result != b.result


def test_inputs_move_the_joints(biped_episodes):
    """Not a degenerate planner: inputs are non-zero and unclipped radians."""
    inputs = biped_episodes[(0, 2)].inputs
    assert np.abs(inputs).max() > 0.01


def test_replay_repeats_rewards_exactly(biped, biped_episodes):
    world, fn = task_world("flat", biped)
    ep = biped_episodes[(0, 2)]
    again = replay_episode(world, fn, ep.inputs, TINY.interval)
    assert again.valid
    np.testing.assert_array_equal(again.rewards, ep.rewards)
    assert again.result == ep.result
    assert again.physics_steps == TINY.episode_len * TINY.interval


def test_task_replay_through_evaluate(biped):
    """Task.evaluate with saved inputs: the same reward as the planned run, no planning."""
    pre = presimulate(biped)
    task = get_task("flat")
    planned = task.evaluate(biped, pre, seed=3, planner=TINY, threads=1)
    replayed = task.evaluate(biped, pre, seed=99, planner=TINY, threads=1, inputs=planned.inputs)
    assert planned.valid and replayed.valid
    assert replayed.reward == planned.reward
    assert replayed.physics_steps == TINY.episode_len * TINY.interval < planned.physics_steps


def test_mppi_update_weights_are_softmax_of_returns(biped):
    """§6.3: U ← Σ w_k X_k / Σ w_k with w_k = exp(κ(R_k − max R)); R = discounted step sums."""
    world, _ = task_world("flat", biped)
    recorded = {}

    def fn(states, sensors):
        r = np.linspace(0, 1, states.shape[0])[:, None] * np.ones(states.shape[:2])
        recorded["r"] = r
        return r
    reward = make_reward(fn)
    cfg = PlannerConfig(first_samples=6, samples=6, horizon=4, interval=4, episode_len=1, kappa=0.5)
    main = MainSimulation(world, reward, cfg.interval)
    with mj_rollout.Rollout(nthread=1) as runner:
        planner = MPPI(world, reward, cfg, 4, seed=11, runner=runner, threads=1)
        rng = np.random.default_rng([11, 0])
        x = planner.sampler.sample(planner.plan, planner.history, 6, rng)
        planner.update(main.state, main.data.qacc_warmstart, 6)
    discount = np.repeat(cfg.gamma ** np.arange(4), cfg.interval)
    returns = recorded["r"] @ discount
    w = np.exp(cfg.kappa * (returns - returns.max()))
    np.testing.assert_allclose(planner.plan, np.tensordot(w, x, axes=1) / w.sum(), rtol=1e-12)
    assert planner.physics_steps == 6 * 4 * 4


def test_advance_shifts_plan_and_history(biped):
    world, fn = task_world("flat", biped)
    with mj_rollout.Rollout(nthread=1) as runner:
        planner = MPPI(world, fn, TINY, 4, seed=0, runner=runner, threads=1)
    plan = np.arange(biped.dof * 4, dtype=float).reshape(biped.dof, 4) + 1
    planner.plan = plan.copy()
    history = -np.arange(biped.dof * 4, dtype=float).reshape(biped.dof, 4)
    planner.history = history.copy()
    u = planner.advance()
    np.testing.assert_array_equal(u, plan[:, 0])
    np.testing.assert_array_equal(planner.plan, np.concatenate([plan[:, 1:], np.zeros((biped.dof, 1))], 1))
    np.testing.assert_array_equal(planner.history, np.concatenate([history[:, 1:], plan[:, :1]], 1))


def test_default_threads():
    assert default_threads(3) == 3
    assert default_threads(0) >= 1


# --------------------------------------------------------------------------- zero-DOF robot


def test_zero_dof_robot_scores_four_per_step(single_link):
    world, fn = task_world("flat", single_link)
    assert world.dof == 0
    cfg = planner_preset("tiny")
    ep = plan_episode(world, fn, cfg, cfg.horizon, seed=0)
    assert ep.valid
    assert len(ep.rewards) == cfg.episode_len * cfg.interval
    assert np.abs(ep.rewards - 4.0).max() < 1e-6, np.abs(ep.rewards - 4.0).max()
    # it still rests upright at the end
    main = MainSimulation(world, fn, cfg.interval)
    for _ in range(cfg.episode_len):
        main.step(np.zeros(0))
    q = world.root_qpos(main.state)
    np.testing.assert_allclose(np.abs(q[3:]), (0.0, 0.0, 1.0, 0.0), atol=1e-6)
    assert q[1] == pytest.approx(single_link.links[0].radius, abs=1e-3)


# --------------------------------------------------------------------------- post-step rewards


def flat_reward_reference(model, data, body) -> float:
    """−2·d_x + 2·u_y + 2·v_x from MuJoCo's kinematics (xmat, object velocity)."""
    mujoco.mj_forward(model, data)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
    rot = data.xmat[body].reshape(3, 3)
    return -2.0 * rot[0, 0] + 2.0 * rot[1, 1] + 2.0 * vel[3]


def test_tumbling_body_rewards_are_post_step(single_link):
    """A single link thrown up and spinning: reward k is the reward of the state after step k."""
    world, fn = task_world("flat", single_link)
    m = world.model
    main = MainSimulation(world, fn, 16)
    main.data.qvel[:] = [0.5, 1.0, 0.2, 3.0, -2.0, 1.0]  # world linear, body angular
    main.state = world.get_state(main.data)
    ref = mujoco.MjData(m)
    mujoco.mj_setState(m, ref, main.state, STATE_SPEC)
    body = m.body(world.names.root).id
    got, post, pre = [], [], []
    for _ in range(8):
        r, reason = main.step(np.zeros(0))
        assert reason is None
        got.extend(r)
        for _ in range(16):
            pre.append(flat_reward_reference(m, ref, body))
            mujoco.mj_step(m, ref)
            post.append(flat_reward_reference(m, ref, body))
    got, post, pre = map(np.asarray, (got, post, pre))
    np.testing.assert_allclose(got, post, rtol=0, atol=1e-9)
    assert np.abs(got - pre).max() > 1e-3  # a one-step lag would be caught


def test_robot_rewards_are_post_step(biped):
    """The same with a robot driven by inputs: main-simulation rewards vs an mj_step loop."""
    world, fn = task_world("flat", biped)
    m = world.model
    inputs = np.random.default_rng(4).normal(0, 0.6, (6, biped.dof))
    ep = replay_episode(world, fn, inputs, 16)
    ref = world.initial_data()
    body = m.body(world.names.root).id
    expected = []
    for u in inputs:
        ref.ctrl[:] = u
        for _ in range(16):
            mujoco.mj_step(m, ref)
            expected.append(flat_reward_reference(m, ref, body))
    np.testing.assert_allclose(ep.rewards, expected, rtol=0, atol=1e-9)


def lowest_point_reference(world, model, data) -> float:
    """Lowest point of all link capsules from geom_xpos / geom_xmat (capsule axis = geom z)."""
    low = np.inf
    for link, gname in zip(world.robot.links, world.names.geoms):
        g = model.geom(gname).id
        centre = data.geom_xpos[g]
        axis_y = data.geom_xmat[g].reshape(3, 3)[1, 2]
        low = min(low, centre[1] - abs(axis_y) * link.length / 2.0 - link.radius)
    return low


class _Recorder:
    """Wraps a reward function and keeps what it was called with."""

    def __init__(self, fn):
        self.fn, self.needs_sensors, self.calls = fn, fn.needs_sensors, []

    def __call__(self, states, sensors):
        self.calls.append((states.copy(), None if sensors is None else sensors.copy()))
        return self.fn(states, sensors)


def check_sensors_match_states(world, states, sensors, rows):
    m = world.model
    data = mujoco.MjData(m)
    extent = LinkExtent(world)
    from_sensors = extent.lowest(sensors)
    for t in rows:
        mujoco.mj_setState(m, data, states[t], STATE_SPEC)
        mujoco.mj_forward(m, data)
        assert from_sensors[t] == pytest.approx(lowest_point_reference(world, m, data), abs=1e-9), t


def test_jump_sensors_are_post_step_in_main_simulation(biped):
    world, fn = task_world("jump", biped)
    rec = _Recorder(fn)
    inputs = np.random.default_rng(5).normal(0, 0.8, (5, biped.dof))
    replay_episode(world, rec, inputs, 16)
    assert len(rec.calls) == 5
    for states, sensors in rec.calls:
        assert states.shape[:2] == sensors.shape[:2] == (1, 16)
        check_sensors_match_states(world, states[0], sensors[0], range(16))
    # and the lowest point does change over the episode (the check is not vacuous)
    lows = np.concatenate([LinkExtent(world).lowest(s[0]) for _, s in rec.calls])
    assert np.ptp(lows) > 1e-4


def test_jump_sensors_are_post_step_in_planner_rollouts(biped):
    world, fn = task_world("jump", biped)
    rec = _Recorder(fn)
    cfg = PlannerConfig(first_samples=4, samples=4, horizon=3, interval=8, episode_len=2)
    plan_episode(world, rec, cfg, cfg.horizon, seed=0, threads=1)
    planner_calls = [c for c in rec.calls if c[0].shape[0] == 4]
    assert len(planner_calls) == 1 + cfg.episode_len
    for states, sensors in planner_calls:
        assert states.shape[1] == sensors.shape[1] == cfg.horizon * cfg.interval
        for k in (0, 3):
            check_sensors_match_states(world, states[k], sensors[k], [0, 1, 7, 12, 23])


def test_jump_reward_matches_formula(biped):
    """r = −2·d_x + 2·u_y + 20·max(y_low, 0) on post-step states (§8 task 4)."""
    world, fn = task_world("jump", biped)
    m = world.model
    inputs = np.random.default_rng(6).normal(0, 0.8, (3, biped.dof))
    ep = replay_episode(world, fn, inputs, 16)
    ref = world.initial_data()
    body = m.body(world.names.root).id
    expected = []
    for u in inputs:
        ref.ctrl[:] = u
        for _ in range(16):
            mujoco.mj_step(m, ref)
            mujoco.mj_forward(m, ref)
            rot = ref.xmat[body].reshape(3, 3)
            low = lowest_point_reference(world, m, ref)
            expected.append(-2 * rot[0, 0] + 2 * rot[1, 1] + 20 * max(low, 0.0))
    np.testing.assert_allclose(ep.rewards, expected, rtol=0, atol=1e-9)
