"""The one base class of every error that is the user's input, not a bug.

Each layer raises its own subclass (a grammar file that does not parse, an
unknown task, a run directory that cannot be read), so library callers can
catch precisely; the CLI catches :class:`MoghsError` once and prints one line,
and anything else is a bug and keeps its traceback. The module sits below every
layer so that none needs an upward import to use it.
"""

from __future__ import annotations


class MoghsError(Exception):
    """An error in what the user asked for or gave: printed as one line, exit code 2."""
