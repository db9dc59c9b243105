"""``moghs evaluate`` and ``moghs tasks`` (README "Commands"; spec evaluation.md §8, §12 item 9).

In-process through ``moghs.cli.main.main(argv)`` with ``capsys``; one case runs
``python -m moghs`` in a subprocess to check the module entry point. Every planner run uses
the ``tiny`` preset, and task lists have at most one planner task so that no worker
processes are spawned.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from moghs.cli.main import main
from moghs.grammar import load_grammar
from moghs.robot import build_normalized_robot, presimulate

SINGLE_LINK = "0, 7, 6, 3"
BIPED = "0, 7, 6, 2, 17, 8, 5"
# a random derivation of the terrestrial grammar (random.Random(4)) whose limbs interpenetrate
SELF_COLLIDING = ("0, 7, 2, 16, 11, 4, 4, 4, 1, 14, 19, 11, 18, 1, 4, 18, 10, 6, 4, 4, 3, 8, 5, "
                  "2, 14, 14, 9, 8, 14, 8, 8, 4, 19, 8, 9, 5, 8, 8")
RESULT_KEYS = {"task", "reward", "valid", "reason", "seconds", "physics_steps"}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv):
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    return json.loads(out)


def evaluate_json(capsys, *extra):
    return run_json(capsys, "evaluate", *extra, "--preset", "tiny", "--json")


# --------------------------------------------------------------------------- evaluate


def test_evaluate_json_per_task_fields(capsys):
    info = evaluate_json(capsys, "--task", "flat,design", "--rules", SINGLE_LINK)
    assert info["rules"] == [0, 7, 6, 3]
    assert info["seed"] == 0 and info["preset"] == "tiny"
    results = info["results"]
    assert [r["task"] for r in results] == ["flat", "design"]
    for r in results:
        assert set(r) == RESULT_KEYS
        assert r["valid"] is True and r["reason"] is None
        assert isinstance(r["seconds"], float) and r["seconds"] >= 0
        assert isinstance(r["physics_steps"], int)
    flat, design = results
    assert flat["reward"] == pytest.approx(4.0, abs=1e-6)
    assert flat["physics_steps"] == 16 * 16  # tiny: 16 control steps; zero DOF: no planning
    assert design["reward"] == 10.0 and design["physics_steps"] == 0


def test_evaluate_table_output(capsys):
    code, out, err = run(capsys, "evaluate", "--task", "design,flat", "--rules", SINGLE_LINK,
                         "--preset", "tiny")
    assert code == 0, err
    lines = out.strip().splitlines()
    assert lines[0].split()[:2] == ["task", "reward"]
    assert lines[1].split()[0] == "design" and lines[2].split()[0] == "flat"
    assert "10.0000" in lines[1]


def test_evaluate_planned_task_reports_steps(capsys):
    info = evaluate_json(capsys, "--task", "flat", "--rules", BIPED, "--set", "episode_len=4",
                         "--set", "samples=8", "--threads", "1")
    (r,) = info["results"]
    assert r["valid"] is True
    # tiny: 16 first samples, H = 4, interval 16; here 4 control steps with 8 samples
    assert r["physics_steps"] == 16 * 4 * 16 + 4 * (8 * 4 * 16 + 16)


def test_evaluate_seed_changes_planned_result(capsys):
    base = ["--task", "flat", "--rules", BIPED, "--set", "episode_len=4", "--threads", "1"]
    a = evaluate_json(capsys, *base, "--seed", "0")["results"][0]
    b = evaluate_json(capsys, *base, "--seed", "0")["results"][0]
    c = evaluate_json(capsys, *base, "--seed", "5")["results"][0]
    assert a["reward"] == b["reward"]
    assert a["reward"] != c["reward"]


def test_unknown_task_exits_2_listing_names(capsys):
    code, out, err = run(capsys, "evaluate", "--task", "flat,nope", "--rules", SINGLE_LINK,
                         "--preset", "tiny")
    assert code == 2 and out == ""
    assert "nope" in err
    for name in ("flat", "lowpower", "wall", "jump", "spin", "design", "height"):
        assert name in err
    assert "Traceback" not in err


@pytest.mark.parametrize("flag", ["--set", "--planner-set"])
def test_bad_set_field_exits_2_naming_the_field(capsys, flag):
    code, out, err = run(capsys, "evaluate", "--task", "flat", "--rules", SINGLE_LINK,
                         "--preset", "tiny", flag, "samplez=3")
    assert code == 2 and "samplez" in err and "Traceback" not in err


@pytest.mark.parametrize("override, field", [("samples=many", "samples"), ("horizon=1", "horizon"),
                                             ("nonsense", "nonsense")])
def test_bad_set_value_exits_2(capsys, override, field):
    code, _, err = run(capsys, "evaluate", "--task", "flat", "--rules", SINGLE_LINK,
                       "--preset", "tiny", "--set", override)
    assert code == 2 and field in err, err


def test_bad_preset_exits_2(capsys):
    code, out, err = run(capsys, "evaluate", "--task", "flat", "--rules", SINGLE_LINK,
                         "--preset", "fastest")
    assert code == 2
    assert "fastest" in err and "paper" in err and "quick" in err


def test_task_named_twice_exits_2(capsys):
    code, _, err = run(capsys, "evaluate", "--task", "flat,flat", "--rules", SINGLE_LINK,
                       "--preset", "tiny")
    assert code == 2 and "twice" in err


def test_inapplicable_rule_exits_2(capsys):
    code, _, err = run(capsys, "evaluate", "--task", "design", "--rules", "0, 5",
                       "--preset", "tiny")
    assert code == 2 and "Traceback" not in err


def test_save_inputs_then_replay_gives_the_same_reward(capsys, tmp_path):
    path = tmp_path / "inputs.npy"
    base = ["--task", "flat", "--rules", BIPED, "--set", "episode_len=6", "--threads", "1"]
    planned = evaluate_json(capsys, *base, "--save-inputs", str(path))["results"][0]
    saved = np.load(path)
    assert saved.shape == (6, 2)
    replayed = evaluate_json(capsys, *base, "--replay", str(path), "--seed", "9")["results"][0]
    assert replayed["valid"] and planned["valid"]
    assert replayed["reward"] == planned["reward"]
    assert replayed["physics_steps"] == 6 * 16 < planned["physics_steps"]


def test_save_and_replay_several_tasks_use_per_task_files(capsys, tmp_path):
    path = tmp_path / "run.npy"
    base = ["--task", "flat,design", "--rules", BIPED, "--set", "episode_len=4", "--threads", "1"]
    planned = evaluate_json(capsys, *base, "--save-inputs", str(path))["results"]
    assert (tmp_path / "run.flat.npy").exists()
    assert not (tmp_path / "run.design.npy").exists()  # design tasks have no inputs
    replayed = evaluate_json(capsys, *base, "--replay", str(path))["results"]
    assert [r["reward"] for r in replayed] == [r["reward"] for r in planned]


def test_replay_missing_file_exits_2(capsys, tmp_path):
    code, _, err = run(capsys, "evaluate", "--task", "flat", "--rules", BIPED, "--preset", "tiny",
                       "--replay", str(tmp_path / "missing.npy"))
    assert code == 2 and "missing.npy" in err


def test_self_colliding_design_is_invalid_with_exit_0(capsys):
    rules = [int(x) for x in SELF_COLLIDING.split(",")]
    assert presimulate(build_normalized_robot(load_grammar().derive(rules))).self_collision
    info = evaluate_json(capsys, "--task", "flat,design,height", "--rules", SELF_COLLIDING)
    for r in info["results"]:
        assert r["valid"] is False and r["reward"] is None
        assert "self-collision" in r["reason"]


def test_incomplete_design_is_invalid_with_exit_0(capsys):
    info = evaluate_json(capsys, "--task", "flat,design", "--rules", "0, 7")
    for r in info["results"]:
        assert r["valid"] is False and r["reward"] is None and "not complete" in r["reason"]


# --------------------------------------------------------------------------- tasks


def test_tasks_lists_names_and_kinds(capsys):
    code, out, err = run(capsys, "tasks")
    assert code == 0 and err == ""
    rows = {line.split()[0]: line.split()[1] for line in out.strip().splitlines()}
    expected = {"flat": "mpc", "lowpower": "mpc", "wall": "mpc", "jump": "mpc", "spin": "mpc",
                "design": "design", "height": "passive", "ridged": "mpc", "frozen": "mpc"}
    for name, kind in expected.items():
        assert rows.get(name) == kind, (name, rows.get(name))


def test_tasks_json(capsys):
    rows = run_json(capsys, "tasks", "--json")
    assert all(set(r) == {"name", "kind", "description"} for r in rows)
    kinds = {r["name"]: r["kind"] for r in rows}
    assert kinds["design"] == "design" and kinds["height"] == "passive" and kinds["spin"] == "mpc"
    assert [r["name"] for r in rows] == sorted(kinds)


def test_module_entry_point_evaluate():
    proc = subprocess.run([sys.executable, "-m", "moghs", "evaluate", "--task", "design",
                           "--rules", SINGLE_LINK, "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["results"][0]["reward"] == 10.0
    bad = subprocess.run([sys.executable, "-m", "moghs", "evaluate", "--task", "nope",
                          "--rules", SINGLE_LINK], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "known tasks" in bad.stderr


# --------------------------------------------------------------------------- input checks


def assert_one_line_error(capsys, *argv, match: str) -> str:
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    line = err.strip()
    assert line.startswith("moghs: error: ") and "\n" not in line and "Traceback" not in line, err
    assert match in line, line
    return line


@pytest.mark.parametrize("seed", ["-1", str(2**63), "99999999999999999999"])
def test_seed_out_of_range_exits_2_with_the_range(capsys, seed):
    assert_one_line_error(capsys, "evaluate", "--task", "flat", "--rules", BIPED, "--preset",
                          "tiny", "--seed", seed,
                          match=f"--seed must be a whole number from 0 to {2**63 - 1} "
                                f"(2**63 - 1), got {seed}")


def test_largest_seed_is_accepted(capsys):
    info = evaluate_json(capsys, "--task", "flat", "--rules", BIPED, "--seed", str(2**63 - 1),
                         "--set", "episode_len=2", "--set", "samples=4", "--threads", "1")
    assert info["seed"] == 2**63 - 1 and info["results"][0]["valid"]


def test_threads_above_the_cores_are_lowered_with_a_one_line_warning(capsys):
    code, out, err = run(capsys, "evaluate", "--task", "design", "--rules", SINGLE_LINK,
                         "--threads", "100000")
    assert code == 0, err
    (line,) = err.strip().splitlines()
    assert line.startswith("moghs: warning: --threads 100000 is more than the ")
    assert_one_line_error(capsys, "evaluate", "--task", "design", "--rules", SINGLE_LINK,
                          "--threads", "-1", match="--threads must be 0 (all cores) or more, got -1")


def test_planner_thread_setting_above_the_cores_warns_in_one_line(capsys):
    code, _, err = run(capsys, "evaluate", "--task", "design", "--rules", SINGLE_LINK,
                       "--set", "threads=100000")
    assert code == 0, err
    (line,) = err.strip().splitlines()
    assert line.startswith("moghs: warning: field 'threads' 100000 is more than the ")


@pytest.mark.parametrize("override, field", [("kappa=nan", "kappa"), ("kappa=inf", "kappa"),
                                             ("history_std=-1", "history_std"),
                                             ("warm_start_std=nan", "warm_start_std"),
                                             ("gamma=nan", "gamma")])
def test_non_finite_or_negative_planner_settings_exit_2(capsys, override, field):
    assert_one_line_error(capsys, "evaluate", "--task", "flat", "--rules", BIPED,
                          "--planner-set", override, match=f"field '{field}'")


REPLAY = ["evaluate", "--task", "flat", "--rules", BIPED, "--set", "episode_len=6",
          "--threads", "1", "--replay"]


def _save(path, array):
    np.save(path, array)
    return path


@pytest.mark.parametrize("shape", [(0, 2), (3, 2), (100_000, 2), (6, 3), (6,), (6, 2, 1), ()])
def test_replay_of_the_wrong_shape_exits_2_naming_file_and_expected_shape(capsys, tmp_path, shape):
    path = _save(tmp_path / "in.npy", np.zeros(shape))
    line = assert_one_line_error(capsys, *REPLAY, str(path), match=str(path))
    assert f"have shape {list(shape)}; expected [6, 2]" in line


@pytest.mark.parametrize("kind", ["empty", "garbage", "pickle", "npz", "complex", "nan", "inf",
                                  "truncated"])
def test_replay_of_a_bad_file_exits_2_naming_it(capsys, tmp_path, kind):
    path = tmp_path / "in.npy"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_text("not an array\n")
    elif kind == "pickle":
        np.save(path, np.array([{"a": 1}] * 6, dtype=object), allow_pickle=True)
    elif kind == "npz":
        with open(path, "wb") as f:
            np.savez(f, inputs=np.zeros((6, 2)))
    elif kind == "complex":
        np.save(path, np.zeros((6, 2), dtype=complex))
    elif kind in ("nan", "inf"):
        a = np.zeros((6, 2))
        a[4, 1] = float(kind)
        np.save(path, a)
    elif kind == "truncated":
        np.save(path, np.zeros((6, 2)))
        path.write_bytes(path.read_bytes()[:-8])
    line = assert_one_line_error(capsys, *REPLAY, str(path), match=str(path))
    if kind in ("nan", "inf"):
        assert "at row 4, column 1; expected finite numbers" in line


def test_replay_of_the_right_shape_still_replays(capsys, tmp_path):
    path = _save(tmp_path / "in.npy", np.zeros((6, 2), dtype=np.float32))
    info = evaluate_json(capsys, *REPLAY[1:], str(path))
    (r,) = info["results"]
    assert r["valid"] and r["physics_steps"] == 6 * 16


def test_replay_or_save_without_a_planner_task_exits_2(capsys, tmp_path):
    path = _save(tmp_path / "in.npy", np.zeros((6, 2)))
    for flag in ("--replay", "--save-inputs"):
        assert_one_line_error(capsys, "evaluate", "--task", "design,height", "--rules", BIPED,
                              flag, str(path), match=f"{flag}: none of the tasks")


def test_save_inputs_to_a_missing_folder_exits_2_before_planning(capsys, tmp_path, monkeypatch):
    import moghs.tasks.evaluate
    monkeypatch.setattr(moghs.tasks.evaluate, "evaluate_design", None)  # must not be reached
    target = tmp_path / "no" / "such" / "in.npy"
    assert_one_line_error(capsys, "evaluate", "--task", "flat", "--rules", BIPED, "--preset",
                          "tiny", "--save-inputs", str(target),
                          match=f"--save-inputs: the folder {target.parent} does not exist")


def test_save_inputs_that_cannot_be_written_exits_2(capsys, tmp_path):
    target = tmp_path / "in.npy"
    target.mkdir()  # a folder where the file should go
    assert_one_line_error(capsys, "evaluate", "--task", "flat", "--rules", BIPED, "--preset",
                          "tiny", "--set", "episode_len=2", "--set", "samples=4", "--threads",
                          "1", "--save-inputs", str(target), match="cannot write the inputs")
