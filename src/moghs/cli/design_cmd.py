"""``moghs design inspect|export``: derive a rule sequence and look at the robot."""

from __future__ import annotations

from .common import (UserError, add_grammar_option, add_rules_option, load_grammar_arg,
                     print_json, rules_arg)


def register(sub) -> None:
    p = sub.add_parser("design", help="derive a design from a rule sequence")
    dsub = p.add_subparsers(dest="design_command", metavar="ACTION")
    dsub.required = True
    ins = dsub.add_parser(
        "inspect", help="describe the design a rule sequence gives",
        description="Apply the rules at their first applicable match and describe the result: "
                    "the rules applicable after every prefix, graph size, and for a complete "
                    "design its links, joints, spawn position and self-collision. Poses are in "
                    "RoboGrammar's frame (+y up, +x forward).")
    add_rules_option(ins)
    add_grammar_option(ins)
    ins.add_argument("--json", action="store_true", help="print JSON")
    ins.set_defaults(func=run_inspect)

    exp = dsub.add_parser(
        "export", help="write the design's MuJoCo model (MJCF)",
        description="Write a complete design as an MJCF file at its spawn pose on a floor. "
                    "By default the file is z-up so that `python -m mujoco.viewer --mjcf FILE` "
                    "shows it upright; --y-up keeps RoboGrammar's frame as used in simulation.")
    add_rules_option(exp)
    add_grammar_option(exp)
    exp.add_argument("-o", "--output", required=True, metavar="FILE", help="the .xml file to write")
    exp.add_argument("--y-up", action="store_true", help="keep RoboGrammar's +y-up world frame")
    exp.set_defaults(func=run_export)


def run_inspect(args) -> int:
    from moghs.robot.inspect import inspect_design
    grammar = load_grammar_arg(args)
    info = inspect_design(grammar, rules_arg(args))
    if args.json:
        print_json(info)
        return 0
    print(f"grammar    {info['grammar']}")
    print(f"rules      {', '.join(map(str, info['rules']))}")
    print(f"graph      {info['node_count']} nodes, {info['edge_count']} edges, "
          f"{'complete' if info['terminal'] else 'partial'}")
    if not info["terminal"]:
        print(f"applicable {info['applicable'][-1]}")
        return 0
    print(f"robot      {info['link_count']} links, {info['dof']} hinge DOF, "
          f"self-collision: {'yes' if info['self_collision'] else 'no'}")
    print(f"spawn      ({', '.join(f'{v:.6f}' for v in info['spawn'])})")
    print(f"{'link':>4} {'parent':>6} {'joint':<6} {'shape':<8} {'length':>6} {'radius':>6} "
          f"{'density':>7} {'axis':<16} world_pos")
    for i, link in enumerate(info["links"]):
        axis = "(" + ",".join(f"{v:g}" for v in link["joint_axis"]) + ")"
        pos = "(" + ", ".join(f"{v:.4f}" for v in link["world_pos"]) + ")"
        print(f"{i:>4} {link['parent']:>6} {link['joint_type']:<6} {link['shape']:<8} "
              f"{link['length']:>6.3f} {link['radius']:>6.3f} {link['density']:>7.3f} "
              f"{axis:<16} {pos}")
    return 0


def run_export(args) -> int:
    from moghs.robot import build_normalized_robot, export_mjcf, presimulate
    grammar = load_grammar_arg(args)
    rules = rules_arg(args)
    g = grammar.derive(rules)
    if not g.is_terminal:
        raise UserError(f"the design is not complete: rules still applicable: "
                        f"{grammar.applicable(g)}; only complete designs can be exported")
    robot = build_normalized_robot(g)
    pre = presimulate(robot)
    try:
        path = export_mjcf(robot, args.output, spawn=pre.spawn, z_up=not args.y_up)
    except OSError as exc:
        raise UserError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    note = " (warning: the design self-collides)" if pre.self_collision else ""
    print(f"wrote {path}: {len(robot.links)} links, {robot.dof} DOF{note}")
    return 0
