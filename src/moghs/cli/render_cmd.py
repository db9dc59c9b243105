"""``moghs render``: a picture of a design, or a video of its motion on a task."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import UserError, add_grammar_option, add_rules_option
from .design_cmd import add_size_options, complete_design, limited_rules

DEFAULT_STILL = "design.png"
MAX_SIZE = 4096  # pixels per side
MAX_GIF_FPS = 50  # GIF delays are in 1/100 s and players slow anything below 2/100 s
# Control steps a video may replay: 32 paper episodes (about 4.5 minutes of motion at
# 16 physics steps of 1/240 s), so that a wrong file cannot make a video of hours.
MAX_VIDEO_STEPS = 4096


def register(sub) -> None:
    p = sub.add_parser(
        "render", help="draw a design: a PNG still, or a GIF/MP4 of its motion",
        description="Render a complete design offscreen (MuJoCo's renderer, EGL or OSMesa; no "
                    "display needed). Without --video: a PNG of the robot at its spawn pose, on "
                    "the task's terrain (--task) or --terrain (default flat). With --video: the "
                    "motion on --task (default flat), replayed from --inputs as saved by "
                    "`moghs evaluate --save-inputs`, or planned once with --seed and --preset; "
                    "a passive task (height) shows the unplanned episode.")
    add_rules_option(p)
    add_size_options(p)
    add_grammar_option(p)
    p.add_argument("-o", "--output", metavar="FILE.png", default=None,
                   help=f"the still to write (default {DEFAULT_STILL}; with --video only if given)")
    p.add_argument("--task", default=None, metavar="NAME",
                   help="the task whose terrain (and, for --video, motion) is shown (see `moghs tasks`)")
    p.add_argument("--terrain", default=None, metavar="NAME",
                   help="the terrain to show instead of the task's (e.g. ridged, hill)")
    p.add_argument("--video", metavar="FILE.gif|FILE.mp4", default=None,
                   help="write the motion as a video (.mp4 needs ffmpeg on PATH)")
    p.add_argument("--inputs", metavar="FILE.npy", default=None,
                   help="replay these saved planner inputs instead of planning")
    p.add_argument("--seed", type=int, default=0,
                   help="planner seed when planning, 0 to 2**63 - 1 (default 0)")
    p.add_argument("--preset", default="paper",
                   help="planner preset when planning: paper (default, minutes), fast, quick or tiny")
    p.add_argument("--width", type=int, default=640, help="image width in pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="image height in pixels (default 480)")
    p.add_argument("--fps", type=int, default=30,
                   help="video frame rate; the video plays in real time (default 30)")
    p.set_defaults(func=run_render)


def _task(args):
    """The task named by --task (or flat for a video), with --terrain applied; None for neither."""
    import dataclasses

    from moghs.config import ConfigError
    from moghs.tasks import TASKS, UnknownTaskError, get_task
    name = args.task if args.task is not None else ("flat" if args.video else None)
    if name is None:
        return None
    if name not in TASKS:
        raise UserError(str(UnknownTaskError(name)))
    fields = {f.name for f in dataclasses.fields(TASKS[name].default_config())}
    overrides = {"terrain": args.terrain} if args.terrain and "terrain" in fields else {}
    try:
        return get_task(name, **overrides)
    except ConfigError as exc:
        raise UserError(str(exc)) from None


def _check_args(args) -> tuple[Path | None, Path | None]:
    from moghs.sim.render import RenderError, check_video_path
    from moghs.sim.terrains import UnknownTerrainError, make_terrain
    for what, value in (("--width", args.width), ("--height", args.height)):
        if not 1 <= value <= MAX_SIZE:
            raise UserError(f"{what} must be between 1 and {MAX_SIZE}, got {value}")
    still = args.output if args.output is not None else (None if args.video else DEFAULT_STILL)
    if still is not None and Path(still).suffix.lower() != ".png":
        raise UserError(f"the still is a PNG: -o needs a .png name, not '{Path(still).name}'")
    video = None
    if args.video is not None:
        try:
            video = check_video_path(args.video)
        except RenderError as exc:
            raise UserError(str(exc)) from None
        limit = MAX_GIF_FPS if video.suffix.lower() == ".gif" else 240
        if not 1 <= args.fps <= limit:
            raise UserError(f"--fps must be between 1 and {limit} for {video.suffix.lower()}, "
                            f"got {args.fps}")
    elif args.inputs is not None:
        raise UserError("--inputs replays a motion: give --video FILE.gif as well")
    if args.terrain is not None:
        try:
            make_terrain(args.terrain)
        except UnknownTerrainError as exc:
            raise UserError(str(exc)) from None
    return (Path(still) if still is not None else None), video


def _inputs(args, task, robot, pre, world, planner, replay):
    """The inputs to replay, and a note on where they came from."""
    import numpy as np
    if replay is not None:
        return replay, f"replayed from {args.inputs}"
    if task.kind == "passive":
        steps = getattr(task.config, "steps", planner.episode_len * planner.interval)
        n = max(1, steps // planner.interval)
        return np.zeros((n, world.dof)), "passive episode (joint targets 0)"
    if args.preset not in ("quick", "tiny"):
        print(f"moghs: planning {task.name} with the {args.preset} preset (this takes a while; "
              "--preset quick for a preview)", file=sys.stderr)
    result = task.evaluate(robot, pre, args.seed, planner)
    status = (f"reward {result.reward:.4f}" if result.valid
              else f"invalid: {result.reason}")
    return result.inputs, f"planned with the {args.preset} preset, seed {args.seed}: {status}"


def run_render(args) -> int:
    from moghs.config import ConfigError, check_seed
    from moghs.control.config import planner_preset
    from moghs.control.trajectory import replay_states
    from moghs.sim.render import (RenderError, gl_backend, render_frames, render_still,
                                  write_video)
    from moghs.sim.world import build_world
    from moghs.tasks.evaluate import check_inputs, open_inputs

    still, video = _check_args(args)
    check_seed("--seed", args.seed)
    rules, limits = limited_rules(args)
    task = _task(args)
    if video is not None and task.kind == "design":
        raise UserError(f"task '{task.name}' is a formula of the morphology and has no motion; "
                        "drop --video for a still, or pick an mpc or passive task")
    try:
        planner = planner_preset(args.preset)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    try:
        backend = gl_backend()  # before any planning: fail in a second, not after minutes
    except RenderError as exc:
        raise UserError(str(exc)) from None

    saved = open_inputs(args.inputs) if args.inputs is not None else None  # before the work

    robot, pre = complete_design(args, rules, limits, "rendered")
    if pre.self_collision:
        pairs = ", ".join(f"{a}-{b}" for a, b in pre.colliding_links)
        print(f"moghs: warning: the design self-collides (links {pairs})", file=sys.stderr)
    if task is not None and task.kind == "mpc":
        world = task.build_world(robot, pre)
    else:
        terrain = getattr(task.config, "terrain", None) if task is not None else None
        world = build_world(robot, args.terrain or terrain or "flat", presim=pre)
    replay = None  # checked against the design before anything is drawn
    if saved is not None:
        replay = check_inputs(saved, world.dof, (1, MAX_VIDEO_STEPS), f"saved inputs {args.inputs}")

    try:
        if still is not None:
            render_still(world, still, args.width, args.height)
            print(f"wrote {still} ({args.width}x{args.height}, {world.terrain.name} terrain, "
                  f"{backend} rendering)")
        if video is not None:
            inputs, note = _inputs(args, task, robot, pre, world, planner, replay)
            rate = 1.0 / world.model.opt.timestep
            every = max(1, round(rate / args.fps))
            states = replay_states(world, inputs, planner.interval, every)
            n = write_video(render_frames(world, states, 1, args.width, args.height), video,
                            fps=rate / every)
            seconds = (len(states) - 1) * every / rate
            print(f"wrote {n} ({len(states)} frames, {seconds:.2f} s of motion on "
                  f"{world.terrain.name}; {task.name}: {note})")
    except RenderError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"cannot write {exc.filename or 'the output'}: {exc.strerror or exc}") from None
    return 0
