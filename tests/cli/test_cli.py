"""The ``moghs`` command line (README "Commands").

Most cases call ``moghs.cli.main.main(argv)`` in-process with ``capsys``; a few run the
installed console script in a subprocess to check the entry point itself.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

from moghs.cli.main import main
from moghs.grammar import load_grammar
from moghs.grammar.grammar import BUILTIN_GRAMMARS

RIDGED = "0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8"
FROZENLAKE = "0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8"
FROZENLAKE_RULES = [int(x) for x in FROZENLAKE.split(",")]

RULE_NAMES = [
    "make_robot", "append_body", "make_body_with_legs", "make_body_without_legs",
    "append_limb_link", "end_limb", "end_tail", "end_head", "make_normal_limb_link",
    "make_long_limb_link", "make_fixed_body_joint", "make_roll_body_joint",
    "make_swing_body_joint", "make_lift_body_joint", "make_left_roll_limb_joint",
    "make_right_roll_limb_joint", "make_swing_limb_joint", "make_acute_lift_limb_joint",
    "make_obtuse_lift_limb_joint", "make_backwards_lift_limb_joint",
]

# grammar.md §8.5: rules applicable after step k of FrozenLake (multiplicities dropped)
FROZENLAKE_APPLICABLE = {
    0: [1, 2, 3, 6, 7, 10, 11, 12, 13],
    4: [2, 3, 7, 10, 11, 12, 13],
    8: [2, 3],
    9: [2, 3, 4, 5, 8, 9, 14, 15, 16, 17, 18, 19],
    21: [2, 3, 8, 9],
    24: [],
}

INSPECT_KEYS = {"grammar", "rules", "applicable", "terminal", "node_count", "edge_count",
                "link_count", "dof", "self_collision", "spawn", "links"}
LINK_KEYS = {"parent", "joint_type", "shape", "length", "radius", "density", "joint_pos",
             "joint_rot", "joint_axis", "control_mode", "world_pos"}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_catching(capsys, *argv):
    """Like run, but an exception escaping main() becomes exit code 1 plus its traceback
    (what the console script would show), so the test reports it instead of erroring."""
    import traceback
    try:
        code = main(list(argv))
    except Exception:  # noqa: BLE001 - a traceback here is the failure being tested for
        out, err = capsys.readouterr()
        return 1, out, err + traceback.format_exc()
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv):
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    return json.loads(out)


# --------------------------------------------------------------------------- grammar show


def test_grammar_show_lists_20_rules(capsys):
    code, out, err = run(capsys, "grammar", "show")
    assert code == 0 and err == ""
    lines = out.strip().splitlines()
    assert "20 rules" in lines[0]
    rows = [line for line in lines[1:] if re.match(r"^\s*\d+\s", line)]
    assert len(rows) == 20
    for i, (row, name) in enumerate(zip(rows, RULE_NAMES)):
        fields = row.split()
        assert fields[0] == str(i) and fields[1] == name, row


def test_grammar_show_json(capsys):
    info = run_json(capsys, "grammar", "show", "--json")
    assert info["grammar"] == "terrestrial"
    assert [r["index"] for r in info["rules"]] == list(range(20))
    assert [r["name"] for r in info["rules"]] == RULE_NAMES
    assert all(isinstance(r["rewrites"], str) and "=>" in r["rewrites"] for r in info["rules"])


def test_grammar_show_reference_file(capsys):
    path = (Path(__file__).resolve().parents[2].parent / "shared" / "data" / "grammars"
            / "grammar_apr30_wheel.dot")
    if not path.exists():
        pytest.skip(f"reference grammar not available: {path}")
    info = run_json(capsys, "grammar", "show", "--grammar", str(path), "--json")
    assert len(info["rules"]) == 21
    assert info["rules"][20]["name"] == "end_limb_with_wheel"
    assert [r["name"] for r in info["rules"][:20]] == RULE_NAMES


# --------------------------------------------------------------------------- design inspect


def test_design_inspect_json_keys(capsys):
    info = run_json(capsys, "design", "inspect", "--rules", RIDGED, "--json")
    assert INSPECT_KEYS <= set(info)
    assert info["grammar"] == "terrestrial"
    assert info["rules"] == [int(x) for x in RIDGED.split(",")]
    assert info["terminal"] is True
    assert (info["node_count"], info["edge_count"]) == (10, 11)
    assert (info["link_count"], info["dof"]) == (17, 12)
    assert info["self_collision"] is False
    assert info["spawn"] == pytest.approx([-0.12, 0.120923, 0.0], abs=1e-4)
    assert len(info["links"]) == 17
    for link in info["links"]:
        assert set(link) >= LINK_KEYS
        assert len(link["joint_rot"]) == 4 and len(link["joint_axis"]) == 3
        assert len(link["world_pos"]) == 3
    first = info["links"][0]
    assert (first["parent"], first["joint_type"], first["shape"]) == (-1, "free", "capsule")
    assert first["world_pos"] == [0.0, 0.0, 0.0]
    assert first["control_mode"] == "position"
    assert info["links"][1]["world_pos"] == pytest.approx([-0.15, 0.0, 0.0], abs=1e-9)
    assert info["links"][13]["world_pos"] == pytest.approx([0.0, 0.0217, -0.3375], abs=1e-4)
    assert {link["joint_type"] for link in info["links"][1:]} == {"hinge", "fixed"}
    assert sum(link["joint_type"] == "hinge" for link in info["links"]) == 12
    assert all(link["density"] == pytest.approx(1.0) for link in info["links"]
               if link["radius"] == pytest.approx(0.045))


def test_design_inspect_applicable_along_frozenlake(capsys):
    info = run_json(capsys, "design", "inspect", "--rules", FROZENLAKE, "--json")
    assert len(info["applicable"]) == len(FROZENLAKE_RULES) + 1
    assert info["applicable"][0] == [0]
    for step, expected in FROZENLAKE_APPLICABLE.items():
        assert info["applicable"][step + 1] == expected, step
    # every rule of the sequence was applicable where it was used
    for k, rule in enumerate(FROZENLAKE_RULES):
        assert rule in info["applicable"][k], k
    assert (info["link_count"], info["dof"]) == (14, 10)
    assert info["spawn"] == pytest.approx([-0.12, 0.0451703, 0.0], abs=1e-4)


def test_design_inspect_space_separated_rules(capsys):
    a = run_json(capsys, "design", "inspect", "--rules", RIDGED, "--json")
    b = run_json(capsys, "design", "inspect", "--rules", RIDGED.replace(",", ""), "--json")
    c = run_json(capsys, "design", "inspect", "--rules", "[" + RIDGED + "]", "--json")
    assert a == b == c


def test_design_inspect_text(capsys):
    code, out, err = run(capsys, "design", "inspect", "--rules", RIDGED)
    assert code == 0 and err == ""
    assert "17 links" in out and "12 hinge DOF" in out
    assert "self-collision: no" in out
    assert "-0.120000" in out


def test_design_inspect_partial(capsys):
    info = run_json(capsys, "design", "inspect", "--rules", "0 7", "--json")
    assert info["terminal"] is False
    assert len(info["applicable"]) == 3
    assert info["applicable"][-1] == [1, 2, 3, 6, 10, 11, 12, 13]
    code, out, _ = run(capsys, "design", "inspect", "--rules", "0 7")
    assert code == 0 and "partial" in out


def test_non_applicable_rule_exits_2_with_message(capsys):
    # 0 7 3 finishes the only body; a second rule 3 has nothing to match
    code, out, err = run(capsys, "design", "inspect", "--rules", "0, 7, 3, 3")
    assert code == 2
    assert out == ""
    assert "Traceback" not in err
    g = load_grammar()
    there = g.applicable(g.derive([0, 7, 3]))
    assert there == [1, 6, 10, 11, 12, 13]
    assert "position 3" in err  # the 0-based position k in the sequence
    assert "rule 3" in err and "make_body_without_legs" in err
    assert ", ".join(map(str, there)) in err
    assert len(err.strip().splitlines()) == 1


def test_non_applicable_rule_in_export_exits_2(capsys, tmp_path):
    code, _, err = run(capsys, "design", "export", "--rules", "0 6 6", "-o", str(tmp_path / "x.xml"))
    assert code == 2 and "position 2" in err and "end_tail" in err
    assert not (tmp_path / "x.xml").exists()


@pytest.mark.parametrize("rules", ["0 99", "0 -1", "0 x", "0, 1.5"])
def test_bad_rule_tokens_exit_2(capsys, rules):
    code, _, err = run(capsys, "design", "inspect", "--rules", rules)
    assert code == 2
    assert err.startswith("moghs: error:") and "Traceback" not in err


def test_bad_grammar_file_names_line_and_column(capsys, tmp_path):
    path = tmp_path / "broken.dot"
    path.write_text('digraph make_robot {\n  robot [require_label=robot];\n  head [label=\n}\n')
    code, out, err = run(capsys, "grammar", "show", "--grammar", str(path))
    assert code == 2 and out == ""
    assert re.search(re.escape(str(path)) + r":4:1:", err), err  # the "}" where a value belongs
    assert "Traceback" not in err


def test_bad_shape_value_names_line(capsys, tmp_path):
    path = tmp_path / "shape.dot"
    path.write_text('digraph make_robot {\n'
                    '  subgraph L { robot [require_label="robot"] }\n'
                    '  subgraph R {\n'
                    '    body [shape=capsule]\n'
                    '    limb [shape=sphere]\n'
                    '  }\n'
                    '}\n')
    code, _, err = run(capsys, "design", "inspect", "--grammar", str(path), "--rules", "0")
    assert code == 2
    assert re.search(re.escape(str(path)) + r":5:\d+", err), err


def test_nonexistent_grammar_exits_2(capsys, tmp_path):
    missing = tmp_path / "nope.dot"
    code, _, err = run(capsys, "grammar", "show", "--grammar", str(missing))
    assert code == 2 and str(missing) in err and "Traceback" not in err
    code, _, err = run(capsys, "design", "inspect", "--grammar", "no_such_builtin", "--rules", "0")
    assert code == 2


def test_grammar_path_that_is_a_directory_exits_2(capsys, tmp_path):
    """A directory given as --grammar is a user error: one line, exit 2, no traceback."""
    code, _, err = run_catching(capsys, "grammar", "show", "--grammar", str(tmp_path))
    assert code == 2, err
    assert err.startswith("moghs: error:") and str(tmp_path) in err


def test_unknown_attribute_warns_on_stderr(capsys, tmp_path):
    text = BUILTIN_GRAMMARS["terrestrial"].read_text()
    path = tmp_path / "warn.dot"
    path.write_text(text.replace('robot [require_label="robot"]',
                                 'robot [require_label="robot", frobnicate=3]', 1))
    code, out, err = run(capsys, "design", "inspect", "--grammar", str(path), "--rules", "0 7 6 3",
                         "--json")
    assert code == 0
    assert json.loads(out)["link_count"] == 1
    assert "warning" in err and "frobnicate" in err and str(path) in err


# --------------------------------------------------------------------------- design export


def test_design_export_writes_loadable_mjcf(capsys, tmp_path):
    path = tmp_path / "ridged.xml"
    code, out, err = run(capsys, "design", "export", "--rules", RIDGED, "-o", str(path))
    assert code == 0, err
    assert str(path) in out and "17 links" in out
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nq == 7 + 12
    assert model.opt.gravity[2] == pytest.approx(-9.81)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.xmat[model.body("link0").id].reshape(3, 3)[:, 1] == pytest.approx([0, 0, 1], abs=1e-5)


def test_design_export_y_up(capsys, tmp_path):
    path = tmp_path / "fl.xml"
    code, _, err = run(capsys, "design", "export", "--rules", FROZENLAKE, "-o", str(path), "--y-up")
    assert code == 0, err
    model = mujoco.MjModel.from_xml_path(str(path))
    assert list(model.opt.gravity) == pytest.approx([0.0, -9.81, 0.0])


def test_export_partial_design_exits_2(capsys, tmp_path):
    path = tmp_path / "partial.xml"
    code, out, err = run(capsys, "design", "export", "--rules", "0 7 1", "-o", str(path))
    assert code == 2
    assert "not complete" in err and "Traceback" not in err
    assert not path.exists()


def test_export_to_unwritable_path_exits_2(capsys, tmp_path):
    """An output path in a missing folder is a user error: one line, exit 2, no traceback."""
    path = tmp_path / "no_such_dir" / "robot.xml"
    code, _, err = run_catching(capsys, "design", "export", "--rules", RIDGED, "-o", str(path))
    assert code == 2, err
    assert err.startswith("moghs: error:") and str(path) in err


def test_export_requires_output(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["design", "export", "--rules", RIDGED])
    assert exc.value.code == 2


# --------------------------------------------------------------------------- help


@pytest.mark.parametrize("argv", [
    ["--help"], ["grammar", "--help"], ["grammar", "show", "--help"], ["design", "--help"],
    ["design", "inspect", "--help"], ["design", "export", "--help"],
])
def test_help_exits_0(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    out, _ = capsys.readouterr()
    assert "usage: moghs" in out


def test_no_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2


# --------------------------------------------------------------------------- console script


def _moghs_command() -> list[str]:
    script = Path(sys.executable).with_name("moghs")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "moghs"]


def _subprocess(*argv, cwd=None):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return subprocess.run(_moghs_command() + list(argv), capture_output=True, text=True,
                          timeout=60, cwd=cwd, env=env)


def test_console_script_inspect(tmp_path):
    proc = _subprocess("design", "inspect", "--rules", FROZENLAKE, "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert (info["link_count"], info["dof"]) == (14, 10)


def test_console_script_error_has_no_traceback(tmp_path):
    proc = _subprocess("design", "inspect", "--rules", "0 7 3 3", cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "make_body_without_legs" in proc.stderr


def test_python_dash_m_moghs(tmp_path):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, "-m", "moghs", "grammar", "show", "--json"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["rules"]) == 20


# --------------------------------------------------------------------------- design-size limits

TEN_THOUSAND_RULES = ", ".join(["0"] + ["1"] * 9999)
# one rule over the limit: without the limit these derive in a few seconds, so the
# in-process tests below fail quickly instead of growing to gigabytes
OVER_THE_LIMIT = ", ".join(["0"] + ["1"] * 1000)


# Runs one command and prints its own peak memory: RUSAGE_CHILDREN of the test process would
# cover every child that any earlier test of the same worker started (1.2 GB after the search
# tests), so a fresh wrapper measures the one command it runs.
_PEAK_RSS_WRAPPER = """
import resource, subprocess, sys
proc = subprocess.run(sys.argv[1:])
sys.stdout.write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
sys.exit(proc.returncode)
"""


def test_ten_thousand_rules_end_fast_in_little_memory(tmp_path):
    """The probe that grew to 24 GB in 8 minutes: now one line, exit 2, in seconds."""
    import time
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    start = time.perf_counter()
    # a short timeout: without the limit the child would run for minutes into gigabytes
    proc = subprocess.run([sys.executable, "-c", _PEAK_RSS_WRAPPER] + _moghs_command()
                          + ["design", "inspect", "--rules", TEN_THOUSAND_RULES],
                          capture_output=True, text=True, timeout=30, cwd=tmp_path, env=env)
    seconds = time.perf_counter() - start
    assert proc.returncode == 2, proc.stderr
    max_rss_kb = int(proc.stdout)  # of the moghs command alone
    line = proc.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "max_rules=1000" in line and "--max-rules" in line
    assert seconds < 20  # typically under 1 s; generous for a loaded machine
    assert max_rss_kb < 1024 * 1024


@pytest.mark.parametrize("argv", [
    ["design", "inspect"],
    ["design", "export", "-o", "x.xml"],
    ["render", "-o", "x.png"],
    ["evaluate", "--task", "design"],
])
def test_every_command_deriving_rules_applies_the_rule_limit(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_catching(capsys, *argv, "--rules", OVER_THE_LIMIT)
    assert code == 2, err
    assert err.startswith("moghs: error: ") and err.count("\n") == 1, err
    assert "max_rules=1000" in err
    code, out, err = run_catching(capsys, *argv, "--rules", "0, 7, 6, 3", "--max-rules", "3")
    assert code == 2 and "max_rules=3" in err, err
    code, out, err = run_catching(capsys, *argv, "--rules", RIDGED, "--max-nodes", "5")
    assert code == 2 and "max_nodes=5" in err and "--max-nodes" in err, err
    assert not list(tmp_path.iterdir())  # nothing written


def test_raised_limits_let_a_longer_sequence_through(capsys):
    seq = ", ".join(["0"] + ["1"] * 5)
    code, _, err = run(capsys, "design", "inspect", "--rules", seq, "--max-rules", "5")
    assert code == 2 and "max_rules=5" in err
    code, _, err = run(capsys, "design", "inspect", "--rules", seq, "--max-nodes", "7")
    assert code == 2 and "max_nodes=7" in err
    info = run_json(capsys, "design", "inspect", "--rules", seq, "--max-rules", "6",
                    "--max-nodes", "8", "--json")
    assert info["node_count"] == 8 and not info["terminal"]


@pytest.mark.parametrize("flag", ["--max-rules", "--max-nodes"])
@pytest.mark.parametrize("value", ["0", "-5"])
def test_limits_below_one_are_refused(capsys, flag, value):
    code, _, err = run(capsys, "design", "inspect", "--rules", "0", flag, value)
    assert code == 2 and f"{flag} must be a whole number of at least 1, got {value}" in err


def test_help_shows_the_library_default_limits():
    from moghs.cli import design_cmd
    from moghs.grammar import MAX_NODES, MAX_RULES
    assert (design_cmd.HELP_MAX_RULES, design_cmd.HELP_MAX_NODES) == (MAX_RULES, MAX_NODES)


def test_rule_token_with_an_underscore_is_refused_by_position(capsys):
    code, _, err = run(capsys, "design", "inspect", "--rules", "0, 1_0")
    assert code == 2
    assert "'1_0' at position 1 is not a rule index" in err and "\n" not in err.strip()
