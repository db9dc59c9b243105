"""The ``moghs`` command: a thin layer over the Python API.

User errors (a bad grammar file, a rule that does not apply, an unknown name)
print one line to stderr and exit with code 2; tracebacks are for bugs only.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import warnings

from . import (compare_cmd, design_cmd, evaluate_cmd, grammar_cmd, render_cmd, report_cmd,
               search_cmd)
from moghs.errors import MoghsError

from .common import EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="moghs",
        description="Multi-objective co-design of robots: search RoboGrammar's graph grammar, "
                    "plan each design's motion with MPPI in MuJoCo, return the Pareto front.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    grammar_cmd.register(sub)
    design_cmd.register(sub)
    evaluate_cmd.register(sub)
    search_cmd.register(sub)
    render_cmd.register(sub)
    compare_cmd.register(sub)
    report_cmd.register(sub)
    return parser


def _stop_on_sigterm(signum, frame):
    # Schedulers and `kill` send SIGTERM: stop like Ctrl-C, so a search commits what it
    # has, writes its CSV files and says how to resume.
    raise KeyboardInterrupt


def _one_line_warnings(message, category, filename, lineno, file=None, line=None):
    # moghs' own warnings (a plugin skipped, threads lowered, an unknown grammar key) are
    # for the user: one line, without the source line Python shows by default
    if getattr(category, "__module__", "").startswith("moghs."):
        print(f"moghs: warning: {message}", file=sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning


def main(argv: list[str] | None = None) -> int:
    warnings.showwarning = _one_line_warnings
    parser = build_parser()
    args = parser.parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop_on_sigterm)
    try:
        return int(args.func(args) or 0)
    except MoghsError as exc:
        print(f"moghs: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
