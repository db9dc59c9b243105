"""Reader for the subset of Graphviz DOT that RoboGrammar's grammar files use.

The reader turns text into :class:`DotGraph` records (nodes in order of first
mention, edges in statement order, raw attribute strings with their positions,
and subgraph membership). It knows nothing about rules; :mod:`.rules` gives the
records their meaning. Keeping raw strings with positions until conversion lets
a bad value be reported at its own line and column.

Semantics follow RoboGrammar's PEGTL reader (spec grammar.md §2.1–§2.2): a node
is created at its first mention from the node defaults of the current
subgraph; a re-mention merges new attributes onto the existing record; every
open subgraph records each mentioned node and edge as a member. Unlike the
original, a syntax error raises instead of silently ending the file.
"""

from __future__ import annotations

import dataclasses
import re

from .errors import GrammarError

KEYWORDS = {"strict", "graph", "digraph", "node", "edge", "subgraph"}
MAX_NESTING = 64  # deeper subgraph nesting is certainly not a grammar file


@dataclasses.dataclass(frozen=True)
class Value:
    """A raw attribute value and where it was written."""
    text: str
    line: int
    column: int


@dataclasses.dataclass
class DotNode:
    name: str
    attrs: dict[str, tuple[str, Value]]  # key -> (key as written, value)
    line: int
    column: int


@dataclasses.dataclass
class DotEdge:
    tail: int
    head: int
    attrs: dict[str, tuple[str, Value]]
    line: int
    column: int


@dataclasses.dataclass
class DotGraph:
    name: str
    line: int
    column: int
    nodes: list[DotNode]
    edges: list[DotEdge]
    node_members: dict[str, set[int]]  # subgraph name -> node indices
    edge_members: dict[str, set[int]]  # subgraph name -> edge indices
    subgraph_names: set[str]


@dataclasses.dataclass(frozen=True)
class Token:
    kind: str  # "id", "kw", "sym", "eof"
    text: str
    line: int
    column: int
    quoted: bool = False

    def describe(self) -> str:
        if self.kind == "eof":
            return "end of file"
        if self.quoted:
            return f'string "{self.text}"'
        return f"'{self.text}'"


_IDENT = re.compile(r"[A-Za-z_\x80-\U0010ffff][A-Za-z_0-9\x80-\U0010ffff]*")
_NUMERAL = re.compile(r"-?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)")
_SPACE = re.compile(r"[ \t\r\n\f\v]+")


class Lexer:
    def __init__(self, text: str, source: str):
        self.text = text
        self.source = source
        self.pos = 0
        self.line = 1
        self.line_start = 0

    def error(self, message: str, line: int, column: int) -> GrammarError:
        return GrammarError(message, self.source, line, column)

    def _advance_to(self, new_pos: int) -> None:
        chunk = self.text[self.pos:new_pos]
        newlines = chunk.count("\n")
        if newlines:
            self.line += newlines
            self.line_start = self.pos + chunk.rfind("\n") + 1
        self.pos = new_pos

    def _column(self) -> int:
        return self.pos - self.line_start + 1

    def _skip_space_and_comments(self) -> None:
        text = self.text
        while self.pos < len(text):
            m = _SPACE.match(text, self.pos)
            if m:
                self._advance_to(m.end())
                continue
            if text.startswith("//", self.pos) or text.startswith("#", self.pos):
                end = text.find("\n", self.pos)
                self._advance_to(len(text) if end < 0 else end)
                continue
            if text.startswith("/*", self.pos):
                line, col = self.line, self._column()
                end = text.find("*/", self.pos + 2)
                if end < 0:
                    raise self.error("unterminated comment: '/*' without '*/'", line, col)
                self._advance_to(end + 2)
                continue
            break

    def tokens(self) -> list[Token]:
        out: list[Token] = []
        text = self.text
        while True:
            self._skip_space_and_comments()
            line, col = self.line, self._column()
            if self.pos >= len(text):
                out.append(Token("eof", "", line, col))
                return out
            ch = text[self.pos]
            if text.startswith("->", self.pos) or text.startswith("--", self.pos):
                out.append(Token("sym", text[self.pos:self.pos + 2], line, col))
                self._advance_to(self.pos + 2)
            elif ch in "{}[]=;,":
                out.append(Token("sym", ch, line, col))
                self._advance_to(self.pos + 1)
            elif ch == '"':
                end = self.pos + 1
                while True:
                    end = text.find('"', end)
                    if end < 0:
                        raise self.error("unterminated string: '\"' without a closing '\"'", line, col)
                    if text[end - 1] == "\\":
                        end += 1
                        continue
                    break
                out.append(Token("id", text[self.pos + 1:end], line, col, quoted=True))
                self._advance_to(end + 1)
            elif (m := _NUMERAL.match(text, self.pos)) and m.end() > self.pos:
                end = m.end()
                if end < len(text) and (_IDENT.match(text, end) or text[end] == "."):
                    bad = re.match(r"[^\s,;\]\[{}=]+", text[self.pos:]).group()
                    raise self.error(f"malformed number '{bad}' (quote it if it is a name)", line, col)
                out.append(Token("id", m.group(), line, col))
                self._advance_to(end)
            elif (m := _IDENT.match(text, self.pos)):
                word = m.group()
                kind = "kw" if word.lower() in KEYWORDS else "id"
                out.append(Token(kind, word.lower() if kind == "kw" else word, line, col))
                self._advance_to(m.end())
            elif ch == "<":
                raise self.error("HTML strings ('<...>') are not supported in grammar files", line, col)
            elif ch == ":":
                raise self.error("node ports ('name:port') are not supported in grammar files", line, col)
            else:
                raise self.error(f"unexpected character {ch!r}", line, col)


class _Scope:
    """One open subgraph: its attribute defaults and its name (None when anonymous)."""

    def __init__(self, name, node_defaults, edge_defaults):
        self.name = name
        self.node_defaults = dict(node_defaults)
        self.edge_defaults = dict(edge_defaults)
        self.mentions: list[int] = []  # node indices mentioned while open, for edge blocks


class Parser:
    def __init__(self, text: str, source: str = "<string>"):
        self.source = source
        self.toks = Lexer(text, source).tokens()
        self.i = 0

    # -- token helpers -------------------------------------------------
    def peek(self, offset: int = 0) -> Token:
        return self.toks[min(self.i + offset, len(self.toks) - 1)]

    def next(self) -> Token:
        tok = self.toks[self.i]
        if tok.kind != "eof":
            self.i += 1
        return tok

    def error(self, expected: str, tok: Token | None = None) -> GrammarError:
        tok = tok or self.peek()
        return GrammarError(f"expected {expected}, found {tok.describe()}",
                            self.source, tok.line, tok.column)

    def accept_sym(self, sym: str) -> Token | None:
        tok = self.peek()
        if tok.kind == "sym" and tok.text == sym:
            return self.next()
        return None

    def expect_sym(self, sym: str, context: str = "") -> Token:
        tok = self.accept_sym(sym)
        if tok is None:
            raise self.error(f"'{sym}'{context}")
        return tok

    def expect_id(self, what: str) -> Token:
        tok = self.peek()
        if tok.kind != "id":
            raise self.error(what)
        return self.next()

    # -- grammar -------------------------------------------------------
    def parse_file(self) -> list[DotGraph]:
        graphs = []
        while self.peek().kind != "eof":
            graphs.append(self.parse_graph())
        return graphs

    def parse_graph(self) -> DotGraph:
        start = self.peek()
        if start.kind == "kw" and start.text == "strict":
            self.next()
        tok = self.peek()
        if not (tok.kind == "kw" and tok.text in ("graph", "digraph")):
            raise self.error("'digraph' (a rule) or end of file")
        self.next()
        name = ""
        if self.peek().kind == "id":
            name = self.next().text
        self.expect_sym("{", " to open the rule body")
        self.graph = DotGraph(name, start.line, start.column, [], [], {}, {}, set())
        self.node_index: dict[str, int] = {}
        self.scopes = [_Scope(None, {}, {})]
        self.parse_stmt_list()
        self.expect_sym("}", " to close the rule body")
        return self.graph

    def parse_stmt_list(self) -> None:
        while True:
            tok = self.peek()
            if tok.kind == "eof" or (tok.kind == "sym" and tok.text == "}"):
                return
            self.parse_stmt()
            self.accept_sym(";")

    def parse_stmt(self) -> None:
        tok = self.peek()
        if tok.kind == "kw" and tok.text in ("graph", "node", "edge"):
            self.next()
            if not (self.peek().kind == "sym" and self.peek().text == "["):
                raise self.error(f"'[' after '{tok.text}'")
            attrs = self.parse_attr_lists()
            if tok.text == "node":
                self.scopes[-1].node_defaults.update(attrs)
            elif tok.text == "edge":
                self.scopes[-1].edge_defaults.update(attrs)
            return
        if (tok.kind == "kw" and tok.text == "subgraph") or (tok.kind == "sym" and tok.text == "{"):
            members = self.parse_subgraph()
            if self.peek().kind == "sym" and self.peek().text in ("->", "--"):
                self.parse_edge_chain(members, tok)
            return
        if tok.kind == "id":
            if self.peek(1).kind == "sym" and self.peek(1).text == "=":
                self.next()
                self.next()
                self.expect_id("a value after '='")
                return
            self.next()
            index = self.mention_node(tok)
            if self.peek().kind == "sym" and self.peek().text in ("->", "--"):
                self.parse_edge_chain([index], tok)
                return
            if self.peek().kind == "sym" and self.peek().text == "[":
                self.graph.nodes[index].attrs.update(self.parse_attr_lists())
            return
        raise self.error("a statement (node, edge, subgraph or attribute)")

    def parse_subgraph(self) -> list[int]:
        open_tok = self.peek()
        name = None
        if open_tok.kind == "kw":
            self.next()
            if self.peek().kind == "id":
                name = self.next().text
        if len(self.scopes) >= MAX_NESTING:
            raise self.error(f"at most {MAX_NESTING} nested subgraphs", open_tok)
        self.expect_sym("{", " to open the subgraph")
        parent = self.scopes[-1]
        scope = _Scope(name, parent.node_defaults, parent.edge_defaults)
        if name is not None:
            self.graph.subgraph_names.add(name)
            self.graph.node_members.setdefault(name, set())
            self.graph.edge_members.setdefault(name, set())
        self.scopes.append(scope)
        try:
            self.parse_stmt_list()
            self.expect_sym("}", " to close the subgraph")
        finally:
            self.scopes.pop()
        return list(dict.fromkeys(scope.mentions))

    def parse_edge_chain(self, first: list[int], start: Token) -> None:
        groups = [first]
        while self.peek().kind == "sym" and self.peek().text in ("->", "--"):
            self.next()
            tok = self.peek()
            if tok.kind == "id":
                self.next()
                groups.append([self.mention_node(tok)])
            elif (tok.kind == "kw" and tok.text == "subgraph") or (tok.kind == "sym" and tok.text == "{"):
                groups.append(self.parse_subgraph())
            else:
                raise self.error("a node name or subgraph after the edge operator")
        attrs = {}
        if self.peek().kind == "sym" and self.peek().text == "[":
            attrs = self.parse_attr_lists()
        defaults = self.scopes[-1].edge_defaults
        for tails, heads in zip(groups, groups[1:]):
            for t in tails:
                for h in heads:
                    merged = dict(defaults)
                    merged.update(attrs)
                    index = len(self.graph.edges)
                    self.graph.edges.append(DotEdge(t, h, merged, start.line, start.column))
                    for scope in self.scopes:
                        if scope.name is not None:
                            self.graph.edge_members[scope.name].add(index)

    def mention_node(self, tok: Token) -> int:
        name = tok.text
        index = self.node_index.get(name)
        if index is None:
            index = len(self.graph.nodes)
            self.node_index[name] = index
            self.graph.nodes.append(DotNode(name, dict(self.scopes[-1].node_defaults),
                                            tok.line, tok.column))
        for scope in self.scopes:
            scope.mentions.append(index)
            if scope.name is not None:
                self.graph.node_members[scope.name].add(index)
        return index

    def parse_attr_lists(self) -> dict[str, tuple[str, Value]]:
        attrs: dict[str, tuple[str, Value]] = {}
        while self.accept_sym("["):
            while True:
                tok = self.peek()
                if tok.kind == "sym" and tok.text == "]":
                    self.next()
                    break
                key = self.expect_id("an attribute name or ']'")
                self.expect_sym("=", f" after attribute name '{key.text}'")
                value = self.expect_id(f"a value for attribute '{key.text}'")
                attrs[key.text] = (key.text, Value(value.text, value.line, value.column))
                if not (self.accept_sym(",") or self.accept_sym(";")):
                    nxt = self.peek()
                    if not (nxt.kind == "id" or (nxt.kind == "sym" and nxt.text == "]")):
                        raise self.error("',' , ';' or ']' in the attribute list")
        return attrs


def parse_dot(text: str, source: str = "<string>") -> list[DotGraph]:
    """Parse DOT text into graph records; raises GrammarError on any malformed input."""
    return Parser(text, source).parse_file()
