"""Helpers shared by test_report.py and test_report_browser.py: a tiny real run and its
report (built once per test session and reused), a tiny mock experiment, and a small
HTML reader for the report pages.

The real run is MOGHS on flat,design with the tiny planner preset, 4 episodes and one
Adam step per episode: a few seconds of planning, a front of a few designs.
"""

from __future__ import annotations

import os
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is first imported, if it is not yet

TINY = {"opt_iter": 1, "num_samples": 2, "batch_size": 4, "torch_threads": 1}
RUN_EPISODES = 4

_cache: dict[str, Path] = {}


def rendering_or_skip() -> str:
    """The offscreen GL backend; skips the calling test where rendering is impossible."""
    from moghs.sim.render import RenderError, gl_backend
    try:
        return gl_backend()
    except RenderError as exc:
        pytest.skip(f"offscreen rendering unavailable: {exc}")


def real_run_settings():
    from moghs.search import SearchSettings
    return SearchSettings(algo="moghs", tasks=["flat", "design"], episodes=RUN_EPISODES, seed=0,
                          preset="tiny", algo_overrides=dict(TINY), workers=1)


def tiny_real_run(tmp_path_factory) -> Path:
    """A finished 4-episode MOGHS run on flat,design (tiny planner), made once per session."""
    if "run" not in _cache:
        from moghs.experiments.runs import drive, open_or_create
        path = tmp_path_factory.mktemp("report-run") / "run"
        settings = real_run_settings()
        store = open_or_create(path, settings)
        try:
            drive(store, settings)
        finally:
            store.close()
        _cache["run"] = path
    return _cache["run"]


def tiny_real_report(tmp_path_factory) -> Path:
    """The report (with videos) of :func:`tiny_real_run`, made once per session. Do not modify it."""
    if "report" not in _cache:
        from moghs.experiments.report import write_report
        run = tiny_real_run(tmp_path_factory)
        out = tmp_path_factory.mktemp("report-html") / "report"
        write_report(run, out, videos=True, threads=1)
        _cache["report"] = out
    return _cache["report"]


def tiny_mock_experiment(tmp_path_factory) -> Path:
    """A finished mock experiment: random and moghs, seeds 0 and 1, 4 episodes each."""
    if "experiment" not in _cache:
        from moghs.experiments.compare import CompareSpec, Experiment
        root = tmp_path_factory.mktemp("report-exp") / "exp"
        spec = CompareSpec(combo="mock_a-mock_b", tasks=["mock_a", "mock_b"],
                           algos=["random", "moghs"], seeds=[0, 1], episodes=4, evaluator="mock",
                           algo_overrides=dict(TINY))
        Experiment.create(root, spec).run()
        _cache["experiment"] = root
    return _cache["experiment"]


MANY_EPISODES = 5


def many_objective_experiment(tmp_path_factory, m: int) -> Path:
    """A finished m-objective mock experiment (objectives obj1..objm), made once per session:
    random and moghs, one seed (so the tables show single runs), 5 episodes; results written."""
    key = f"experiment-m{m}"
    if key not in _cache:
        from moghs.experiments.compare import CompareSpec, Experiment
        from moghs.experiments.results import compute_metrics, write_results
        tasks = [f"obj{i + 1}" for i in range(m)]
        root = tmp_path_factory.mktemp(f"exp-m{m}") / "exp"
        spec = CompareSpec(combo="-".join(tasks), tasks=tasks, algos=["random", "moghs"],
                           seeds=[0], episodes=MANY_EPISODES, evaluator="mock",
                           algo_overrides=dict(TINY), workers=1)
        exp = Experiment.create(root, spec)
        exp.run()
        write_results(exp, compute_metrics(exp))
        _cache[key] = root
    return _cache[key]


def many_objective_report(tmp_path_factory, m: int) -> Path:
    """The report (no videos: mock objectives have no motion) of :func:`many_objective_experiment`."""
    key = f"report-m{m}"
    if key not in _cache:
        from moghs.experiments.report import write_report
        out = tmp_path_factory.mktemp(f"report-m{m}") / "report"
        write_report(many_objective_experiment(tmp_path_factory, m), out, videos=False, threads=1)
        _cache[key] = out
    return _cache[key]


# ------------------------------------------------------------------ reading the HTML

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
        "track", "wbr"}


class Node:
    def __init__(self, tag: str, attrs: dict, parent: "Node | None"):
        self.tag, self.attrs, self.parent = tag, attrs, parent
        self.children: list[Node] = []
        self.parts: list[str] = []  # text, in order (own text and children's)

    @property
    def text(self) -> str:
        return "".join(self.parts)

    def iter(self):
        yield self
        for c in self.children:
            yield from c.iter()

    def find_all(self, tag: str | None = None, cls: str | None = None) -> list["Node"]:
        return [n for n in self.iter() if (tag is None or n.tag == tag)
                and (cls is None or cls in n.attrs.get("class", "").split())]


class _Builder(HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.root = Node("#document", {}, None)
        self.cur = self.root

    def handle_starttag(self, tag, attrs):
        node = Node(tag, {k: (v or "") for k, v in attrs}, self.cur)
        self.cur.children.append(node)
        if tag not in VOID:
            self.cur = node

    def handle_startendtag(self, tag, attrs):
        self.cur.children.append(Node(tag, {k: (v or "") for k, v in attrs}, self.cur))

    def handle_endtag(self, tag):
        node = self.cur
        while node is not None and node.tag != tag:
            node = node.parent
        if node is not None and node.parent is not None:
            self.cur = node.parent

    def handle_data(self, data):
        node = self.cur
        while node is not None:
            node.parts.append(data)
            node = node.parent


def parse_html(text: str) -> Node:
    b = _Builder()
    b.feed(text)
    b.close()
    return b.root


def references(root: Node) -> list[tuple[str, str, str]]:
    """(tag, attribute, value) of every src/href attribute in the page."""
    return [(n.tag, a, n.attrs[a]) for n in root.iter() for a in ("src", "href") if a in n.attrs]


def reference_problems(report_dir: Path, page: Path | None = None) -> list[str]:
    """What is wrong with the page's src/href references: each must be a relative path to a
    file inside the report directory (``data:`` URIs and ``#fragments`` need no file)."""
    report_dir = Path(report_dir).resolve()
    page = page or report_dir / "index.html"
    problems = []
    for tag, attr, value in references(parse_html(page.read_text())):
        where = f"<{tag} {attr}={value!r}>"
        parts = urlsplit(value)
        if parts.scheme == "data" or (not parts.scheme and not parts.path and value.startswith("#")):
            continue
        if parts.scheme or parts.netloc:
            problems.append(f"{where}: not a relative path (scheme {parts.scheme!r})")
            continue
        if value.startswith("/") or parts.path.startswith("/"):
            problems.append(f"{where}: absolute path")
            continue
        target = (page.parent / unquote(parts.path)).resolve()
        if report_dir not in target.parents and target != report_dir:
            problems.append(f"{where}: points outside the report directory")
        elif not target.is_file():
            problems.append(f"{where}: no such file")
    return problems
