"""What the CLI test modules share: a tiny mock search and the one-line-error check.

Imported as ``from cli_helpers import ...`` (pytest puts this folder on sys.path).
"""

from __future__ import annotations

from moghs.cli.main import main

# a mock design,height search small enough to run dozens of times in a test module
TINY = ["--set", "opt_iter=1", "--set", "num_samples=2", "--set", "batch_size=4",
        "--set", "torch_threads=1", "--workers", "1"]
SEARCH = ["search", "--algo", "moghs", "--tasks", "design,height", "--mock", "--quiet", *TINY]


def run(capsys, *argv):
    """``moghs ARGV...`` in this process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    """A user error: exit code 2 and one ``moghs: error:`` line holding every fragment;
    returns that line."""
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("moghs: error:"), err
    assert "Traceback" not in err
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    return lines[0]
