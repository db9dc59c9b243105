"""``moghs report`` and ``moghs demo``: look at results in a browser."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .common import UserError
from .progress import ProgressBar

DEMO_TASKS = ("flat", "design")


def register(sub) -> None:
    p = sub.add_parser(
        "report", help="write a static HTML report of a run or an experiment",
        description="Write DIR/index.html: the metrics table, the Pareto-front and hypervolume "
                    "plots, and a card per Pareto design (render, rule sequence, rewards, MJCF "
                    "file, motion video). The page needs no server and no network: open it "
                    "from the file system.")
    p.add_argument("source", metavar="RUN_OR_EXP", help="a run directory or an experiment directory")
    p.add_argument("-o", "--out", metavar="DIR", default=None,
                   help="report directory (default report/NAME)")
    p.add_argument("--no-video", action="store_true",
                   help="skip the motion videos (they re-plan each design's motion)")
    p.add_argument("--max-designs", type=int, default=12, metavar="N",
                   help="at most N design cards, spread along the front (default 12)")
    p.add_argument("--threads", type=int, default=0, help="planner threads (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run_report_cmd)

    d = sub.add_parser(
        "demo", help="a short MOGHS search with the quick planner, then its report",
        description="Run a small MOGHS search on the default grammar (flat,design, quick planner "
                    "preset), write its HTML report and print where to open it. Running it again "
                    "continues or reuses the same run.")
    d.add_argument("--episodes", type=int, default=60, help="search budget (default 60)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", metavar="DIR", default="runs/demo", help="run directory (default runs/demo)")
    d.add_argument("--report", metavar="DIR", default="report/demo",
                   help="report directory (default report/demo)")
    d.add_argument("--max-designs", type=int, default=8, metavar="N",
                   help="design cards in the report (default 8)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=run_demo_cmd)


def _report(source: Path, out: Path, videos: bool, max_cards: int, threads: int, quiet: bool) -> Path:
    from moghs.experiments.report import ReportError, write_report
    if max_cards < 1:
        raise UserError(f"--max-designs must be at least 1, got {max_cards}")
    started = time.perf_counter()

    def log(msg: str) -> None:
        if not quiet:
            print(f"report: {msg}", file=sys.stderr, flush=True)

    try:
        index = write_report(source, out, videos=videos, max_cards=max_cards, threads=threads, log=log)
    except ReportError as exc:
        raise UserError(str(exc)) from None
    log(f"done in {time.perf_counter() - started:.0f} s")
    return index


def run_report_cmd(args) -> int:
    source = Path(args.source)
    out = Path(args.out) if args.out else Path("report") / source.resolve().name
    index = _report(source, out, not args.no_video, args.max_designs, args.threads, args.quiet)
    print(f"open {index.resolve().as_uri()}")
    return 0


def run_demo_cmd(args) -> int:
    from moghs.experiments.runs import drive, open_or_create
    from moghs.experiments.store import RunError
    from moghs.search import SearchError, SearchSettings
    if args.episodes < 1:
        raise UserError(f"--episodes must be at least 1, got {args.episodes}")
    settings = SearchSettings(algo="moghs", tasks=list(DEMO_TASKS), episodes=args.episodes,
                              seed=args.seed, preset="quick")
    started = time.perf_counter()
    try:
        store = open_or_create(args.out, settings)
    except RunError as exc:
        raise UserError(f"{exc}; give another --out") from None
    print(f"demo: MOGHS on {','.join(DEMO_TASKS)} (quick planner), {args.episodes} episodes -> "
          f"{store.path}", file=sys.stderr)
    bar = ProgressBar(settings.episodes, store.episodes_done(), args.quiet)
    try:
        drive(store, settings, bar)
    except KeyboardInterrupt:
        bar.close()
        print(f"interrupted; run the demo again to continue {store.path}", file=sys.stderr)
        return 130
    except SearchError as exc:
        raise UserError(f"{store.path}: {exc}") from None
    except RunError as exc:  # another process is running the demo's run
        raise UserError(str(exc)) from None
    finally:
        bar.close()
        store.close()
    index = _report(Path(args.out), Path(args.report), True, args.max_designs, 0, args.quiet)
    print(f"demo finished in {(time.perf_counter() - started) / 60:.1f} min; "
          f"open {index.resolve().as_uri()}")
    return 0
