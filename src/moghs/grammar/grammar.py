"""A grammar: the ordered rules of one file, and derivations over them.

The action space of every search is the rule index alone; a rule is always
applied at its first applicable match (spec grammar.md §3.5).
"""

from __future__ import annotations

import operator
import os
from pathlib import Path
from typing import Iterable, Sequence

from .dot import parse_dot
from .errors import GrammarError, RuleNotApplicableError, UnknownRuleError
from .rewrite import apply_rule, applicable_matches, first_applicable_match
from .rules import Rule, build_rule
from .types import Graph, initial_graph

BUILTIN_DIR = Path(__file__).with_name("data")
BUILTIN_GRAMMARS = {"terrestrial": BUILTIN_DIR / "terrestrial.dot"}
DEFAULT_GRAMMAR = "terrestrial"


class Grammar:
    def __init__(self, rules: Sequence[Rule], name: str = "", source: str = "<string>"):
        if not rules:
            raise GrammarError("the grammar has no rules", source)
        self.rules = tuple(rules)
        self.name = name
        self.source = source
        labels = {n.attrs.require_label for r in self.rules for n in r.lhs.nodes}
        # The heuristic's one-hot label vocabulary (spec grammar.md §6).
        self.label_vocabulary: tuple[str, ...] = tuple(sorted(labels | {""}))

    def __len__(self) -> int:
        return len(self.rules)

    def __repr__(self) -> str:
        return f"Grammar({self.name!r}, {len(self.rules)} rules)"

    def rule(self, index: int) -> Rule:
        """The rule at a 0-based index (any integer type, e.g. numpy's; not bool)."""
        try:
            if isinstance(index, bool):
                raise TypeError
            i = operator.index(index)
        except TypeError:
            raise UnknownRuleError(f"rule index {index!r} is not an integer") from None
        if not 0 <= i < len(self.rules):
            raise UnknownRuleError(f"rule index {i} is out of range: the grammar "
                                   f"'{self.name}' has rules 0..{len(self.rules) - 1}")
        return self.rules[i]

    def initial(self) -> Graph:
        return initial_graph()

    def applicable(self, g: Graph) -> list[int]:
        """Ascending indices of the rules with at least one applicable match in g.

        Rules whose left sides match alike (same LHS structure, labels and
        deleted nodes, such as the ten joint rules) are matched once: the graph
        memoises the first applicable match per signature, which ``try_apply``
        then reuses.
        """
        return [r.index for r in self.rules if first_applicable_match(r, g) is not None]

    def count_matches(self, g: Graph) -> dict[int, int]:
        """Number of applicable matches per applicable rule (diagnostics and tests)."""
        counts = {}
        for r in self.rules:
            n = sum(1 for _ in applicable_matches(r, g))
            if n:
                counts[r.index] = n
        return counts

    def try_apply(self, g: Graph, index: int) -> Graph | None:
        """Apply rule ``index`` at its first applicable match, or None if it has none."""
        rule = self.rule(index)
        m = first_applicable_match(rule, g)
        return None if m is None else apply_rule(rule, g, m)

    def apply(self, g: Graph, index: int) -> Graph:
        out = self.try_apply(g, index)
        if out is None:
            raise RuleNotApplicableError(0, index, self.rules[index].name, self.applicable(g))
        return out

    def derive(self, rule_sequence: Iterable[int], start: Graph | None = None) -> Graph:
        """Apply a rule sequence from the initial graph; the error names the failing step."""
        g = initial_graph() if start is None else start
        for step, index in enumerate(rule_sequence):
            out = self.try_apply(g, index)
            if out is None:
                raise RuleNotApplicableError(step, index, self.rules[index].name, self.applicable(g))
            g = out
        return g

    def derivation(self, rule_sequence: Iterable[int]) -> list[Graph]:
        """Every intermediate graph of a derivation, the initial graph first."""
        graphs = [initial_graph()]
        for step, index in enumerate(rule_sequence):
            out = self.try_apply(graphs[-1], index)
            if out is None:
                raise RuleNotApplicableError(step, index, self.rules[index].name,
                                             self.applicable(graphs[-1]))
            graphs.append(out)
        return graphs


def parse_grammar(text: str, source: str = "<string>", name: str = "") -> Grammar:
    graphs = parse_dot(text, source)
    rules = [build_rule(dg, i, source) for i, dg in enumerate(graphs)]
    return Grammar(rules, name or Path(source).stem, source)


_cache: dict[tuple[str, float], Grammar] = {}


def load_grammar(path_or_name: str | os.PathLike | None = None) -> Grammar:
    """Load a grammar by built-in name (default ``terrestrial``) or from a ``.dot`` file."""
    if path_or_name is None:
        path_or_name = DEFAULT_GRAMMAR
    name = str(path_or_name)
    if name in BUILTIN_GRAMMARS:
        path, gname = BUILTIN_GRAMMARS[name], name
    else:
        path, gname = Path(name), Path(name).stem
    try:
        stat = path.stat()
    except OSError as exc:
        known = ", ".join(BUILTIN_GRAMMARS)
        raise GrammarError(f"cannot read grammar file ({exc.strerror}); give a path to a .dot "
                           f"file or a built-in grammar name ({known})", name) from None
    cache_key = (str(path.resolve()), stat.st_mtime)
    g = _cache.get(cache_key)
    if g is None:
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise GrammarError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", name) from None
        except OSError as exc:
            raise GrammarError(f"cannot read grammar file ({exc.strerror or exc})", name) from None
        g = _cache[cache_key] = parse_grammar(text, name, gname)
    return g


def parse_rule_sequence(text: str) -> list[int]:
    """Parse "0, 7, 1" or "0 7 1" (brackets allowed) into rule indices."""
    cleaned = text.replace(",", " ").replace("[", " ").replace("]", " ").split()
    out = []
    for tok in cleaned:
        try:
            out.append(int(tok))
        except ValueError:
            raise GrammarError(f"rule sequence: '{tok}' is not a rule index "
                               "(expected whole numbers separated by commas or spaces)") from None
    return out
