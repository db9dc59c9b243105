"""``write_report`` and ``moghs report``: the static HTML report of a run or an experiment.

A tiny real run (flat,design, tiny planner, 4 episodes) and its report are built once
(report_fixtures); the page must reference only files inside its directory, its images must
be real pictures, every card must show the design's rules and stored rewards, and the
re-planned motion must score what the run recorded.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from report_fixtures import (
    many_objective_experiment,
    many_objective_report,
    parse_html,
    reference_problems,
    references,
    rendering_or_skip,
    tiny_mock_experiment,
    tiny_real_report,
    tiny_real_run,
)

from moghs.cli.main import main
from moghs.experiments.report import STILL_SIZE, VIDEO_SIZE, ReportError, write_report


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_picture(path: Path, size=None, min_var: float = 100.0) -> None:
    with Image.open(path) as img:
        img.verify()
    with Image.open(path) as img:
        assert img.format == "PNG", path
        if size is not None:
            assert img.size == tuple(size), (path, img.size)
        grey = np.asarray(img.convert("L"), dtype=float)
    assert grey.var() > min_var, f"{path} looks blank (grey variance {grey.var():.1f})"


def pareto_rows(run: Path) -> dict[str, tuple[list[int], list[float]]]:
    conn = sqlite3.connect(run / "run.sqlite", timeout=30)
    try:
        return {k: (json.loads(r), json.loads(v))
                for k, r, v in conn.execute("SELECT design_key, rules, rewards FROM pareto")}
    finally:
        conn.close()


def first_seeds(run: Path) -> dict[str, list[int]]:
    conn = sqlite3.connect(run / "run.sqlite", timeout=30)
    try:
        out: dict[str, list[int]] = {}
        for k, s in conn.execute("SELECT design_key, seeds FROM evaluations ORDER BY episode"):
            out.setdefault(k, json.loads(s))
        return out
    finally:
        conn.close()


def num(v: float) -> str:  # the page's number format
    return f"{v:.4g}"


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    return tiny_real_run(tmp_path_factory)


@pytest.fixture(scope="module")
def report(tmp_path_factory, real_run):
    out = tiny_real_report(tmp_path_factory)
    return out, json.loads((out / "report.json").read_text()), parse_html((out / "index.html").read_text())


# ------------------------------------------------------------------ the page and its files

def test_index_and_report_json_exist(report, real_run):
    out, data, _ = report
    assert (out / "index.html").is_file()
    assert data["kind"] == "run" and data["objectives"] == ["flat", "design"]
    assert Path(data["source"]) == real_run
    assert data["cards"], "no design cards"


def test_page_references_only_files_inside_the_report(report):
    out, _, root = report
    refs = references(root)
    assert len(refs) >= 4  # plots and their SVG links at least
    for _, _, value in refs:
        assert not value.startswith(("http://", "https://", "//", "/", "file:")), value
    assert reference_problems(out) == []


def test_reference_checker_reports_bad_references(tmp_path):
    (tmp_path / "ok.png").write_bytes(b"x")
    (tmp_path / "index.html").write_text(
        "<html><head><link rel='icon' href='data:,'></head><body><a href='#top'>top</a>"
        "<img src='ok.png'><img src='missing.png'><img src='/etc/hosts'>"
        "<script src='https://cdn.example.com/x.js'></script><a href='../outside.txt'>x</a>"
        "</body></html>")
    (tmp_path.parent / "outside.txt").write_text("x")
    problems = reference_problems(tmp_path)
    assert len(problems) == 4, problems
    assert "missing.png" in problems[0] and "no such file" in problems[0]
    assert "absolute" in problems[1]
    assert "not a relative path" in problems[2]
    assert "outside the report" in problems[3]


def test_plots_and_stills_are_real_pictures(report):
    rendering_or_skip()
    out, data, _ = report
    assert_picture(out / "plots" / "front.png")
    assert_picture(out / "plots" / "hypervolume.png")
    for card in data["cards"]:
        assert "still" in card["files"], card["notes"]
        assert_picture(out / card["files"]["still"], size=STILL_SIZE)
        assert (out / card["files"]["mjcf"]).read_text().lstrip().startswith("<mujoco")


def test_cards_are_the_run_front_with_rules_and_rewards(report, real_run):
    out, data, root = report
    front = pareto_rows(real_run)
    cards = root.find_all("div", cls="pareto")
    assert len(cards) == len(data["cards"]) == len(front)  # all of it (under the 12-card limit)
    seeds = first_seeds(real_run)
    for node, card in zip(cards, data["cards"]):
        key = card["key"]
        rules, rewards = front[key]
        assert node.attrs["id"] == f"d-{key}"
        assert card["rules"] == rules and card["rewards"] == rewards
        assert card["seeds"] == seeds[key]
        assert card["found_by"] == ["moghs s0"]
        (code,) = node.find_all("code")
        assert code.text == ", ".join(map(str, rules))
        cells = [[td.text for td in tr.find_all("td")] for tr in node.find_all("tr")]
        assert [c[0] for c in cells] == ["flat", "design"]
        for (name, shown), value in zip(cells, rewards):
            assert shown.split(" (replayed")[0].strip() == num(value), (name, shown)
        assert key in node.find_all("h3")[0].text
    # sorted by the first objective, best first
    firsts = [c["rewards"][0] for c in data["cards"]]
    assert firsts == sorted(firsts, reverse=True)


def test_replayed_motion_scores_the_stored_reward(report):
    out, data, root = report
    for card, node in zip(data["cards"], root.find_all("div", cls="card")):
        assert set(card["replayed"]) == {"flat"}  # the planner task; design needs no motion
        assert card["replayed"]["flat"] == pytest.approx(card["rewards"][0], rel=1e-9, abs=1e-12)
        assert card["notes"] == []
        assert f"(replayed: {num(card['replayed']['flat'])})" in node.text


def test_motion_videos(report):
    rendering_or_skip()
    out, data, root = report
    for card, node in zip(data["cards"], root.find_all("div", cls="card")):
        rel = card["files"]["video:flat"]
        assert rel == f"designs/{card['key']}/flat.gif"
        with Image.open(out / rel) as gif:
            assert gif.format == "GIF" and gif.size == VIDEO_SIZE
            assert gif.n_frames > 1
        links = {a.attrs["href"]: a.text for a in node.find_all("a")}
        assert links[rel] == "motion on flat"
        assert links[card["files"]["mjcf"]] == "MJCF"


def test_run_metrics_table(report, real_run):
    from moghs.experiments.metrics import hypervolume
    _, _, root = report
    (table,) = [t for t in root.find_all("table") if t.attrs.get("id") == "metrics"]
    rows = [[c.text for c in tr.children if c.tag in ("td", "th")] for tr in table.find_all("tr")]
    assert rows[0][:4] == ["run", "episodes", "front", "HV ↑"]
    assert rows[1][0] == "moghs s0"
    assert rows[1][1].startswith("4 / 4 (complete)")
    vecs = np.array([v for _, v in pareto_rows(real_run).values()], dtype=float)
    assert rows[1][3] == num(hypervolume(vecs))


# ------------------------------------------------------------------ options and other sources

def test_no_video_gives_no_gifs(capsys, real_run, tmp_path):
    out = tmp_path / "novideo"
    code, stdout, err = run_cli(capsys, "report", real_run, "-o", out, "--no-video", "--quiet",
                                "--threads", "1")
    assert code == 0, err
    assert stdout.strip() == f"open {(out / 'index.html').resolve().as_uri()}"
    assert list(out.rglob("*.gif")) == []
    page = (out / "index.html").read_text()
    assert "motion on" not in page and ".gif" not in page
    data = json.loads((out / "report.json").read_text())
    assert data["cards"] and all(c["replayed"] == {} for c in data["cards"])
    assert reference_problems(out) == []


def test_max_designs_and_rewriting_a_report(real_run, tmp_path):
    out = tmp_path / "rep"
    write_report(real_run, out, videos=False, max_cards=12)
    n = len(json.loads((out / "report.json").read_text())["cards"])
    write_report(real_run, out, videos=False, max_cards=1)  # same directory: replaced, not merged
    data = json.loads((out / "report.json").read_text())
    assert len(data["cards"]) == 1
    assert [p.name for p in (out / "designs").iterdir()] == [data["cards"][0]["key"]]
    page = (out / "index.html").read_text()
    assert page.count("class='card pareto'") == 1 and "runner-up" not in page
    if n > 1:
        assert f"(1 of {n} shown)" in page
    assert reference_problems(out) == []


def test_report_of_a_mock_experiment(tmp_path_factory, tmp_path):
    from moghs.experiments.compare import Experiment, compute_metrics
    exp = tiny_mock_experiment(tmp_path_factory)
    out = tmp_path / "exp-report"
    write_report(exp, out, videos=True, threads=1)
    data = json.loads((out / "report.json").read_text())
    assert data["kind"] == "experiment" and data["objectives"] == ["mock_a", "mock_b"]
    assert list(out.rglob("*.gif")) == []  # mock objectives have no motion
    assert all(c["replayed"] == {} for c in data["cards"])
    page = (out / "index.html").read_text()
    root = parse_html(page)
    (table,) = [t for t in root.find_all("table") if t.attrs.get("id") == "metrics"]
    algos = [tr.find_all("td")[0].text for tr in table.find_all("tr")[1:]]
    assert algos == ["random", "moghs"]
    assert reference_problems(out) == []
    # the mock evaluator has no planner to name; two seeds: mean ± std
    assert "mock evaluator" in root.find_all("p", cls="sub")[0].text
    assert "planner preset" not in root.find_all("p", cls="sub")[0].text
    assert all(" ± " in td.text for tr in table.find_all("tr")[1:] for td in tr.find_all("td")[2:6])

    # one card per design on the reference front, with the values a run recorded for it
    res = compute_metrics(Experiment.open(exp))
    reference = {tuple(p) for p in res.reference_front.tolist()}
    on_front: dict[str, set[str]] = {}
    for algo, seed in Experiment.open(exp).spec.planned():
        for key, (_, vec) in pareto_rows(exp / "runs" / f"{algo}-s{seed}").items():
            if tuple(vec) in reference:
                on_front.setdefault(key, set()).add(f"{algo} s{seed}")
    assert {c["key"] for c in data["cards"]} == set(on_front)
    assert len(data["cards"]) == len(root.find_all("div", cls="pareto"))
    assert "shown)" not in page  # all of them are shown
    for card in data["cards"]:
        assert set(card["found_by"]) == on_front[card["key"]]
        assert tuple(card["rewards"]) in reference  # a recorded vector, not a merge of several
        run = exp / "runs" / card["found_by"][0].replace(" s", "-s")
        assert pareto_rows(run)[card["key"]][1] == card["rewards"]


def test_card_seeds_are_those_that_earned_the_stored_rewards(tmp_path_factory, tmp_path):
    """A re-evaluated design's stored vector is the component-wise best of its evaluations;
    the card's seed for objective i must be one whose evaluation scored value i."""
    exp = tiny_mock_experiment(tmp_path_factory)
    out = tmp_path / "exp-report"
    write_report(exp, out, videos=False)
    data = json.loads((out / "report.json").read_text())
    for card in data["cards"]:
        run = exp / "runs" / card["found_by"][0].replace(" s", "-s")
        conn = sqlite3.connect(run / "run.sqlite", timeout=30)
        try:
            evals = [(json.loads(s), json.loads(r)) for s, r in conn.execute(
                "SELECT seeds, rewards FROM evaluations WHERE design_key=? ORDER BY episode",
                (card["key"],))]
        finally:
            conn.close()
        assert evals, card["key"]
        for i, (seed, value) in enumerate(zip(card["seeds"], card["rewards"])):
            assert any(s[i] == seed and r[i] == value for s, r in evals), (card["key"], i, evals)

    # the same rule for every design of every run, where some design's best value in some
    # objective comes from a later evaluation than its first
    from moghs.experiments.report import _best_seeds
    later_best = 0
    for run in sorted((exp / "runs").iterdir()):
        conn = sqlite3.connect(run / "run.sqlite", timeout=30)
        try:
            rows = conn.execute("SELECT design_key, seeds, rewards FROM evaluations "
                                "ORDER BY episode").fetchall()
        finally:
            conn.close()
        per: dict[str, list[tuple[list[int], list[float]]]] = {}
        for key, seeds, rewards in rows:
            per.setdefault(key, []).append((json.loads(seeds), json.loads(rewards)))
        got = _best_seeds(run)
        assert set(got) == set(per)
        for key, evals in per.items():
            for i in range(2):
                best = max(r[i] for _, r in evals)
                first_best = next(s[i] for s, r in evals if r[i] == best)
                assert got[key][i] == first_best, (run.name, key, i, evals)
                later_best += first_best != evals[0][0][i]
    assert later_best >= 1, "no design is re-evaluated with a better value: the check is vacuous"


def test_report_refuses_a_directory_that_is_no_run(capsys, tmp_path):
    (tmp_path / "plain").mkdir()
    code, out, err = run_cli(capsys, "report", tmp_path / "plain", "-o", tmp_path / "rep", "--quiet")
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("moghs: error:"), err
    assert "is neither a run nor an experiment directory" in lines[0]
    assert not (tmp_path / "rep").exists()
    with pytest.raises(ReportError):
        write_report(tmp_path / "plain", tmp_path / "rep2")


def test_report_refuses_to_overwrite_other_files(capsys, real_run, tmp_path):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    code, out, err = run_cli(capsys, "report", real_run, "-o", busy, "--quiet", "--no-video")
    assert code == 2 and "is not a moghs report directory" in err, err
    assert [p.name for p in busy.iterdir()] == ["keep.txt"]
    # an index.html alone (someone else's page) does not make it a moghs report
    (busy / "index.html").write_text("<p>theirs</p>")
    code, out, err = run_cli(capsys, "report", real_run, "-o", busy, "--quiet", "--no-video")
    assert code == 2 and (busy / "index.html").read_text() == "<p>theirs</p>"
    code, out, err = run_cli(capsys, "report", real_run, "-o", tmp_path / "r", "--max-designs", "0")
    assert code == 2 and "--max-designs must be at least 1" in err, err


def test_small_front_is_followed_by_runners_up(tmp_path):
    """A front smaller than MIN_CARDS gets the next non-dominated layers, best first."""
    import moocore

    from moghs.experiments.report import MIN_CARDS
    from moghs.experiments.runs import read_run
    rendering_or_skip()
    run = tiny_mock_experiment_run(tmp_path)
    write_report(run, tmp_path / "r", videos=False, max_cards=12, min_cards=12)
    data = json.loads((tmp_path / "r" / "report.json").read_text())
    front_keys = {c["key"] for c in data["cards"]}
    ups = data["runners_up"]
    summary = read_run(run)
    valid = {k for k, v in zip(summary.keys, summary.vectors) if (v > -2.0).all()}
    expected = min(12 - len(front_keys), len(valid - front_keys))
    assert len(ups) == expected > 0
    assert not front_keys & {c["key"] for c in ups}
    # each runner-up is dominated by a front design, and no later one dominates an earlier one
    front = np.array([c["rewards"] for c in data["cards"]])
    for i, c in enumerate(ups):
        v = np.array(c["rewards"])
        assert any((f >= v).all() and (f > v).any() for f in front)
        later = np.array([u["rewards"] for u in ups[i + 1:]]).reshape(-1, len(v))
        assert not any((w >= v).all() and (w > v).any() for w in later)
    page = (tmp_path / "r" / "index.html").read_text()
    assert "Next best designs" in page
    assert len(parse_html(page).find_all("div", cls="runner-up")) == len(ups)
    assert MIN_CARDS >= 3  # the demo's report shows at least three designs
    assert reference_problems(tmp_path / "r") == []
    assert moocore.is_nondominated(front, maximise=True).all()


def tiny_mock_experiment_run(tmp_path) -> Path:
    """A 12-episode random-search mock run: a few designs on the front, more behind it."""
    from moghs.experiments.runs import drive
    from moghs.experiments.store import RunStore
    from moghs.search import SearchSettings
    settings = SearchSettings(algo="random", tasks=["mock_a", "mock_b"], episodes=12, seed=3,
                              evaluator="mock")
    store = RunStore.create(tmp_path / "run", settings.to_json())
    try:
        drive(store, settings)
    finally:
        store.close()
    return tmp_path / "run"


# ------------------------------------------------------------------ four and six objectives

def table_rows(root, table_id: str) -> list[list[str]]:
    (table,) = [t for t in root.find_all("table") if t.attrs.get("id") == table_id]
    return [[c.text for c in tr.children if c.tag in ("td", "th")] for tr in table.find_all("tr")]


@pytest.mark.parametrize("m", [4, 6])
def test_report_of_a_many_objective_experiment(tmp_path_factory, m):
    from moghs.experiments.results import MetricsResult
    exp = many_objective_experiment(tmp_path_factory, m)
    out = many_objective_report(tmp_path_factory, m)
    res = MetricsResult.read(exp / "metrics.json")
    objectives = [f"obj{i + 1}" for i in range(m)]
    data = json.loads((out / "report.json").read_text())
    assert data["objectives"] == objectives
    root = parse_html((out / "index.html").read_text())
    assert reference_problems(out) == []

    # metrics: one seed, so each cell is the value alone (no "± 0"), as in table.md
    rows = table_rows(root, "metrics")
    assert rows[0][:2] == ["algorithm", "runs"]
    for row in rows[1:]:
        s = res.summary[row[0]]
        assert row[1] == "1"
        assert row[2:6] == [num(s.stats[k].mean) for k in ("hv", "gd", "igd", "igd_plus")]

    # every objective has its column: each algorithm's best value, and the reference front's
    rows = table_rows(root, "objectives")
    assert rows[0] == ["front", "designs", *[f"best {o}" for o in objectives]]
    fronts = {**res.algorithm_fronts(), "reference front": res.reference_front}
    assert [r[0] for r in rows[1:]] == list(fronts)
    for row in rows[1:]:
        front = fronts[row[0]]
        assert row[1] == str(len(front))
        assert row[2:] == [num(v) for v in front.max(axis=0)]

    # every figure of a many-objective comparison, linked to its SVG
    imgs = {n.attrs["id"]: n.attrs["src"] for n in root.find_all("img") if "id" in n.attrs}
    assert imgs == {"front-plot": "plots/front.png", "parallel-plot": "plots/parallel.png",
                    "hv-plot": "plots/hypervolume.png"}
    for src in imgs.values():
        assert_picture(out / src)
        assert (out / src).with_suffix(".svg").is_file()
    captions = [f.text for f in root.find_all("figcaption")]
    assert f"every pair of the {m} objectives" in captions[0]
    assert f"across all {m} objectives" in captions[1]

    # cards: one row per objective with the stored reward
    cards = root.find_all("div", cls="pareto")
    assert cards and len(cards) == len(data["cards"])
    for node, card in zip(cards, data["cards"]):
        cells = [[td.text for td in tr.find_all("td")] for tr in node.find_all("tr")]
        assert [c[0] for c in cells] == objectives
        assert [c[1] for c in cells] == [num(v) for v in card["rewards"]]
        assert len(card["rewards"]) == len(card["seeds"]) == m


def test_two_objective_report_has_no_parallel_plot(report):
    out, _, root = report
    ids = {n.attrs.get("id") for n in root.find_all("img")}
    assert {"front-plot", "hv-plot"} <= ids and "parallel-plot" not in ids
    assert not (out / "plots" / "parallel.png").exists()
    caption = root.find_all("figcaption")[0].text
    assert caption.startswith("The run's Pareto front (") and "every pair" not in caption


# ------------------------------------------------------------------ a directory that cannot be written

def test_report_into_a_path_under_a_file(capsys, real_run, tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    code, out, err = run_cli(capsys, "report", real_run, "-o", blocker / "rep", "--quiet",
                             "--no-video")
    assert code == 2, (out, err)
    (line,) = err.strip().splitlines()
    assert line.startswith("moghs: error: cannot write the report to ") and "Traceback" not in err
    assert str(blocker / "rep") in line and "Not a directory" in line, line
    # -o naming the file itself
    code, out, err = run_cli(capsys, "report", real_run, "-o", blocker, "--quiet", "--no-video")
    assert code == 2 and "is a file, not a directory" in err and str(blocker) in err, err
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("errno_, reason", [(28, "No space left on device"),
                                             (13, "Permission denied")])
def test_report_on_a_full_or_read_only_disk(capsys, monkeypatch, real_run, tmp_path, errno_, reason):
    """Tests run as root, where a read-only mode does not stop writes: the disk's refusal is
    simulated where the report writes its page."""
    import os
    real_write = Path.write_text

    def refuse(self, *args, **kwargs):
        if self.name == "index.html":
            raise OSError(errno_, os.strerror(errno_), str(self))
        return real_write(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", refuse)
    out = tmp_path / "rep"
    code, stdout, err = run_cli(capsys, "report", real_run, "-o", out, "--quiet", "--no-video")
    assert code == 2, (stdout, err)
    (line,) = err.strip().splitlines()
    assert line == f"moghs: error: cannot write the report to {out}: {reason} ({out / 'index.html'})"
    # what was written says it is a moghs report, so the same command can run again once the
    # disk has room, and replaces it
    monkeypatch.setattr(Path, "write_text", real_write)
    code, stdout, err = run_cli(capsys, "report", real_run, "-o", out, "--quiet", "--no-video")
    assert code == 0, err
    assert (out / "index.html").is_file() and json.loads((out / "report.json").read_text())["cards"]


def test_report_into_a_read_only_directory(capsys, real_run, tmp_path):
    import os
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):  # root: the mode does not stop writes
            pytest.skip("running as root: a read-only mode does not stop writes "
                        "(test_report_on_a_full_or_read_only_disk simulates it)")
        code, out, err = run_cli(capsys, "report", real_run, "-o", ro / "rep", "--quiet",
                                 "--no-video")
        assert code == 2 and "Permission denied" in err and str(ro / "rep") in err, err
        assert len(err.strip().splitlines()) == 1
    finally:
        ro.chmod(0o755)
