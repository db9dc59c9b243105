"""A grammar: the ordered rules of one file, and derivations over them.

The action space of every search is the rule index alone; a rule is always
applied at its first applicable match (spec grammar.md §3.5).
"""

from __future__ import annotations

import operator
import os
import re
from pathlib import Path
from typing import Iterable, Sequence

from .dot import parse_dot
from .errors import DesignTooLargeError, GrammarError, RuleNotApplicableError, UnknownRuleError
from .rewrite import apply_rule, applicable_matches, first_applicable_match
from .rules import Rule, build_rule
from .types import Graph, initial_graph

BUILTIN_DIR = Path(__file__).with_name("data")
BUILTIN_GRAMMARS = {"terrestrial": BUILTIN_DIR / "terrestrial.dot"}
DEFAULT_GRAMMAR = "terrestrial"

# Design-size limits. Every derivation step copies and indexes the graph, so the
# cost of a sequence grows with the square of its length; without a limit a
# 10,000-rule string ran for minutes into tens of gigabytes. The search stops at
# depth 40, and a terrestrial rule adds at most about 2 nodes and 2.5 edges, so a
# design of MAX_RULES rules stays under MAX_NODES: the defaults bind only on
# runaway input, which they bound to seconds and well under a gigabyte.
MAX_RULES = 1000
MAX_NODES = 5000  # bounds the edges of a graph as well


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

    def derive(self, rule_sequence: Iterable[int], start: Graph | None = None, *,
               max_rules: int = MAX_RULES, max_nodes: int = MAX_NODES) -> Graph:
        """Apply a rule sequence from the initial graph; the error names the failing step.

        The size limits are checked step by step, before the next rule is
        applied, so an oversized sequence fails early instead of after the work.
        """
        g = initial_graph() if start is None else start
        for g in self.iter_derivation(rule_sequence, start, max_rules=max_rules,
                                      max_nodes=max_nodes):
            pass
        return g

    def derivation(self, rule_sequence: Iterable[int], *, max_rules: int = MAX_RULES,
                   max_nodes: int = MAX_NODES) -> list[Graph]:
        """Every intermediate graph of a derivation, the initial graph first.

        Holding every graph costs memory quadratic in the length (each keeps its
        own matching index); callers that only need one prefix at a time should
        use :meth:`iter_derivation`.
        """
        return [initial_graph()] + list(self.iter_derivation(
            rule_sequence, max_rules=max_rules, max_nodes=max_nodes))

    def iter_derivation(self, rule_sequence: Iterable[int], start: Graph | None = None, *,
                        max_rules: int = MAX_RULES, max_nodes: int = MAX_NODES):
        """The graph after each rule of a sequence (not the start graph), one at a time."""
        check_limit("max_rules", max_rules)
        check_limit("max_nodes", max_nodes)
        g = initial_graph() if start is None else start
        for step, index in enumerate(rule_sequence):
            if step >= max_rules:
                raise _too_many_rules(max_rules)
            out = self.try_apply(g, index)
            if out is None:
                raise RuleNotApplicableError(step, index, self.rules[index].name, self.applicable(g))
            g = out
            _check_size(g, step, index, max_nodes)
            yield g


def check_limit(name: str, value: int) -> int:
    """A size limit must be a whole number of at least 1 (a limit of 0 would reject every design)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise GrammarError(f"{name} must be a whole number of at least 1, got {value!r}")
    return value


def _too_many_rules(max_rules: int) -> DesignTooLargeError:
    return DesignTooLargeError(
        f"rule sequence: more than {max_rules} rules, over the design-size limit "
        f"max_rules={max_rules}; give a shorter sequence or raise the limit (--max-rules N "
        f"on the command line, max_rules=N in Python)", "max_rules", max_rules)


def _check_size(g: Graph, step: int, index: int, max_nodes: int) -> None:
    for what, n in (("nodes", len(g.nodes)), ("edges", len(g.edges))):
        if n > max_nodes:
            raise DesignTooLargeError(
                f"rule {index} at position {step} of the sequence makes a design of {n} {what}, "
                f"over the design-size limit max_nodes={max_nodes} (nodes and edges each); "
                f"give a smaller design or raise the limit (--max-nodes N on the command line, "
                f"max_nodes=N in Python)", "max_nodes", max_nodes)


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


_TOKEN = re.compile(r"[^\s,\[\]]+")
_MAX_INDEX_DIGITS = 9  # no grammar has a billion rules; longer digit strings are typos


def parse_rule_sequence(text: str, max_rules: int = MAX_RULES) -> list[int]:
    """Parse "0, 7, 1" or "0 7 1" (brackets allowed) into rule indices.

    Only plain ASCII digits are indices: ``int()`` would also take ``1_0`` (10),
    ``+3`` or non-ASCII digits, which are typos here, not rule numbers. Tokens
    are read lazily, so an oversized sequence fails at token ``max_rules + 1``
    without splitting the rest of the text.
    """
    check_limit("max_rules", max_rules)
    out = []
    for position, match in enumerate(_TOKEN.finditer(text)):
        if position >= max_rules:
            raise _too_many_rules(max_rules)
        tok = match.group()
        shown = tok if len(tok) <= 24 else tok[:21] + "..."
        if not (tok.isascii() and tok.isdigit()):
            raise GrammarError(f"rule sequence: {shown!r} at position {position} is not a rule "
                               "index (expected whole numbers 0, 1, 2, ... written with the "
                               "digits 0-9, separated by commas or spaces)")
        if len(tok) > _MAX_INDEX_DIGITS:
            raise GrammarError(f"rule sequence: {shown!r} at position {position} is too large "
                               "to be a rule index (see `moghs grammar show` for the rules)")
        out.append(int(tok))
    return out
