"""The README's code blocks run as written."""

from __future__ import annotations

import re
from pathlib import Path

from moghs.control import planner_preset
from moghs.tasks import TASKS, evaluate_design

README = Path(__file__).resolve().parents[2] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_starts_with_the_two_commands():
    text = README.read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    assert blocks[0].startswith("scripts/setup.sh && .venv/bin/moghs")
    assert blocks[1].strip() == "scripts/setup.sh --dev && .venv/bin/python -m pytest -q -n 2"
    ci = (README.parent / ".ci" / "run").read_text()
    assert blocks[1].strip() in ci


def test_the_test_command_s_workers_come_with_the_dev_tools():
    """``-n 2`` is pytest-xdist's option: ``setup.sh --dev`` must install it, or the
    command stops before any test runs."""
    import tomllib
    meta = tomllib.loads((README.parent / "pyproject.toml").read_text())
    dev = meta["project"]["optional-dependencies"]["dev"]
    assert any(re.match(r"pytest-xdist\b", d) for d in dev), dev
    assert "--dist loadfile" in meta["tool"]["pytest"]["ini_options"]["addopts"]


def test_python_api_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(_python_blocks()[0], "README.md", "exec"), {})
    assert (tmp_path / "robot.xml").exists()


def test_custom_task_example_registers_and_evaluates():
    block = next(b for b in _python_blocks() if "register_task" in b)
    TASKS.pop("crawl", None)
    try:
        exec(compile(block, "README.md", "exec"), {})
        assert "crawl" in TASKS
        (result,) = evaluate_design([0, 7, 6, 3], ["crawl"], planner=planner_preset("tiny"),
                                    threads=1)
        assert result.valid and result.reward is not None
        # a motionless single link: no forward speed, root at rest height
        assert abs(result.reward + 5.0 * 0.045) < 0.01
    finally:
        TASKS.pop("crawl", None)
