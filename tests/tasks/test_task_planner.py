"""A planner config's per-task settings (``task_warm_start_std``) reach the task they name
and no other, and name only tasks that plan."""

from __future__ import annotations

import pytest

from moghs.config import ConfigError
from moghs.control import planner_preset
from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot, presimulate
from moghs.tasks import check_planner_tasks, evaluate_robot, get_task

QUADRUPED = [0, 7, 1, 6, 10, 2, 2, 18, 18, 9, 9, 5, 5]


@pytest.fixture(scope="module")
def quadruped():
    robot = build_normalized_robot(load_grammar().derive(QUADRUPED))
    return robot, presimulate(robot)


def test_the_named_task_plans_with_its_own_noise_and_the_others_do_not(quadruped):
    robot, pre = quadruped
    own = planner_preset("tiny", {"task_warm_start_std": "spin:1.5"})
    spin = get_task("spin")
    with_own = spin.evaluate(robot, pre, 0, own, threads=1)
    assert with_own.reward == spin.evaluate(robot, pre, 0, planner_preset(
        "tiny", {"warm_start_std": 1.5}), threads=1).reward
    assert with_own.reward != spin.evaluate(robot, pre, 0, planner_preset("tiny"),
                                            threads=1).reward
    flat = get_task("flat")
    assert (flat.evaluate(robot, pre, 0, own, threads=1).reward
            == flat.evaluate(robot, pre, 0, planner_preset("tiny"), threads=1).reward)


@pytest.mark.parametrize("name, match", [("spinn", "does not exist"),
                                         ("design", "does not plan")])
def test_only_planner_tasks_can_have_their_own_noise(quadruped, name, match):
    cfg = planner_preset("tiny", {"task_warm_start_std": f"{name}:1.0"})
    with pytest.raises(ConfigError, match=f"task '{name}', which {match}"):
        check_planner_tasks(cfg)
    robot, pre = quadruped
    with pytest.raises(ConfigError, match=match):  # before any planning
        evaluate_robot(robot, pre, ["flat"], planner=cfg, threads=1)
