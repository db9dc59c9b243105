"""The planner options (moghs.control.planner) on real rollouts of small robots.

- the default options reproduce, bit for bit, episodes recorded with the planner as it
  was before the options existed (fixtures/default_planner_v1.json, README "Flat" design,
  flat and jump), built from the ``paper`` preset;
- every update is ONE ``mujoco.rollout`` call for all its samples, for every sampler,
  parameterisation and replan interval; the updates come at the control steps 0, R, 2R, …;
  ``physics_steps_per_evaluation`` equals the counter (plus one step per rollout for a
  sensor reward, which it leaves out);
- ps: sample 0 is the unperturbed plan and the new plan is the best sample, so its
  predicted return, checked by an independent rollout, is never below the old plan's;
- cem: the new plan is the mean of the ``elites`` best samples; with one elite it is the
  best sample (without the nominal among one-input-per-step samples; in knot mode, where
  sample 0 is the nominal for every rule, cem with one elite is ps);
- with replan R the applied inputs between updates are the plan's first R inputs;
- ``run_episode`` runs any :class:`Planner`; horizon-dependent options are checked against
  the task's horizon when the config leaves it None.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mujoco import rollout as mj_rollout

import moghs.control.planner as planner_mod
from conftest import README_DESIGNS
from moghs.config import ConfigError
from moghs.control import MPPI, PlannerConfig, plan_episode, planner_preset, replay_episode
from moghs.control.config import (physics_steps_per_evaluation, update_steps,
                                  updates_per_episode)
from moghs.control.planner import Planner, SamplingPlanner, run_episode
from moghs.control.simulation import MainSimulation
from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot, presimulate
from moghs.sim.world import STATE_SPEC, build_world
from moghs.tasks import get_task

FIXTURE = Path(__file__).parent / "fixtures" / "default_planner_v1.json"
RECORDED = json.loads(FIXTURE.read_text())
BIPED = [0, 7, 6, 2, 17, 8, 5]  # 5 links, 2 DOF
BASE = dict(first_samples=6, samples=4, horizon=4, interval=4, episode_len=5)
# The biped at rest is a local optimum over such short horizons (no sample beats the zero
# plan), so the tests of what a sampler chooses use the README "Flat" design (11 DOF),
# for which most samples of most updates differ from the plan in return.


@pytest.fixture(scope="module")
def grammar():
    return load_grammar("terrestrial")


@pytest.fixture(scope="module")
def biped(grammar):
    return build_normalized_robot(grammar.derive(BIPED))


def task_world(task_name, robot, pre=None):
    task = get_task(task_name)
    world = task.build_world(robot, pre if pre is not None else presimulate(robot))
    return world, task.reward_fn(world)


class RecordingRunner:
    """A ``mujoco.rollout.Rollout`` that keeps the start state and controls of every call."""

    def __init__(self, nthread=None):
        self.inner, self.calls, self.timesteps = mj_rollout.Rollout(nthread=nthread), [], []

    def __enter__(self):
        self.inner.__enter__()
        return self

    def __exit__(self, *exc):
        return self.inner.__exit__(*exc)

    def rollout(self, model, datas, initial_state, control, initial_warmstart=None):
        self.calls.append((initial_state.copy(), control.copy()))
        self.timesteps.append(model.opt.timestep)
        return self.inner.rollout(model, datas, initial_state, control,
                                  initial_warmstart=initial_warmstart)


@pytest.fixture
def runners(monkeypatch):
    """The runners plan_episode makes, recording (the main simulation is not one of them)."""
    made = []

    def make(nthread=None):
        made.append(RecordingRunner(nthread))
        return made[-1]
    monkeypatch.setattr(planner_mod, "mj_rollout", types.SimpleNamespace(Rollout=make))
    return made


class ReturnRecorder:
    """Wraps a reward function and keeps the rewards of the planner's rollouts."""

    def __init__(self, fn, rollout_steps):
        self.fn, self.needs_sensors, self.steps, self.rewards = fn, fn.needs_sensors, rollout_steps, []

    def __call__(self, states, sensors):
        r = self.fn(states, sensors)
        if states.shape[1] == self.steps:
            self.rewards.append(r.copy())
        return r


def discount(cfg, horizon):
    return np.repeat(cfg.gamma ** np.arange(horizon), cfg.interval)


def independent_return(world, fn, cfg, state, warm, inputs):
    """Discounted return of one plan [dof, H] from ``state``, in its own rollout."""
    ctrl = np.repeat(inputs.T[None], cfg.interval, axis=1)
    states, _ = mj_rollout.rollout(world.model, mujoco.MjData(world.model), state[None], ctrl,
                                   initial_warmstart=warm[None])
    return float(fn(states, None)[0] @ discount(cfg, inputs.shape[1]))


def updates_of(world, fn, cfg, seed=0):
    """Run an episode by hand; per update: (state, warm start, plan before [dof, H],
    samples [n, dof, H], returns [n], plan after [dof, H])."""
    H = cfg.horizon
    rec = ReturnRecorder(fn, H * cfg.interval)
    main = MainSimulation(world, fn, cfg.interval)
    out = []
    with RecordingRunner(1) as runner:
        planner = SamplingPlanner(world, rec, cfg, H, seed, runner, 1)

        def update(n):
            state, warm = main.state.copy(), main.data.qacc_warmstart.copy()
            before = planner.nominal_inputs().copy()
            planner.update(main.state, main.data.qacc_warmstart, n)
            x = runner.calls[-1][1][:, ::cfg.interval].transpose(0, 2, 1)
            returns = rec.rewards[-1] @ discount(cfg, H)
            out.append((state, warm, before, x, returns, planner.nominal_inputs().copy()))
        update(cfg.first_samples)
        for _ in range(cfg.episode_len):
            update(cfg.samples)
            main.step(planner.advance())
    assert len(runner.calls) == 1 + cfg.episode_len
    return out


# --------------------------------------------------------------------------- the defaults


@pytest.fixture(scope="module")
def flat_design(grammar):
    robot = build_normalized_robot(grammar.derive(README_DESIGNS["Flat"]))
    return robot, presimulate(robot)


@pytest.mark.parametrize("case", RECORDED["cases"], ids=lambda c: f"{c['task']}-seed{c['seed']}")
def test_default_options_reproduce_the_recorded_episodes(flat_design, case):
    cfg = planner_preset("paper", RECORDED["config"])
    assert cfg == PlannerConfig(**RECORDED["config"])
    assert (cfg.sampler, cfg.elites, cfg.knots, cfg.interpolation, cfg.replan) == \
        ("mppi", None, 0, None, 1)
    # The planner is pinned, not the physics: rebuild the world the episodes were recorded in.
    assert RECORDED["world_version"] == 1
    task = get_task(case["task"])
    motors = dataclasses.replace(task.motors(), stiffness=30.0)  # world version 1's motors
    world = build_world(flat_design[0], task.config.terrain, motors,
                        link_sensors=task.needs_sensors(), presim=flat_design[1])
    fn = task.reward_fn(world)
    assert fn.needs_sensors == case["needs_sensors"]
    ep = plan_episode(world, fn, cfg, cfg.horizon, seed=case["seed"], threads=RECORDED["threads"])
    assert ep.valid == case["valid"]
    assert ep.physics_steps == case["physics_steps"]
    assert np.array_equal(ep.inputs, np.array(case["inputs"]))
    assert np.array_equal(ep.rewards, np.array(case["rewards"]))


# --------------------------------------------------------------------------- rollouts and steps

VARIANTS = [
    {}, {"sampler": "ps"}, {"sampler": "cem", "elites": 2},
    {"knots": 3, "interpolation": "zero"}, {"knots": 4, "interpolation": "cubic", "sampler": "ps"},
    {"knots": 2, "interpolation": "linear", "sampler": "cem", "elites": 3},
    {"replan": 2}, {"replan": 3, "sampler": "ps"},
    {"replan": 4, "knots": 3, "interpolation": "linear", "sampler": "cem", "elites": 1},
]


def _name(options):
    return ",".join(f"{k}={v}" for k, v in options.items()) or "default"


@pytest.mark.parametrize("options", VARIANTS, ids=_name)
def test_every_update_is_one_rollout_and_the_steps_match_the_formula(biped, runners, options):
    cfg = PlannerConfig(**BASE, **options)
    world, fn = task_world("flat", biped)
    ep = plan_episode(world, fn, cfg, cfg.horizon, seed=0, threads=1)
    assert ep.valid, ep.reason
    assert len(runners) == 1
    calls = runners[0].calls
    R, L, H, k = cfg.replan, cfg.episode_len, cfg.horizon, cfg.interval
    assert len(calls) == updates_per_episode(cfg) == 1 + math.ceil(L / R)
    shapes = [(6, H * k, biped.dof)] + [(4, H * k, biped.dof)] * (len(calls) - 1)
    assert [c[1].shape for c in calls] == shapes
    # the updates start from the main simulation at control steps 0 (twice), R, 2R, …
    times = [c[0][0, world.offsets["time"]] for c in calls]
    expected = [0] + [j * k * world.model.opt.timestep for j in range(0, L, R)]
    np.testing.assert_allclose(times, expected, rtol=0, atol=1e-12)
    assert list(update_steps(cfg)) == list(range(0, L, R))
    steps = 6 * H * k + math.ceil(L / R) * 4 * H * k + L * k
    assert ep.physics_steps == physics_steps_per_evaluation(cfg, H) == steps
    assert ep.inputs.shape == (L, biped.dof) and ep.rewards.shape == (L * k,)


@pytest.mark.parametrize("options", [{"plan_timestep": 2}, {"plan_timestep": 4},
                                     {"plan_timestep": 2, "replan": 2, "sampler": "ps"}], ids=_name)
def test_a_coarse_planning_model_rolls_out_the_same_time_in_fewer_steps(biped, runners, options):
    cfg = PlannerConfig(**BASE, **options)
    world, fn = task_world("flat", biped)
    ep = plan_episode(world, fn, cfg, cfg.horizon, seed=0, threads=1)
    assert ep.valid, ep.reason
    dt, p, H, k = world.model.opt.timestep, cfg.plan_timestep, cfg.horizon, cfg.interval
    calls, timesteps = runners[0].calls, runners[0].timesteps
    assert timesteps == [p * dt] * len(calls) == [p * dt] * updates_per_episode(cfg)
    assert world.model.opt.timestep == dt  # the world itself is untouched
    # a plan's control step is interval / p coarse steps, each holding that step's input
    assert [c[1].shape for c in calls] == [(6, H * k // p, biped.dof)] + \
        [(4, H * k // p, biped.dof)] * (len(calls) - 1)
    per_step = calls[1][1].reshape(4, H, k // p, biped.dof)
    assert np.array_equal(per_step, np.repeat(per_step[:, :, :1], k // p, axis=2))
    rollouts = cfg.first_samples + (updates_per_episode(cfg) - 1) * cfg.samples
    assert ep.physics_steps == physics_steps_per_evaluation(cfg, H) == \
        rollouts * H * k // p + cfg.episode_len * k
    # the main simulation, whose rewards are reported, keeps the world's step
    assert ep.rewards.shape == (cfg.episode_len * k,)
    assert ep.physics_steps < physics_steps_per_evaluation(PlannerConfig(**BASE), H)


class ConstantReward:
    needs_sensors = False

    def __call__(self, states, sensors):
        return np.ones(states.shape[:2])


class KeepPlan:
    """An update rule that records the returns it is given and keeps the plan."""
    keeps_nominal = False

    def __init__(self):
        self.returns = []

    def choose(self, params, returns):
        self.returns.append(returns.copy())
        return None


def test_a_coarse_rollouts_returns_keep_their_scale(biped):
    """A coarse step stands for plan_timestep fine ones, so a constant reward earns the same
    return at every plan_timestep (MPPI's temperature keeps its meaning)."""
    world, _ = task_world("flat", biped)
    got = {}
    for p in (1, 2, 4):
        cfg = PlannerConfig(**BASE, plan_timestep=p)
        rule = KeepPlan()
        with mj_rollout.Rollout(nthread=1) as runner:
            planner = SamplingPlanner(world, ConstantReward(), cfg, cfg.horizon, 0, runner, 1,
                                      rule=rule)
            data = world.initial_data()
            planner.update(world.get_state(data), data.qacc_warmstart, 3)
        got[p] = rule.returns[0]
    expected = np.repeat(cfg.gamma ** np.arange(cfg.horizon), cfg.interval).sum()
    for p, returns in got.items():
        np.testing.assert_allclose(returns, expected, rtol=1e-12, err_msg=f"plan_timestep {p}")


def test_the_planning_model_is_a_coarser_copy_of_the_same_servo(flat_design):
    """The coarse model is a copy (the world's model keeps its step) with the same motor
    gains, so the same inputs move the joints about as the world does."""
    world, _ = task_world("flat", *flat_design)
    assert planner_mod.planning_model(world.model, 1) is world.model
    coarse = planner_mod.planning_model(world.model, 2)
    assert coarse is not world.model
    assert coarse.opt.timestep == 2 * world.model.opt.timestep
    assert world.model.opt.timestep == pytest.approx(1 / 240)
    np.testing.assert_array_equal(coarse.actuator_gainprm, world.model.actuator_gainprm)
    np.testing.assert_array_equal(coarse.actuator_biasprm, world.model.actuator_biasprm)
    data = world.initial_data()
    state = world.get_state(data)
    rng = np.random.default_rng(0)
    u = np.repeat(rng.normal(0.0, 0.3, (1, 8, world.dof)), 16, axis=1)  # 8 control steps
    fine, _ = mj_rollout.rollout(world.model, mujoco.MjData(world.model), state[None], u)
    half, _ = mj_rollout.rollout(coarse, mujoco.MjData(coarse), state[None], u[:, ::2])
    q_fine, q_half = world.joint_positions(fine[0, 1::2]), world.joint_positions(half[0])
    moved = np.abs(q_fine - world.joint_positions(state[None])).max()
    assert moved > 0.1  # the joints really move
    assert np.abs(q_half - q_fine).max() < 0.2 * moved
    np.testing.assert_allclose(half[0, -1, world.offsets["time"]],
                               fine[0, -1, world.offsets["time"]], rtol=0, atol=1e-9)


@pytest.mark.parametrize("options", [{}, {"replan": 2, "knots": 3, "interpolation": "cubic",
                                          "sampler": "ps"}])
def test_a_sensor_reward_adds_one_step_per_rollout(biped, options):
    cfg = PlannerConfig(**BASE, **options)
    world, fn = task_world("jump", biped)
    assert fn.needs_sensors
    ep = plan_episode(world, fn, cfg, cfg.horizon, seed=0, threads=1)
    assert ep.valid, ep.reason
    rollouts = cfg.first_samples + (updates_per_episode(cfg) - 1) * cfg.samples
    assert ep.physics_steps == physics_steps_per_evaluation(cfg, cfg.horizon) + rollouts


def test_physics_steps_of_the_paper_planner():
    paper = planner_preset("paper")
    assert physics_steps_per_evaluation(paper, 16) == 2_230_272  # spec evaluation.md §6.8
    assert physics_steps_per_evaluation(paper, 32) == 4_458_496
    every4 = planner_preset("paper", {"replan": "4"})
    assert physics_steps_per_evaluation(every4, 16) == 512 * 256 + 32 * 64 * 256 + 128 * 16
    assert physics_steps_per_evaluation(planner_preset("tiny")) == (16 * 64 + 16 * 16 * 64
                                                                      + 16 * 16)
    with pytest.raises(ConfigError, match="horizon"):
        physics_steps_per_evaluation(paper)  # the paper's horizon is the task's
    with pytest.raises(ConfigError, match="field 'replan'"):
        physics_steps_per_evaluation(planner_preset("paper", {"replan": "20"}), 16)


# --------------------------------------------------------------------------- samplers


@pytest.mark.parametrize("options", [{}, {"knots": 3, "interpolation": "cubic"}])
def test_ps_never_picks_a_plan_predicted_worse_than_keeping_the_plan(flat_design, options):
    cfg = PlannerConfig(**{**BASE, "samples": 6, "episode_len": 6}, sampler="ps", **options)
    world, fn = task_world("flat", *flat_design)
    changed = 0
    for state, warm, before, x, returns, after in updates_of(world, fn, cfg):
        np.testing.assert_array_equal(x[0], before)  # sample 0: the plan, unperturbed
        best = int(np.argmax(returns))
        np.testing.assert_allclose(after, x[best], rtol=0, atol=1e-13)
        assert returns[best] >= returns[0]
        # checked on its own: the new plan's return from this state is at least the old one's
        new = independent_return(world, fn, cfg, state, warm, after)
        old = independent_return(world, fn, cfg, state, warm, before)
        assert new >= old - 1e-9
        changed += best != 0
    assert changed >= 3  # the samples do win: the check is not vacuous


@pytest.mark.parametrize("options", [{}, {"knots": 3, "interpolation": "linear"}])
@pytest.mark.parametrize("elites", [1, 3])
def test_cem_plan_is_the_mean_of_the_elite_samples(flat_design, options, elites):
    cfg = PlannerConfig(**BASE, sampler="cem", elites=elites, **options)
    world, fn = task_world("flat", *flat_design)
    nominal_sampled = []
    for _, _, before, x, returns, after in updates_of(world, fn, cfg):
        top = np.argsort(-returns, kind="stable")[:elites]
        np.testing.assert_allclose(after, x[top].mean(axis=0), rtol=0, atol=1e-12)
        if elites == 1:
            np.testing.assert_allclose(after, x[np.argmax(returns)], rtol=0, atol=1e-13)
        nominal_sampled.append(np.array_equal(x[0], before))
    # one input per step: RoboGrammar's samples, the nominal not among them; knots: sample 0
    assert all(nominal_sampled) == bool(options) and any(nominal_sampled) == bool(options)


def test_cem_with_one_elite_is_ps_in_knot_mode(flat_design):
    world, fn = task_world("flat", *flat_design)
    knots = dict(BASE, knots=3, interpolation="zero")
    cem = plan_episode(world, fn, PlannerConfig(**knots, sampler="cem", elites=1), 4, seed=2, threads=1)
    ps = plan_episode(world, fn, PlannerConfig(**knots, sampler="ps"), 4, seed=2, threads=1)
    mppi = plan_episode(world, fn, PlannerConfig(**knots), 4, seed=2, threads=1)
    np.testing.assert_array_equal(cem.inputs, ps.inputs)
    np.testing.assert_array_equal(cem.rewards, ps.rewards)
    assert not np.array_equal(mppi.inputs, ps.inputs)


def test_samplers_give_different_episodes(flat_design):
    world, fn = task_world("flat", *flat_design)
    eps = {s: plan_episode(world, fn, PlannerConfig(**BASE, **o), 4, seed=0, threads=1)
           for s, o in [("mppi", {}), ("ps", {"sampler": "ps"}),
                        ("cem", {"sampler": "cem", "elites": 2})]}
    for a, b in [("mppi", "ps"), ("mppi", "cem"), ("ps", "cem")]:
        assert not np.array_equal(eps[a].inputs, eps[b].inputs), (a, b)


# --------------------------------------------------------------------------- replanning


@pytest.mark.parametrize("options", [{}, {"knots": 3, "interpolation": "cubic"},
                                     {"knots": 4, "interpolation": "zero", "sampler": "ps"}])
def test_between_updates_the_plan_runs_as_planned(flat_design, monkeypatch, options):
    cfg = PlannerConfig(**{**BASE, "episode_len": 7}, replan=3, **options)
    plans = []
    real_update = SamplingPlanner.update

    def update(self, state, warmstart, n):
        real_update(self, state, warmstart, n)
        plans.append(self.nominal_inputs().copy())
    monkeypatch.setattr(SamplingPlanner, "update", update)
    world, fn = task_world("flat", *flat_design)
    ep = plan_episode(world, fn, cfg, cfg.horizon, seed=1, threads=1)
    assert ep.valid and len(plans) == 1 + 3  # first, then before control steps 0, 3, 6
    for plan, j in zip(plans[1:], [0, 3, 6]):
        ran = ep.inputs[j:j + 3]
        np.testing.assert_allclose(ran, plan[:, :len(ran)].T, rtol=0, atol=1e-13)
    # the later updates do replan (ps may keep a plan at one update, not at every one)
    assert (not np.allclose(ep.inputs[3], plans[1][:, 3])
            or not np.allclose(ep.inputs[6], plans[2][:, 3]))


# --------------------------------------------------------------------------- the interface


class HoldPlanner(Planner):
    """The smallest planner: always the same input; counts its updates."""

    def __init__(self, u):
        self.u, self.sizes = u, []

    def update(self, state, warmstart, n):
        self.sizes.append(n)
        self.updates += 1

    def advance(self):
        return self.u.copy()


def test_run_episode_runs_any_planner(biped):
    cfg = PlannerConfig(**{**BASE, "episode_len": 7}, replan=2)
    world, fn = task_world("flat", biped)
    u = np.array([0.3, -0.2])
    planner = HoldPlanner(u)
    ep = run_episode(planner, MainSimulation(world, fn, cfg.interval), cfg)
    assert planner.sizes == [6] + [4] * 4  # first_samples, then before steps 0, 2, 4, 6
    np.testing.assert_array_equal(ep.inputs, np.tile(u, (7, 1)))
    np.testing.assert_array_equal(ep.rewards, replay_episode(world, fn, ep.inputs, 4).rewards)
    assert ep.physics_steps == 7 * 4  # the planner rolled nothing out


@pytest.mark.parametrize("options, field", [({"replan": 5}, "replan"),
                                            ({"knots": 5, "interpolation": "linear"}, "knots")])
def test_options_are_checked_against_the_task_horizon(biped, options, field):
    cfg = PlannerConfig(**{**BASE, "horizon": None}, **options)  # accepted: horizon unknown
    world, fn = task_world("flat", biped)
    with pytest.raises(ConfigError, match=f"field '{field}'.*horizon"):
        plan_episode(world, fn, cfg, 4, seed=0, threads=1)
    assert plan_episode(world, fn, cfg, 5, seed=0, threads=1).valid


@pytest.mark.parametrize("options", [{"sampler": "ps"}, {"knots": 3, "interpolation": "zero"}])
def test_mppi_class_refuses_other_planners(biped, options):
    world, fn = task_world("flat", biped)
    with mj_rollout.Rollout(nthread=1) as runner:
        with pytest.raises(ConfigError, match="field 'sampler'"):
            MPPI(world, fn, PlannerConfig(**BASE, **options), 4, 0, runner, 1)


def test_state_spec_is_what_the_planner_rolls_out(biped):
    """The independent rollouts above read states in the planner's layout."""
    world, _ = task_world("flat", biped)
    assert mujoco.mj_stateSize(world.model, STATE_SPEC) == len(world.get_state(world.initial_data()))
