"""``dgmem scene list|show|walk``: look at and drive the simulated houses."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dgmem.cli.options import Parser, add_config_args, config_from
from dgmem.common.config import load_changes, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.services.actor.sim.presets import scene_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``scene`` and its subcommands."""
    scene = sub.add_parser("scene", help="simulated houses")
    scene_sub = scene.add_subparsers(dest="scene_command", required=True, parser_class=Parser)
    sl = scene_sub.add_parser("list", help="print the preset names, one a line")
    sl.add_argument("--verbose", action="store_true", help="add each preset's summary")
    sl.set_defaults(func=cmd_scene_list)
    ss = scene_sub.add_parser("show", help="write a top-down map and camera views as PNG")
    ss.add_argument("scene", metavar="PRESET|FILE", help="a preset name or a URDF/SDF/OBJ file")
    ss.add_argument("--out", required=True, metavar="DIR", help="output directory")
    ss.add_argument("--seed", type=int, default=None, help="layout seed (default: the preset's)")
    ss.add_argument("--views", type=int, default=6, help="number of camera views")
    ss.add_argument("--changes", metavar="FILE", default=None,
                    help="a TOML file of [[sim.changes]]: also draw the house after them "
                         "(map_after.png, views_after.png)")
    add_config_args(ss)
    ss.set_defaults(func=cmd_scene_show)

    st = scene_sub.add_parser("targets", help="list what a change can name: doors, walls, "
                                              "rooms, furniture, models")
    st.add_argument("scene", metavar="PRESET")
    st.add_argument("--seed", type=int, default=None, help="layout seed (default: the preset's)")
    st.add_argument("--changes", metavar="FILE", default=None,
                    help="list the targets after these [[sim.changes]]")
    add_config_args(st)
    st.set_defaults(func=cmd_scene_targets)

    sw = scene_sub.add_parser("walk", help="drive the robot through a list of actions")
    sw.add_argument("scene", metavar="PRESET|FILE")
    sw.add_argument("--actions", required=True,
                    help="comma list of move_ahead/turn_left/turn_right (or 0/1/2)")
    sw.add_argument("--seed", type=int, default=None, help="layout seed")
    sw.add_argument("--out", metavar="DIR", help="also write each frame as PNG here")
    add_config_args(sw)
    sw.set_defaults(func=cmd_scene_walk)


def cmd_scene_list(args: argparse.Namespace) -> int:
    from dgmem.services.actor.sim.presets import PRESETS
    for name, preset in PRESETS.items():
        print(f"{name}\t{preset.summary}" if args.verbose else name)
    return 0


def cmd_scene_show(args: argparse.Namespace) -> int:
    cfg = scene_config(config_from(args), args.scene, args.seed)
    if args.views < 1:
        raise InvalidInput(f"--views must be >= 1, got {args.views}")
    from dgmem.services.actor.sim.world import check_schedule, make_robot
    from dgmem.tools.scene_show import show_scene
    changes = load_changes(args.changes) if args.changes else []
    check_schedule(cfg.sim, changes)          # one line, exit 2, before anything is written
    robot = make_robot(cfg.sim)
    try:
        paths = show_scene(robot, cfg.sim, Path(args.out), n_views=args.views, changes=changes)
    finally:
        robot.close()
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


def cmd_scene_targets(args: argparse.Namespace) -> int:
    cfg = scene_config(config_from(args), args.scene, args.seed)
    if cfg.sim.scene_file:
        raise InvalidInput(f"changes name a preset house's doors, walls and furniture; "
                           f"{args.scene!r} is a scene file")
    changes = load_changes(args.changes) if args.changes else []
    from dgmem.services.actor.sim.changes import check_changes
    from dgmem.services.actor.sim.targets import list_targets
    from dgmem.services.actor.sim.world import make_robot
    robot = make_robot(with_overrides(cfg, sim={"width": 8, "height": 8}).sim)
    try:
        check_changes(robot, changes)
        for target, text in list_targets(robot.scene):
            print(f"{target}\t{text}")
    finally:
        robot.close()
    return 0


def parse_actions(text: str) -> list[int]:
    """Actions as names or indices, comma-separated (``move_ahead,turn_left,0,2``)."""
    from dgmem.common.robot import ACTION_NAMES
    out = []
    for tok in (t.strip() for t in text.split(",")):
        if tok.isdigit() and int(tok) < len(ACTION_NAMES):
            out.append(int(tok))
        elif tok in ACTION_NAMES:
            out.append(ACTION_NAMES.index(tok))
        else:
            raise InvalidInput(f"invalid action {tok!r}: expected one of {', '.join(ACTION_NAMES)} "
                               f"or 0..{len(ACTION_NAMES) - 1}")
    return out


def cmd_scene_walk(args: argparse.Namespace) -> int:
    cfg = scene_config(config_from(args), args.scene, args.seed)
    actions = parse_actions(args.actions)
    import cv2

    from dgmem.services.actor.sim.world import make_robot
    robot = make_robot(cfg.sim)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    try:
        for k, a in enumerate(actions):
            obs = robot.act(a).observation
            t = robot.true_pose
            row = {"step": k + 1, "action": robot.action_names[a], "collided": obs.collided,
                   "pose_estimate": [round(v, 4) for v in (obs.pose.x, obs.pose.y, obs.pose.yaw)],
                   "true_pose": [round(v, 4) for v in (t.x, t.y, t.yaw)]}
            if out:
                path = out / f"frame_{k + 1:05d}.png"
                cv2.imwrite(str(path), cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR))
            print(json.dumps(row))
    finally:
        robot.close()
    return 0
