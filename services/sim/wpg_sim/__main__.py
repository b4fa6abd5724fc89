"""``python -m wpg_sim play|render|guard|serve``: the simulated robot from the command line.

    python -m wpg_sim play DIR_OR_JOINTS_CSV [--trajectory trajectory.csv]
                           [--scenario S.toml] [--robot R.toml] [--sim sim.toml] [--out sim.csv]
    python -m wpg_sim render DIR_OR_JOINTS_CSV --out walk.gif [--width W --height H --fps F
                           --start S --end E --colors N --no-dither --mp4 walk.mp4]
                           [--scenario ...] [--robot ...]
    python -m wpg_sim guard DIR_OR_JOINTS_CSV [--scenario S.toml] [--robot R.toml]
    python -m wpg_sim serve [--scenario S.toml] [--robot R.toml] [--sim sim.toml]
                           [--ticks issue|follow] [--realtime] [--record DIR]
                           [--connect ENDPOINT] [--mode client] [--user NAME] [--zenoh-config FILE]

``DIR`` is the ``--out`` directory of ``wpg sim --ik``: its ``joints.csv`` is played and its
``trajectory.csv``, when present, is the reference. ``--robot`` with ``--scenario`` replaces the
scenario's robot (as ``wpg sim --scenario S --robot R``). Exit status: 0 upright at the end, 1 fell,
2 usage or configuration error. ``guard`` puts every target of ``joints.csv`` through the
simulator's guard (:mod:`wpg_sim.guard`) and prints how close the walk comes to each bound; exit
status 0 if every target is admitted, 1 if one is refused (it names the first), 2 as above.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hybrid_wpg.auth import service_user

EXIT_UPRIGHT, EXIT_FELL, EXIT_USAGE = 0, 1, 2
DEFAULT_ROBOT = Path("config/robots/humanoid28.toml")


class UsageError(Exception):
    pass


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m wpg_sim",
                                description="MuJoCo playback of the generator's joints.csv")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("joints", type=Path,
                        help="joints.csv of `wpg sim --ik`, or the directory holding it")
        sp.add_argument("--trajectory", type=Path,
                        help="reference trajectory.csv (default: the one beside joints.csv)")
        sp.add_argument("--scenario", type=Path,
                        help="scenario file: robot config, sim file and disturbances")
        sp.add_argument("--robot", type=Path,
                        help=f"robot config (default: the scenario's, else {DEFAULT_ROBOT})")
        sp.add_argument("--sim", type=Path,
                        help="sim file (default: the scenario's, else sim.toml in the parent "
                             "of the robot config's directory)")

    play = sub.add_parser("play", help="play joints.csv open loop, write sim.csv, print a "
                                       "verdict (exit 0 upright, 1 fell, 2 usage error)")
    common(play)
    play.add_argument("--out", type=Path,
                      help="sim.csv to write (default: sim.csv beside joints.csv)")
    play.add_argument("--after-fall", type=float, default=0.0, metavar="S",
                      help="keep simulating this long after a fall [s] (default 0)")

    render = sub.add_parser("render", help="render the physics playback as an animated GIF")
    common(render)
    render.add_argument("--out", type=Path, required=True, help="GIF file to write")
    render.add_argument("--mp4", type=Path, help="also write an MP4 (needs imageio-ffmpeg)")
    render.add_argument("--width", type=int, default=480, help="frame width [px] (default 480)")
    render.add_argument("--height", type=int, default=360,
                        help="frame height [px] (default 360)")
    render.add_argument("--fps", type=float, default=25.0,
                        help="frames per second, rounded to whole ticks (default 25)")
    render.add_argument("--start", type=float, help="first rendered generator time [s]")
    render.add_argument("--end", type=float, help="last rendered generator time [s]")
    render.add_argument("--after-fall", type=float, default=1.0, metavar="S",
                        help="keep rendering this long after a fall [s] (default 1)")
    render.add_argument("--colors", type=int, default=255,
                        help="GIF palette size, 2-256 (default 255)")
    render.add_argument("--no-dither", action="store_true",
                        help="no dithering: a smaller GIF, some banding")
    guard = sub.add_parser("guard", help="check every target of joints.csv against the "
                                         "simulator's guard, print the margins (exit 0 all "
                                         "admitted, 1 one refused, 2 usage error)")
    common(guard)

    serve = sub.add_parser("serve", help="the simulated robot as a pipeline service over Zenoh "
                                         "(wpg_sim.service)")
    serve.add_argument("--scenario", type=Path,
                       help="scenario file: robot config, sim file and disturbances")
    serve.add_argument("--robot", type=Path,
                       help=f"robot config (default: the scenario's, else {DEFAULT_ROBOT})")
    serve.add_argument("--sim", type=Path, help="sim file (default: as for play)")
    # The launcher passes every service the whole stack; the simulator needs only the robot.
    serve.add_argument("--gait", type=Path, help=argparse.SUPPRESS)
    serve.add_argument("--lateral", type=Path, help=argparse.SUPPRESS)
    serve.add_argument("--ticks", choices=("issue", "follow"), default="issue",
                       help="issue the pipeline's ticks (the footstep service on --clock "
                            "external), or follow another driver's (default issue)")
    serve.add_argument("--realtime", action="store_true",
                       help="with --ticks issue: no faster than the wall clock")
    serve.add_argument("--record", type=Path, metavar="DIR",
                       help="write the measured state as DIR/sim.csv")
    serve.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="Zenoh endpoint to connect to (repeatable; default the router "
                            "tcp/127.0.0.1:7447)")
    serve.add_argument("--mode", choices=("client",),
                       help="Zenoh session mode: client, the only one (through the router)")
    serve.add_argument("--user", default=service_user("sim"),
                       help="user to authenticate as, its password from the credentials file "
                            "`wpg up` writes (default %(default)s)")
    serve.add_argument("--zenoh-config", type=Path, metavar="FILE",
                       help="Zenoh configuration file (JSON5)")
    return p


def _config(args: argparse.Namespace):
    """The SimConfig of --scenario, or of --robot and --sim."""
    from . import config

    if args.scenario is not None:
        return config.load_scenario(args.scenario, args.robot, args.sim)
    robot = args.robot if args.robot is not None else DEFAULT_ROBOT
    if args.robot is None and not robot.exists():
        raise UsageError(f"{DEFAULT_ROBOT} not found here: run from the repository root "
                         "or give --robot or --scenario")
    return config.load(robot, args.sim)


def _serve(args: argparse.Namespace) -> int:
    from . import service
    from .physics import Simulator

    cfg = _config(args)
    sim = Simulator(cfg)
    return service.serve(sim, cfg.robot.name, args.connect, args.mode, args.zenoh_config,
                         issue=args.ticks == "issue", realtime=args.realtime,
                         record=args.record, user=args.user)


def _inputs(args: argparse.Namespace):
    """Config, simulator-independent inputs: (SimConfig, joints path, trajectory path)."""
    cfg = _config(args)
    joints = args.joints / "joints.csv" if args.joints.is_dir() else args.joints
    trajectory = args.trajectory
    if trajectory is None and (joints.parent / "trajectory.csv").exists():
        trajectory = joints.parent / "trajectory.csv"
    return cfg, joints, trajectory


def _play(args: argparse.Namespace) -> int:
    from . import playback
    from .physics import Simulator

    cfg, joints_path, trajectory = _inputs(args)
    sim = Simulator(cfg)
    joints = playback.read_joints(joints_path, sim.joint_names)
    ref = playback.read_trajectory(trajectory) if trajectory is not None else None
    out = args.out if args.out is not None else joints_path.parent / "sim.csv"
    pushes = f", {len(cfg.disturbances)} disturbance(s)" if cfg.disturbances else ""
    print(f"{joints_path}: {len(joints.tick)} ticks of {joints.period:g} s on {cfg.robot.name} "
          f"({cfg.sim.path}{pushes})" + (f", reference {trajectory}" if ref else ""))
    for line in sim.notices():
        print(f"  note: {line}")
    verdict = playback.play(sim, joints, ref, out=out, after_fall_s=args.after_fall)
    for line in verdict.lines():
        print(line)
    print(f"  wrote {out}")
    return EXIT_FELL if verdict.fallen else EXIT_UPRIGHT


def _guard(args: argparse.Namespace) -> int:
    import numpy as np

    from . import guard, playback

    cfg, joints_path, _ = _inputs(args)
    robot = cfg.robot
    joints = playback.read_joints(joints_path, robot.joints)
    servoed = np.array([i for i, n in enumerate(robot.joints) if n in robot.servos], dtype=int)
    g = guard.JointGuard(robot.joints, robot.limits, servoed, joints.period)
    print(f"{joints_path}: {len(joints.tick)} ticks of {joints.period:g} s on {robot.name}")
    for tick, q in zip(joints.tick, joints.q):
        why = g.check(int(tick), q)
        if why is not None:
            print(f"  tick {int(tick)} refused: {why}")
            return EXIT_FELL
        g.take(int(tick), q)
    m = guard.margins(g, joints.tick, joints.q)
    (pos, pj, pt), (vel, vj, vt), (acc, aj, at) = m["position"], m["velocity"], m["acceleration"]
    print(f"  every target admitted; smallest position margin {pos:.4g} rad ({pj}, tick {pt}), "
          f"largest velocity {vel:.3f} x its limit ({vj}, tick {vt}; the bound "
          f"{guard.VELOCITY_FACTOR:g} x), largest acceleration {acc:.4g} rad/s² ({aj}, tick "
          f"{at}; the bound {guard.ACCELERATION_MAX_RADPS2:g})")
    return EXIT_UPRIGHT


def _render(args: argparse.Namespace) -> int:
    from . import render

    render.ensure_gl()  # before mujoco is imported: MUJOCO_GL is read at import
    from . import playback
    from .physics import Simulator

    cfg, joints_path, trajectory = _inputs(args)
    if not (16 <= args.width <= 4096 and 16 <= args.height <= 4096):
        raise UsageError("--width and --height must be within 16..4096 px")
    if not args.fps > 0:
        raise UsageError("--fps must be positive")
    if not 2 <= args.colors <= 256:
        raise UsageError("--colors must be within 2..256")
    sim = Simulator(cfg)
    joints = playback.read_joints(joints_path, sim.joint_names)
    ref = playback.read_trajectory(trajectory) if trajectory is not None else None
    verdict, frames, fps = render.render(
        sim, joints, args.out, width=args.width, height=args.height, fps=args.fps,
        start_s=args.start, end_s=args.end, after_fall_s=args.after_fall, reference=ref,
        mp4=args.mp4, colors=args.colors, dither=not args.no_dither)
    print(f"{joints_path}: rendered {frames} frames of {args.width}x{args.height} at "
          f"{fps:g} fps to {args.out}" + (f" and {args.mp4}" if args.mp4 else ""))
    for line in verdict.lines():
        print(line)
    return EXIT_FELL if verdict.fallen else EXIT_UPRIGHT


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .config import ConfigError
    from .playback import PlaybackError
    from .render import GLUnavailable

    try:
        run = {"play": _play, "render": _render, "guard": _guard, "serve": _serve}[args.command]
        return run(args)
    except (ConfigError, PlaybackError, UsageError, GLUnavailable) as e:
        print(f"wpg_sim: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:
        print(f"wpg_sim: error: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
