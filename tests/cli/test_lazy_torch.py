"""Commands that only read (help, runs show, the registries) do not import torch: its import
takes seconds, most of what such a command would cost (moghs.search.algorithms imports torch
where it is used). Each command runs in a fresh interpreter, since this one has torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

COMMITTED_RUN = (Path(__file__).resolve().parents[2] / "results" / "batch-quality" / "b8" /
                 "runs" / "moghs-s0")

PROBE = """
import contextlib, io, json, sys
from moghs.cli.main import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        code = main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
print(json.dumps({"code": code, "torch": "torch" in sys.modules, "out": out.getvalue()}))
"""


def probe(*argv) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, "-c", PROBE, *map(str, argv)], capture_output=True,
                          text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["search", "--help"], ["compare", "--help"], ["tasks"]])
def test_help_and_registries_need_no_torch(argv):
    result = probe(*argv)
    assert result["code"] == 0
    assert not result["torch"]
    if argv[0] == "search":
        assert "moghs (1-6 objectives)" in " ".join(result["out"].split())  # listed


def test_runs_show_needs_no_torch():
    if not COMMITTED_RUN.exists():
        pytest.skip(f"committed run not available: {COMMITTED_RUN}")
    result = probe("runs", "show", COMMITTED_RUN)
    assert result["code"] == 0
    assert "learning   Adam at" in result["out"]
    assert not result["torch"]
