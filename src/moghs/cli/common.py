"""Pieces shared by the subcommands: errors, grammar and rule-sequence options."""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from moghs.errors import MoghsError

EXIT_USAGE = 2


class UserError(MoghsError):
    """An error in what the user asked for; printed without a traceback."""


def add_grammar_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--grammar", metavar="FILE", default=None,
                   help="a RoboGrammar .dot file or a built-in name (default: terrestrial)")


def add_rules_option(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--rules", required=required, metavar="SEQ",
                   help='rule indices, comma- or space-separated, e.g. "0, 7, 6, 3"')


def add_setting_options(p: argparse.ArgumentParser, algo_help: str) -> None:
    """--set, --planner-set and --mock, shared by the commands that start searches."""
    p.add_argument("--set", dest="overrides", action="append", metavar="FIELD=VALUE", help=algo_help)
    p.add_argument("--planner-set", dest="planner_overrides", action="append", metavar="FIELD=VALUE",
                   help="planner setting, e.g. --planner-set samples=32")
    p.add_argument("--mock", action="store_true",
                   help="use the cheap deterministic mock evaluator (tests, speed checks)")


def load_grammar_arg(args):
    from moghs.grammar import GrammarWarning, load_grammar
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", GrammarWarning)
        grammar = load_grammar(args.grammar)
    for w in caught:
        print(f"moghs: warning: {w.message}", file=sys.stderr)
    return grammar


def rules_arg(args) -> list[int]:
    from moghs.grammar import parse_rule_sequence
    return parse_rule_sequence(args.rules)


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2)
    sys.stdout.write("\n")


class _HelpWithRegistries(argparse.Action):
    """``--help`` that first fills in the registered algorithms, combos and tasks.

    Listing them needs the registries (and so torch and any plugins) imported, which
    would slow every command's start; this imports them only when help is shown."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show this help message (with the registered algorithms) and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        for action in parser._actions:
            fill = getattr(action, "registry_help", None)
            if fill is not None:
                action.help = fill()
        parser.print_help()
        parser.exit()


def add_registry_help(p: argparse.ArgumentParser) -> None:
    """Give a parser made with ``add_help=False`` the registry-listing ``-h/--help``."""
    p.add_argument("-h", "--help", action=_HelpWithRegistries)


def algorithms_help(prefix: str) -> str:
    from moghs.search import ALGORITHMS
    names = ", ".join(f"{n} ({c.min_objectives}-{c.max_objectives} objectives)"
                      for n, c in sorted(ALGORITHMS.items()))
    return f"{prefix}; registered: {names}"


def combos_help(prefix: str) -> str:
    from moghs.experiments.combos import COMBOS
    names = ", ".join(f"{n} ({','.join(c.tasks)})" for n, c in COMBOS.items())
    return f"{prefix}; registered: {names}"
