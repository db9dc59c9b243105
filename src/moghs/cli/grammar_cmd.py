"""``moghs grammar show``: the rules of a grammar, with what each rewrites."""

from __future__ import annotations

from .common import add_grammar_option, load_grammar_arg, print_json


def register(sub) -> None:
    p = sub.add_parser("grammar", help="inspect a graph grammar")
    gsub = p.add_subparsers(dest="grammar_command", metavar="ACTION")
    gsub.required = True
    show = gsub.add_parser("show", help="list the rules: index, name, and what each rewrites",
                           description="List a grammar's rules with their 0-based index (the "
                                       "action in a rule sequence), name, and left => right side.")
    add_grammar_option(show)
    show.add_argument("--json", action="store_true", help="print JSON instead of a table")
    show.set_defaults(func=run_show)


def run_show(args) -> int:
    grammar = load_grammar_arg(args)
    rows = [(r.index, r.name, r.describe()) for r in grammar.rules]
    if args.json:
        print_json({"grammar": grammar.name, "source": grammar.source,
                    "rules": [{"index": i, "name": n, "rewrites": d} for i, n, d in rows]})
        return 0
    print(f"grammar {grammar.name} ({grammar.source}): {len(rows)} rules")
    width = max(len(n) for _, n, _ in rows)
    for i, n, d in rows:
        print(f"{i:>3}  {n:<{width}}  {d}")
    return 0
