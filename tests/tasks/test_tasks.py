"""Tasks: the registry, overrides, objective values and rejection.

Spec evaluation.md §5, §7, §8, §10.4 item 9 and §12 items 2 and 9:

- the registry lists the seven MOGHS objectives and RoboGrammar's terrain tasks with kinds;
  unknown names raise UnknownTaskError listing the known ones; ``get_task(name, field=value)``
  overrides the task config and a bad field raises ConfigError naming it;
- objective values: a motionless upright link scores 4.0 per step, +1 m/s forward adds 2.0
  (checked on synthetic state arrays built with the world's own offsets and on a real run);
  the spin reward is +2·ω_y, counter-clockwise seen from above positive; design = 10/N_links;
  height is deterministic and grows with the robot's height;
- rejection: a result above ``result_bound``, an incomplete design, a self-colliding design
  and a blow-up (NaN, a MuJoCo warning, runaway speed or height) give valid False with a
  reason, never an exception.
"""

from __future__ import annotations

import random

import mujoco
import numpy as np
import pytest

from moghs.config import ConfigError
from moghs.control import planner_preset
from moghs.control.mppi import (MAX_ROOT_HEIGHT, MAX_ROOT_SPEED, MainSimulation, blow_up_reason,
                                replay_episode)
from moghs.grammar import load_grammar
from moghs.grammar.examples import README_DESIGNS
from moghs.robot import build_normalized_robot, presimulate
from moghs.robot.kinematics import mat_to_quat, quat_to_mat
from moghs.sim.world import build_world
from moghs.tasks import (KINDS, TASKS, TaskResult, UnknownTaskError, evaluate_design,
                         get_task, list_tasks)
from moghs.tasks.rewards import LinkExtent, dot_product_reward, root_axes, spin_rate

SINGLE_LINK = [0, 7, 6, 3]
BIPED = [0, 7, 6, 2, 17, 8, 5]
QUADRUPED = [0, 7, 1, 6, 10, 2, 2, 18, 18, 9, 9, 5, 5]
FLAT_DESIGN = README_DESIGNS["Flat"]
MOGHS_TASKS = {"flat": "mpc", "lowpower": "mpc", "wall": "mpc", "jump": "mpc", "spin": "mpc",
               "design": "design", "height": "passive"}
ROBOGRAMMAR_TERRAINS = ["flat", "ridged", "gap", "stepped", "wall", "frozen", "hill", "new_ridged",
                        "new_ridged2", "new_gap", "new_stepped1", "new_stepped2", "new_stepped3",
                        "new_stepped4", "new_wall"]
FLAT_W = dict(w_dir=(-2.0, 0.0, 0.0), w_up=(0.0, 2.0, 0.0), w_vel=(2.0, 0.0, 0.0))
SPAWN_QUAT = (0.0, 0.0, 1.0, 0.0)
QUICK = planner_preset("tiny")


@pytest.fixture(autouse=True)
def _mujoco_log_in_tmp(tmp_path, monkeypatch):
    """MuJoCo appends its warnings (the blow-up tests cause some) to ./MUJOCO_LOG.TXT."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


def robot_of(grammar, rules):
    robot = build_normalized_robot(grammar.derive(rules))
    return robot, presimulate(robot)


@pytest.fixture(scope="module")
def link_world(grammar):
    robot, pre = robot_of(grammar, SINGLE_LINK)
    return build_world(robot, "flat", presim=pre)


def synthetic_state(world, pos=(0.0, 0.045, 0.0), quat=SPAWN_QUAT, lin=(0.0, 0.0, 0.0),
                    ang_body=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A FULLPHYSICS state vector with the root set, built from the world's offsets."""
    s = np.zeros(world.offsets["size"])
    o = world.offsets["qpos"] + world.root_qpos_adr
    s[o:o + 3], s[o + 3:o + 7] = pos, quat
    v = world.offsets["qvel"] + world.root_qvel_adr
    s[v:v + 3], s[v + 3:v + 6] = lin, ang_body
    return s


# --------------------------------------------------------------------------- registry


def test_registry_lists_moghs_tasks_with_kinds():
    rows = {name: (kind, desc) for name, kind, desc in list_tasks()}
    for name, kind in MOGHS_TASKS.items():
        assert name in rows, name
        assert rows[name][0] == kind, (name, rows[name])
        assert rows[name][1], f"{name} has no description"
    assert all(kind in KINDS for kind, _ in rows.values())
    assert [n for n, _, _ in list_tasks()] == sorted(rows)


def test_registry_lists_robogrammar_terrains():
    for terrain in ROBOGRAMMAR_TERRAINS:
        task = get_task(terrain)
        assert task.kind == "mpc"
        assert task.config.terrain == terrain
    assert get_task("wall").config.horizon == get_task("new_wall").config.horizon == 32
    assert get_task("flat").config.horizon == 16
    assert set(TASKS) == set(MOGHS_TASKS) | set(ROBOGRAMMAR_TERRAINS)


def test_task_configs_follow_the_spec():
    flat = get_task("flat").config
    assert (flat.dir_weight, flat.up_weight, flat.vel_weight) == ((-2, 0, 0), (0, 2, 0), (2, 0, 0))
    assert flat.result_bound == 10.0 and flat.torque_scale == 1.0
    assert get_task("lowpower").config.torque_scale == 0.2
    assert get_task("lowpower").config.terrain == "flat"
    new = get_task("new_ridged").config
    assert (new.dir_weight, new.up_weight, new.vel_weight) == ((-1, 0, 0), (0, 1, 0), (8, 0, 0))
    assert get_task("jump").config.height_weight == 20.0
    assert get_task("jump").config.result_bound == 10.0
    assert get_task("spin").config.spin_weight == 2.0
    assert get_task("spin").config.result_bound == 20.0
    assert get_task("design").config.scale == 10.0
    height = get_task("height").config
    assert height.steps == 2048 and height.height_weight == 20.0 and height.result_bound is None


def test_unknown_task_lists_known_names():
    with pytest.raises(UnknownTaskError) as info:
        get_task("no_such_task")
    message = str(info.value)
    assert "no_such_task" in message
    for name in MOGHS_TASKS:
        assert name in message
    assert isinstance(info.value, KeyError) and isinstance(info.value, ValueError)


def test_unknown_task_in_evaluate_design_raises_before_work():
    with pytest.raises(UnknownTaskError):
        evaluate_design(SINGLE_LINK, ["flat", "nope"], planner=QUICK, parallel=False)


def test_overrides_change_the_config():
    task = get_task("flat", horizon=8, result_bound=None, vel_weight=(3.0, 0.0, 0.0))
    assert task.config.horizon == 8
    assert task.config.result_bound is None
    assert task.config.vel_weight == (3.0, 0.0, 0.0)
    assert get_task("flat").config.horizon == 16  # the default is untouched
    assert get_task("flat", horizon="12").config.horizon == 12  # strings are coerced (CLI)
    assert get_task("design", scale=5).config.scale == 5.0


@pytest.mark.parametrize("name, overrides, field", [
    ("flat", {"horizn": 3}, "horizn"),
    ("design", {"terrain": "flat"}, "terrain"),
    ("flat", {"horizon": "abc"}, "horizon"),
    ("jump", {"height_weight": "high"}, "height_weight"),
])
def test_bad_override_names_the_field(name, overrides, field):
    with pytest.raises(ConfigError, match=f"'{field}'"):
        get_task(name, **overrides)


# --------------------------------------------------------------------------- objective values


def test_upright_motionless_scores_four(link_world):
    s = synthetic_state(link_world)
    assert dot_product_reward(link_world, s, **FLAT_W) == 4.0
    assert get_task("flat").reward_fn(link_world)(s[None, None], None)[0, 0] == 4.0


def test_forward_one_metre_per_second_scores_six(link_world):
    s = synthetic_state(link_world, lin=(1.0, 0.0, 0.0))
    assert dot_product_reward(link_world, s, **FLAT_W) == 6.0
    # other velocity components and angular velocity do not count
    s2 = synthetic_state(link_world, lin=(1.0, -3.0, 2.0), ang_body=(1.0, 2.0, 3.0))
    assert dot_product_reward(link_world, s2, **FLAT_W) == 6.0
    backwards = synthetic_state(link_world, lin=(-1.0, 0.0, 0.0))
    assert dot_product_reward(link_world, backwards, **FLAT_W) == 2.0


def test_orientation_terms(link_world):
    # upside down (180° about x after the spawn turn): d_x = −1 → +2, u_y = −1 → −2
    rot = quat_to_mat(SPAWN_QUAT) @ np.diag([1.0, -1.0, -1.0])
    s = synthetic_state(link_world, quat=mat_to_quat(rot))
    assert dot_product_reward(link_world, s, **FLAT_W) == pytest.approx(0.0, abs=1e-12)
    # heading +x (no spawn turn): d_x = +1 → −2
    s = synthetic_state(link_world, quat=(1.0, 0.0, 0.0, 0.0))
    assert dot_product_reward(link_world, s, **FLAT_W) == pytest.approx(0.0, abs=1e-12)
    # root_axes are the first two columns of the rotation, also for unnormalised quaternions
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.normal(size=4)
        d, u, _ = root_axes(link_world, synthetic_state(link_world, quat=2.5 * q / np.linalg.norm(q)))
        rot = quat_to_mat(q)
        np.testing.assert_allclose(d, rot[:, 0], atol=1e-12)
        np.testing.assert_allclose(u, rot[:, 1], atol=1e-12)


def test_batched_rewards(link_world):
    states = np.stack([synthetic_state(link_world, lin=(v, 0.0, 0.0)) for v in (0.0, 0.5, 1.0)])
    states = np.stack([states, states])  # [2, 3, n]
    r = dot_product_reward(link_world, states, **FLAT_W)
    assert r.shape == (2, 3)
    np.testing.assert_array_equal(r, [[4.0, 5.0, 6.0]] * 2)


def test_spin_reward_sign(link_world):
    """ω about world +y (counter-clockwise seen from above, right-hand rule) is positive."""
    rng = np.random.default_rng(1)
    spin = get_task("spin").reward_fn(link_world)
    for quat in [SPAWN_QUAT, tuple(rng.normal(size=4)), tuple(rng.normal(size=4))]:
        rot = quat_to_mat(quat)
        omega_world = np.array([0.0, 1.5, 0.0])
        s = synthetic_state(link_world, quat=np.asarray(quat) / np.linalg.norm(quat),
                            ang_body=rot.T @ omega_world)  # free-joint ω is in the body frame
        assert spin_rate(link_world, s) == pytest.approx(1.5, abs=1e-12)
        assert spin(s[None, None], None)[0, 0] == pytest.approx(3.0, abs=1e-12)
        s_cw = synthetic_state(link_world, quat=np.asarray(quat) / np.linalg.norm(quat),
                               ang_body=-(rot.T @ omega_world))
        assert spin(s_cw[None, None], None)[0, 0] == pytest.approx(-3.0, abs=1e-12)
        # rotation about a horizontal world axis gives no spin reward
        s_roll = synthetic_state(link_world, quat=np.asarray(quat) / np.linalg.norm(quat),
                                 ang_body=rot.T @ np.array([2.0, 0.0, -1.0]))
        assert spin(s_roll[None, None], None)[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_spin_sign_counter_clockwise_from_above(link_world):
    """Physically: give the resting link a world angular velocity +y (right-hand rule about
    the up axis, i.e. counter-clockwise for a viewer above looking down). Its heading turns
    that way, and the spin reward of every simulated step is positive."""
    m = link_world.model
    data = link_world.initial_data()
    rot = data.xmat[m.body(link_world.names.root).id].reshape(3, 3).copy()
    data.qvel[link_world.root_qvel_adr + 3:link_world.root_qvel_adr + 6] = rot.T @ [0.0, 2.0, 0.0]
    heading0 = rot[:, 0].copy()
    states = []
    for _ in range(24):
        mujoco.mj_step(m, data)
        states.append(link_world.get_state(data))
    mujoco.mj_forward(m, data)
    heading = data.xmat[m.body(link_world.names.root).id].reshape(3, 3)[:, 0]
    # right-hand rotation about +y: (cross(heading0, heading))_y > 0
    assert np.cross(heading0, heading)[1] > 0.01  # friction on the floor slows it down
    rewards = get_task("spin").reward_fn(link_world)(np.array(states)[None], None)[0]
    assert np.all(rewards > 0)


@pytest.mark.parametrize("rules", [SINGLE_LINK, BIPED, QUADRUPED, FLAT_DESIGN])
def test_design_task_is_ten_over_links(grammar, rules):
    robot, pre = robot_of(grammar, rules)
    result = get_task("design").evaluate(robot, pre, 0, QUICK)
    assert result.valid and result.reason is None
    assert result.reward == 10.0 / len(robot.links)
    assert result.physics_steps == 0
    if rules == SINGLE_LINK:
        assert result.reward == 10.0


def test_motionless_link_scores_four_on_flat_end_to_end(grammar):
    robot, pre = robot_of(grammar, SINGLE_LINK)
    result = get_task("flat").evaluate(robot, pre, 0, QUICK)
    assert result.valid
    assert result.reward == pytest.approx(4.0, abs=1e-6)


@pytest.fixture(scope="module")
def height_results(grammar):
    out = {}
    for name, rules in [("link", SINGLE_LINK), ("quadruped", QUADRUPED)]:
        robot, pre = robot_of(grammar, rules)
        out[name] = [get_task("height").evaluate(robot, pre, seed, QUICK) for seed in (0, 1)]
    return out


def test_height_is_deterministic(height_results):
    for name, (a, b) in height_results.items():
        assert a.valid and b.valid, (name, a.reason, b.reason)
        assert a.reward == b.reward, name  # even with another seed: no planning
        assert a.physics_steps == b.physics_steps == 2048


def test_height_value_of_a_lying_link(height_results):
    """§8: a lying single link scores ≈ 4 + 20·0.09 = 5.8 (its top is at 2r = 0.09 m)."""
    assert height_results["link"][0].reward == pytest.approx(4.0 + 20 * 0.09, abs=0.01)


def test_taller_robot_scores_higher(height_results):
    assert height_results["quadruped"][0].reward > height_results["link"][0].reward + 1.0


def test_height_top_point_matches_geometry(grammar):
    """The highest point the height task reads equals the one from geom_xpos/geom_xmat."""
    robot, pre = robot_of(grammar, QUADRUPED)
    world = build_world(robot, "flat", presim=pre, link_sensors=True)
    m = world.model
    data = world.initial_data()
    for _ in range(30):
        mujoco.mj_step(m, data)
    mujoco.mj_forward(m, data)
    top = -np.inf
    for link, gname in zip(robot.links, world.names.geoms):
        g = m.geom(gname).id
        axis_y = data.geom_xmat[g].reshape(3, 3)[1, 2]
        top = max(top, data.geom_xpos[g][1] + abs(axis_y) * link.length / 2 + link.radius)
    assert LinkExtent(world).highest(data.sensordata[None]) == pytest.approx(top, abs=1e-12)


# --------------------------------------------------------------------------- rejection


def test_result_above_bound_is_invalid(grammar):
    robot, pre = robot_of(grammar, SINGLE_LINK)
    result = get_task("flat", result_bound=3.0).evaluate(robot, pre, 0, QUICK)  # it scores 4.0
    assert not result.valid
    assert result.reward is None
    assert "bound" in result.reason
    unbounded = get_task("flat", result_bound=None).evaluate(robot, pre, 0, QUICK)
    assert unbounded.valid and unbounded.reward == pytest.approx(4.0, abs=1e-6)


def test_result_bound_is_strictly_greater():
    """§5: a result *greater* than the bound is rejected; the bound itself is accepted."""
    task = get_task("flat")
    above = task._finish(10.5, True, None, 0.0, 0)
    assert isinstance(above, TaskResult)
    assert not above.valid and above.reward is None and "bound" in above.reason
    at_bound = task._finish(10.0, True, None, 0.0, 0)
    assert at_bound.valid and at_bound.reward == 10.0
    assert not hasattr(get_task("design").config, "result_bound")  # design tasks: no bound


def random_design(grammar, seed, max_steps=80):
    rng = random.Random(seed)
    g, seq = grammar.initial(), []
    while True:
        options = grammar.applicable(g)
        if not options:
            return seq, g
        if len(seq) >= max_steps:
            return None, None
        seq.append(rng.choice(options))
        g = grammar.apply(g, seq[-1])


@pytest.fixture(scope="module")
def self_colliding_rules(grammar):
    for seed in range(200):
        seq, g = random_design(grammar, seed)
        if seq is None:
            continue
        if presimulate(build_normalized_robot(g)).self_collision:
            return seq
    pytest.fail("no self-colliding design among 200 seeded random derivations")


def test_self_colliding_design_is_invalid_for_every_task(grammar, self_colliding_rules):
    names = list(MOGHS_TASKS)
    results = evaluate_design(self_colliding_rules, names, grammar, planner=QUICK, parallel=False)
    assert [r.task for r in results] == names
    for r in results:
        assert not r.valid, r.task
        assert r.reward is None
        assert "self-collision" in r.reason
        assert r.physics_steps == 0


def test_incomplete_design_is_invalid_for_every_task(grammar):
    names = list(MOGHS_TASKS)
    for rules in ([0], [0, 7], [0, 7, 6, 2]):
        results = evaluate_design(rules, names, grammar, planner=QUICK, parallel=False)
        for r in results:
            assert not r.valid and r.reward is None
            assert "not complete" in r.reason, r.reason


def test_valid_design_evaluates_in_order(grammar):
    results = evaluate_design(SINGLE_LINK, ["design", "flat", "height"], grammar, planner=QUICK,
                              parallel=False)
    assert [r.task for r in results] == ["design", "flat", "height"]
    assert all(r.valid for r in results)
    assert results[0].reward == 10.0
    assert results[1].reward == pytest.approx(4.0, abs=1e-6)
    d = results[1].as_dict()
    assert set(d) == {"task", "reward", "valid", "reason", "seconds", "physics_steps"}


def test_blow_up_reason_on_crafted_states(link_world):
    ok = synthetic_state(link_world)
    assert blow_up_reason(link_world, ok[None]) is None
    bad = ok.copy()
    bad[link_world.offsets["qvel"] + link_world.root_qvel_adr + 4] = np.nan
    assert "non-finite" in blow_up_reason(link_world, np.stack([ok, bad]))
    inf = ok.copy()
    inf[link_world.offsets["qpos"] + 2] = np.inf
    assert "non-finite" in blow_up_reason(link_world, inf[None])
    fast = synthetic_state(link_world, lin=(0.0, 0.0, MAX_ROOT_SPEED + 1.0))
    assert "speed" in blow_up_reason(link_world, np.stack([ok, fast]))
    high = synthetic_state(link_world, pos=(0.0, MAX_ROOT_HEIGHT + 0.5, 0.0))
    assert "height" in blow_up_reason(link_world, high[None])
    # a batch of rollouts [B, T, n]
    assert "non-finite" in blow_up_reason(link_world, np.stack([np.stack([ok, ok]), np.stack([ok, bad])]))


def test_blow_up_reason_reports_bad_acceleration_warning(link_world):
    data = link_world.initial_data()
    assert blow_up_reason(link_world, link_world.get_state(data)[None], data) is None
    data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
    assert "acceleration" in blow_up_reason(link_world, link_world.get_state(data)[None], data)


def test_nan_state_in_episode_is_invalid(grammar):
    """A main-simulation state that turns NaN ends the episode as invalid (no exception)."""
    robot, pre = robot_of(grammar, SINGLE_LINK)
    task = get_task("flat")
    world = task.build_world(robot, pre)
    fn = task.reward_fn(world)
    main = MainSimulation(world, fn, 16)
    main.data.qvel[0] = np.nan
    main.state = world.get_state(main.data)
    _, reason = main.step(np.zeros(0))
    assert reason is not None and "blow-up" in reason


def test_nan_inputs_are_a_blow_up(grammar):
    """§10.4 item 9: "Treat NaN, a warning, ... as a blow-up". Replaying NaN inputs (e.g. a
    corrupt --replay file) makes MuJoCo warn (mjWARN_BADCTRL); mujoco.rollout then stops
    stepping and repeats the last state, so without a check the episode looks like a robot
    standing still."""
    robot, pre = robot_of(grammar, BIPED)
    task = get_task("flat")
    inputs = np.full((4, robot.dof), np.nan)
    result = task.evaluate(robot, pre, 0, QUICK, inputs=inputs)
    assert not result.valid, (
        "BUG: NaN inputs give valid=True, reward "
        f"{result.reward!r}: the mjWARN_BADCTRL warning is ignored by blow_up_reason (it only "
        "checks mjWARN_BADQACC) and mujoco.rollout froze the state after the first step")
    assert result.reward is None and "blow-up" in result.reason


def test_frozen_rollout_after_warning_is_not_scored_as_motion(grammar):
    """The mechanism behind the NaN-inputs case: after a warning mujoco.rollout repeats the
    last state, so the per-step rewards are constant. Documented here as a fact of
    mujoco 4.0.1 that the blow-up check has to account for."""
    robot, pre = robot_of(grammar, BIPED)
    world = get_task("flat").build_world(robot, pre)
    fn = get_task("flat").reward_fn(world)
    ep = replay_episode(world, fn, np.full((2, robot.dof), np.nan), 16)
    if ep.valid:
        assert np.ptp(ep.rewards) == 0.0  # frozen: the same state 32 times


@pytest.mark.parametrize("task, own", [("flat", 16), ("wall", 32)])
def test_horizon_scale_plans_with_a_fraction_of_each_tasks_horizon(task, own):
    """horizon_scale 0.5 plans 8 control steps ahead on flat and 16 in the wall corridor."""
    from moghs.control.config import physics_steps_per_evaluation
    robot = build_normalized_robot(load_grammar().derive(QUADRUPED))
    cfg = planner_preset("paper", {"first_samples": 2, "samples": 2, "episode_len": 2,
                                   "horizon_scale": 0.5})
    res = get_task(task).evaluate(robot, presimulate(robot), 0, cfg, threads=1)
    assert res.physics_steps == physics_steps_per_evaluation(cfg, own // 2)


def test_a_worker_process_killed_while_planning_is_one_line_naming_the_task():
    """``moghs evaluate`` plans two tasks in worker processes of its own; one killed (the
    out-of-memory killer, a ``kill``) is a one-line error, not a broken pool's traceback."""
    from conftest import WorkerKiller
    from moghs.errors import MoghsError

    with WorkerKiller() as killer:
        with pytest.raises(MoghsError, match=r"^the worker process that planned task "
                                             r"'(flat|frozen)' died \(killed, or out of "
                                             r"memory\?\)$"):
            evaluate_design(README_DESIGNS["Flat"], ["flat", "frozen"],
                            planner=planner_preset("fast"), threads=2)
    assert killer.killed
