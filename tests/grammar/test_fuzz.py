"""Fuzzed grammar text: the reader either succeeds or raises GrammarError, never
anything else, and never hangs.

Each case mutates one of the five reference grammar files with a seeded random
sequence of edits (span deletions, random characters, DOT tokens, truncation,
line duplication and swaps). Grammars that still parse are also driven through a
short random derivation, which must not raise at all. Every case runs under a
``signal.alarm`` guard of CASE_TIMEOUT_S seconds; nothing else about timing is
asserted.
"""

from __future__ import annotations

import contextlib
import random
import signal
import traceback
import warnings

import pytest

from moghs.grammar import GrammarError, GrammarWarning, initial_graph, parse_grammar

from conftest import REFERENCE_GRAMMARS

CASES_PER_FILE = 80
CASE_TIMEOUT_S = 10
DERIVATION_DEPTH = 15

TOKENS = ["digraph", "DIGRAPH", "strict", "graph", "subgraph", "node", "edge", "L", "R", "l",
          "{", "}", "[", "]", "=", ";", ",", "->", "--", '"', '"x"', '""', "/*", "*/", "//", "#",
          "\n", "<", ">", ":", "\\", "\\\"", "-", ".", "0", "-1.5", ".5", "1e5", "1.2.3",
          "shape=capsule", "shape=blob", "type=hinge", "type=fixed", "mirror=true",
          'require_label="body"', 'label="limb"', 'id="parent_edges"', 'axis_angle="0 1 0 90"',
          'joint_axis="1 0 0"', "length=0.1x", "length=", "node [shape=capsule]",
          "subgraph L {", "subgraph R {", "a -> b", "{a b} -> c", "x [", "é", "\u2192", "\x00"]
ALPHABET = "abcLR_019 .-\n\t{}[]=;,\"'#/*<>:\\\x00\x7fé€"


class CaseTimeout(Exception):
    pass


@contextlib.contextmanager
def alarm(seconds: int):
    """Raise CaseTimeout if the block runs longer than ``seconds`` (POSIX main thread)."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def handler(signum, frame):
        raise CaseTimeout(f"case did not finish within {seconds} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


CHAR_OPS = ["delete", "chars", "token", "token", "truncate", "dup_line", "swap_lines", "replace"]
# Line-level edits keep the text lexically valid more often, so more cases reach the
# rule builder and rewriting with odd rules (edges in L only, nodes moved between sides).
LINE_OPS = ["dup_line", "swap_lines", "drop_line", "drop_line", "token_line"]


def mutate(text: str, rng: random.Random, line_level: bool = False) -> tuple[str, list[str]]:
    ops = []
    for _ in range(rng.randint(1, 4)):
        kind = rng.choice(LINE_OPS if line_level else CHAR_OPS)
        n = len(text)
        pos = rng.randint(0, n)
        if kind == "delete" and n:
            length = rng.randint(1, 30)
            text = text[:pos] + text[pos + length:]
            ops.append(f"delete {pos}+{length}")
        elif kind == "chars":
            chunk = "".join(rng.choice(ALPHABET) for _ in range(rng.randint(1, 10)))
            text = text[:pos] + chunk + text[pos:]
            ops.append(f"insert {pos} {chunk!r}")
        elif kind == "token":
            tok = rng.choice(TOKENS)
            sep = rng.choice(["", " "])
            text = text[:pos] + sep + tok + sep + text[pos:]
            ops.append(f"insert {pos} {tok!r}")
        elif kind == "truncate":
            text = text[:pos]
            ops.append(f"truncate {pos}")
        elif kind in ("dup_line", "swap_lines", "drop_line", "token_line"):
            lines = text.split("\n")
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            if kind == "dup_line":
                lines.insert(j, lines[i])
            elif kind == "swap_lines":
                lines[i], lines[j] = lines[j], lines[i]
            elif kind == "drop_line":
                del lines[i]
                lines = lines or [""]
            else:
                lines.insert(i, rng.choice(TOKENS))
            text = "\n".join(lines)
            ops.append(f"{kind} {i} {j}")
        elif kind == "replace" and n:
            ch = rng.choice(ALPHABET)
            p = min(pos, n - 1)
            text = text[:p] + ch + text[p + 1:]
            ops.append(f"replace {p} {ch!r}")
    return text, ops


def run_case(text: str, source: str, rng: random.Random) -> str:
    """Parse, and on success derive a little. Returns 'parsed' or 'error'."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GrammarWarning)
        try:
            grammar = parse_grammar(text, source)
        except GrammarError as err:
            # A located error names a plausible position.
            if err.line is not None:
                assert 1 <= err.line <= text.count("\n") + 1
                assert err.column is None or err.column >= 1
            return "error"
    g = initial_graph()
    for _ in range(DERIVATION_DEPTH):
        app = grammar.applicable(g)
        if not app:
            break
        out = grammar.try_apply(g, rng.choice(app))
        assert out is not None
        g = out
    return "parsed"


@pytest.mark.parametrize("name", sorted(REFERENCE_GRAMMARS))
def test_fuzzed_reference_grammars(name, reference_grammar_path):
    original = reference_grammar_path(name).read_text(encoding="utf-8")
    outcomes = {"parsed": 0, "error": 0}
    for case in range(CASES_PER_FILE):
        rng = random.Random(f"{name}-{case}")
        text, ops = mutate(original, rng, line_level=case % 2 == 1)
        try:
            with alarm(CASE_TIMEOUT_S):
                outcomes[run_case(text, f"fuzz-{name}-{case}.dot", rng)] += 1
        except CaseTimeout:
            pytest.fail(f"{name} case {case} ({'; '.join(ops)}) hung")
        except Exception:  # noqa: BLE001 - anything but GrammarError is a failure
            pytest.fail(f"{name} case {case} ({'; '.join(ops)}) raised a non-GrammarError:\n"
                        + traceback.format_exc())
    assert outcomes["error"] > 0  # the mutations do break things


PATHOLOGICAL = {
    "deep_nesting": "digraph r { subgraph L { a } subgraph R { a " + "{ " * 500 + "}" * 500 + " } }",
    "deep_edge_blocks": "digraph r { subgraph L { a } subgraph R { a -> " + "{ b -> " * 300
                        + "c" + " }" * 300 + " } }",
    "long_chain": "digraph r { subgraph L { a [require_label=x] } subgraph R { "
                  + " -> ".join(f"n{i}" for i in range(3000)) + " } }",
    "many_rules": "".join(f"digraph r{i} {{ subgraph L {{ a [require_label=x] }} subgraph R {{ a }} }}\n"
                          for i in range(2000)),
    "big_attr_list": "digraph r { subgraph L { a [" + ", ".join(f"k{i}=v" for i in range(5000))
                     + "] } subgraph R { a } }",
    "long_string": 'digraph r { subgraph L { a [label="' + "x" * 200000 + '"] } subgraph R { a } }',
    "only_open_braces": "{" * 10000,
    "nul_bytes": "\x00" * 100,
    "backslashes": 'digraph r { subgraph L { a [label="\\\\\\"] } }',
    "unclosed_comment_at_end": "digraph r { subgraph L { a } subgraph R { a } } /*",
    "bom": "\ufeffdigraph r { subgraph L { a } subgraph R { a } }",
}


@pytest.mark.parametrize("case", sorted(PATHOLOGICAL))
def test_pathological_inputs(case):
    text = PATHOLOGICAL[case]
    try:
        with alarm(CASE_TIMEOUT_S):
            run_case(text, f"{case}.dot", random.Random(case))
    except CaseTimeout:
        pytest.fail(f"{case} hung")
    except Exception:  # noqa: BLE001
        pytest.fail(f"{case} raised a non-GrammarError:\n" + traceback.format_exc())
