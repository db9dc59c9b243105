"""`quick` is the demo's and CI's planner, so it must make a robot walk (issue 12's target:
the README Flat design, flat reward >= 4.5, at least 1.5 m forward). Seed 0 scores 4.66 and
walks 3.2 m on an AMD EPYC; MPPI amplifies floating-point differences between CPU types, so
the margins are those of seed 0, not of every seed (seeds 0-9: 4.10-4.75, 9 of 10 walk 1.5 m).
"""

from __future__ import annotations

from moghs.control import planner_preset
from moghs.grammar import load_grammar
from moghs.grammar.examples import README_DESIGNS
from moghs.robot import build_normalized_robot, presimulate
from moghs.tasks import get_task

from test_acceptance_slow import replay_advance  # (this folder is on sys.path)


def test_quick_makes_the_readme_flat_design_walk():
    quick = planner_preset("quick")
    robot = build_normalized_robot(load_grammar().derive(README_DESIGNS["Flat"]))
    pre = presimulate(robot)
    result = get_task("flat").evaluate(robot, pre, seed=0, planner=quick, threads=1)
    assert result.valid, result.reason
    assert result.reward >= 4.5
    assert replay_advance(robot, pre, result, quick) >= 1.5
