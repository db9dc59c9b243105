"""MuJoCo's warnings during moghs's evaluations go to the log, not the terminal or ./MUJOCO_LOG.TXT."""

from __future__ import annotations

import logging
import threading

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot, presimulate
from moghs.sim.mujoco_log import mujoco_warnings_logged
from moghs.tasks import get_task
from moghs.control import planner_preset

# a hinge driven with an absurd gear: the first step's acceleration is huge, so MuJoCo warns
UNSTABLE = """<mujoco><option timestep="0.01"/><worldbody><body><joint name="j" type="hinge"
axis="0 1 0"/><geom size=".1" mass="1e-9"/></body></worldbody><actuator><motor joint="j"
gear="1e12"/></actuator></mujoco>"""


def _unstable_rollouts(n: int = 4, threads: int = 2) -> list[mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(UNSTABLE)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    with rollout.Rollout(nthread=threads) as r:
        r.rollout([model] * n, datas, np.zeros((n, size)), np.full((n, 5, 1), 1e9))
    return datas


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where MuJoCo's default handler would write MUJOCO_LOG.TXT
    assert mujoco.get_mju_user_warning() is None


def test_warnings_from_rollout_threads_are_logged_not_printed(tmp_path, capfd, caplog):
    with caplog.at_level(logging.DEBUG, logger="moghs.mujoco"), mujoco_warnings_logged():
        _unstable_rollouts()
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert any("unstable" in r.getMessage() for r in caplog.records)
    assert mujoco.get_mju_user_warning() is None  # the handler before the block is back


def test_without_the_block_mujoco_prints_and_writes_its_log(tmp_path, capfd):
    """What the block is for (and that the unstable model above really warns)."""
    _unstable_rollouts()
    out, err = capfd.readouterr()
    assert "unstable" in out + err
    assert (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_the_callers_own_handler_is_restored_and_nesting_keeps_ours():
    mine = []
    mujoco.set_mju_user_warning(mine.append)
    try:
        with mujoco_warnings_logged():
            with mujoco_warnings_logged():
                pass
            _unstable_rollouts(n=1, threads=1)  # still ours after the inner block ended
        assert mine == []
        _unstable_rollouts(n=1, threads=1)
        assert mine and "unstable" in mine[0]
    finally:
        mujoco.set_mju_user_warning(None)


def test_blocks_in_several_threads_restore_the_handler_once_all_end():
    barrier = threading.Barrier(4)

    def work():
        with mujoco_warnings_logged():
            barrier.wait()
            _unstable_rollouts(n=2, threads=1)
    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert mujoco.get_mju_user_warning() is None


def test_a_planner_task_is_quiet_and_still_reports_the_blow_up(tmp_path, capfd):
    """Replayed inputs of 1e30 make MuJoCo warn (mjWARN_BADCTRL): the episode is still a
    blow-up (MjData's warning counters do not depend on the handler), and nothing is printed."""
    robot = build_normalized_robot(load_grammar().derive([0, 7, 6, 2, 17, 8, 5]))
    result = get_task("flat").evaluate(robot, presimulate(robot), 0, planner_preset("tiny"),
                                       inputs=np.full((4, robot.dof), 1e30))
    assert not result.valid and "bad control input" in result.reason
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
