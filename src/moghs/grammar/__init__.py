"""Graph grammar layer: read RoboGrammar ``.dot`` grammars, rewrite designs, key them.

Typical use::

    from moghs.grammar import load_grammar, design_key
    grammar = load_grammar()                 # the built-in "terrestrial" grammar
    g = grammar.derive([0, 7, 6, 3])         # apply rules at their first match
    grammar.applicable(g)                    # [] -> complete design
    design_key(g)                            # stable, order-invariant identity
"""

from .errors import (DesignTooLargeError, GrammarError, GrammarWarning, RuleNotApplicableError,
                     UnknownRuleError)
from .grammar import (BUILTIN_GRAMMARS, DEFAULT_GRAMMAR, MAX_NODES, MAX_RULES, Grammar, load_grammar,
                      parse_grammar, parse_rule_sequence)
from .key import design_key
from .rewrite import apply_rule, applicable_matches, find_matches, first_applicable_match, is_applicable
from .rules import Rule
from .types import (Edge, EdgeAttrs, Graph, JointControlMode, JointType, LinkShape, Node,
                    NodeAttrs, initial_graph)

__all__ = [
    "DesignTooLargeError", "GrammarError", "GrammarWarning", "RuleNotApplicableError", "UnknownRuleError",
    "BUILTIN_GRAMMARS", "DEFAULT_GRAMMAR", "MAX_NODES", "MAX_RULES", "Grammar", "load_grammar", "parse_grammar",
    "parse_rule_sequence", "design_key", "apply_rule", "applicable_matches", "find_matches",
    "first_applicable_match", "is_applicable", "Rule", "Edge", "EdgeAttrs", "Graph",
    "JointControlMode", "JointType", "LinkShape", "Node", "NodeAttrs", "initial_graph",
]
