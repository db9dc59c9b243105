"""``moghs design inspect|export``: derive a rule sequence and look at the robot."""

from __future__ import annotations

from .common import UserError, add_grammar_option, add_rules_option, load_grammar_arg, print_json

# The library's defaults (moghs.grammar.MAX_RULES, MAX_NODES), written out so that
# building the parser does not import the grammar package; a test keeps them equal.
HELP_MAX_RULES = 1000
HELP_MAX_NODES = 5000


def add_size_options(p) -> None:
    """--max-rules and --max-nodes, for every command that derives a design from --rules."""
    p.add_argument("--max-rules", type=int, default=None, metavar="N",
                   help=f"refuse rule sequences longer than N (default {HELP_MAX_RULES})")
    p.add_argument("--max-nodes", type=int, default=None, metavar="N",
                   help=f"refuse designs with more than N graph nodes or edges "
                        f"(default {HELP_MAX_NODES})")


def size_limits(args) -> dict[str, int]:
    """The design-size limits of a command's arguments, as keyword arguments of derive()."""
    from moghs.grammar import MAX_NODES, MAX_RULES
    limits = {}
    for flag, name, default in (("--max-rules", "max_rules", MAX_RULES),
                                ("--max-nodes", "max_nodes", MAX_NODES)):
        value = getattr(args, name)
        if value is None:
            value = default
        elif value < 1:
            raise UserError(f"{flag} must be a whole number of at least 1, got {value}")
        limits[name] = value
    return limits


def limited_rules(args) -> tuple[list[int], dict[str, int]]:
    """--rules parsed under --max-rules, and the limits to derive it with."""
    from moghs.grammar import parse_rule_sequence
    limits = size_limits(args)
    return parse_rule_sequence(args.rules, max_rules=limits["max_rules"]), limits


def complete_design(args, rules: list[int], limits: dict[str, int], verb: str):
    """(robot, presimulation) of the design --rules gives: commands that build a robot from
    it refuse an incomplete design in one line, naming the rules still applicable."""
    from moghs.robot import build_normalized_robot, presimulate
    grammar = load_grammar_arg(args)
    g = grammar.derive(rules, **limits)
    if not g.is_terminal:
        raise UserError(f"the design is not complete: rules still applicable: "
                        f"{grammar.applicable(g)}; only complete designs can be {verb}")
    robot = build_normalized_robot(g)
    return robot, presimulate(robot)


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
    add_size_options(ins)
    add_grammar_option(ins)
    ins.add_argument("--json", action="store_true", help="print JSON")
    ins.set_defaults(func=run_inspect)

    exp = dsub.add_parser(
        "export", help="write the design's MuJoCo model (MJCF)",
        description="Write a complete design as an MJCF file at its spawn pose on a floor. "
                    "By default the file is z-up so that `python -m mujoco.viewer --mjcf FILE` "
                    "shows it upright; --y-up keeps RoboGrammar's frame as used in simulation.")
    add_rules_option(exp)
    add_size_options(exp)
    add_grammar_option(exp)
    exp.add_argument("-o", "--output", required=True, metavar="FILE", help="the .xml file to write")
    exp.add_argument("--y-up", action="store_true", help="keep RoboGrammar's +y-up world frame")
    exp.set_defaults(func=run_export)


def run_inspect(args) -> int:
    from moghs.robot.inspect import inspect_design
    rules, limits = limited_rules(args)
    grammar = load_grammar_arg(args)
    info = inspect_design(grammar, rules, **limits)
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
    from moghs.robot import export_mjcf
    rules, limits = limited_rules(args)
    robot, pre = complete_design(args, rules, limits, "exported")
    try:
        path = export_mjcf(robot, args.output, spawn=pre.spawn, z_up=not args.y_up)
    except OSError as exc:
        raise UserError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    note = " (warning: the design self-collides)" if pre.self_collision else ""
    print(f"wrote {path}: {len(robot.links)} links, {robot.dof} DOF{note}")
    return 0
