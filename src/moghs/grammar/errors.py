"""Errors and warnings of the grammar layer.

RoboGrammar stops reading a grammar file silently at the first malformed rule,
which turns a typo into a grammar with fewer rules. Here every problem in the
input names the file, line and column and what was expected.
"""

from __future__ import annotations

from moghs.errors import MoghsError

class GrammarError(MoghsError, ValueError):
    """A grammar file (or a rule sequence applied to a grammar) is not valid."""

    def __init__(self, message: str, source: str | None = None,
                 line: int | None = None, column: int | None = None):
        self.message = message
        self.source = source
        self.line = line
        self.column = column
        where = ""
        if source is not None:
            where = str(source)
            if line is not None:
                where += f":{line}"
                if column is not None:
                    where += f":{column}"
            where += ": "
        super().__init__(where + message)


class GrammarWarning(UserWarning):
    """Something in a grammar file is ignored (for example an unknown attribute key)."""


class RuleNotApplicableError(GrammarError):
    """The k-th rule of a rule sequence has no applicable match in the design so far."""

    def __init__(self, step: int, rule_index: int, rule_name: str, applicable: list[int]):
        self.step = step
        self.rule_index = rule_index
        self.rule_name = rule_name
        self.applicable = list(applicable)
        shown = ", ".join(str(a) for a in applicable) if applicable else "none (the design is complete or a dead end)"
        super().__init__(
            f"rule {rule_index} ({rule_name}) at position {step} of the sequence has no "
            f"applicable match; rules applicable there: {shown}")


class UnknownRuleError(GrammarError):
    """A rule index outside the grammar."""


class DesignTooLargeError(GrammarError):
    """A rule sequence or the design it derives is over a size limit.

    Derivation cost grows with the graph (every step copies and indexes it), so
    an unbounded sequence turns a typo or a generated string into minutes and
    gigabytes; the limits stop it before the work, and say how to raise them.
    """

    def __init__(self, message: str, limit: str, value: int):
        self.limit = limit
        self.value = value
        super().__init__(message)
