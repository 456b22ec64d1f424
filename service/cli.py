"""The ``prrs`` command line.

JSON in and out is SI (m, rad). ``--mm`` and ``--deg`` change only what a person types and
the tables printed for people; ``--json`` output stays SI whatever the flags.
"""

from __future__ import annotations

import signal
import sys


def _quit(signum: int, frame: object) -> None:
    sys.exit(128 + signum)


# A Ctrl-C or SIGTERM while the imports below run (about a second) ends the process quietly;
# main() then turns both into KeyboardInterrupt, which unwinds and is caught there.
signal.signal(signal.SIGINT, _quit)
signal.signal(signal.SIGTERM, _quit)

import argparse  # noqa: E402
import json  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from control import (  # noqa: E402
    PrrsError,
    forward_kinematics,
    inverse_kinematics,
    load_robot,
    matrix_from_rpy,
)
from control.kinematics import IKResult, require_reachable  # noqa: E402


def _add_units(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mm", action="store_true", help="lengths typed and shown in millimetres")
    p.add_argument("--deg", action="store_true", help="angles typed and shown in degrees")


def _add_robot(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", metavar="FILE", help="robot description (TOML); default: hit6")


def _scale(args: argparse.Namespace) -> tuple[float, float]:
    """(metres per typed length unit, radians per typed angle unit)."""
    return (1e-3 if args.mm else 1.0), (np.pi / 180 if args.deg else 1.0)


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, indent=2))


def _ik_table(res: IKResult, length: float, angle: float) -> str:
    lu, au = ("mm" if length != 1 else "m"), ("deg" if angle != 1 else "rad")
    head = f"{'chain':>5} {'slider':>11} {'θ1':>10} " + " ".join(
        f"{'θ' + str(j):>9}" for j in range(2, 7)
    )
    lines = [
        head,
        f"{'':>5} {'[' + lu + ']':>11} {'[' + lu + ']':>10} "
        + " ".join(f"{'[' + au + ']':>9}" for _ in range(5)),
    ]
    for i in range(6):
        th = res.joints[0, i]
        lines.append(
            f"{i:>5} {res.sliders[0, i] / length:>11.4f} {th[0] / length:>10.4f} "
            + " ".join(f"{t / angle:>9.4f}" for t in th[1:])
        )
    lines.append(
        f"condition number (ω columns scaled by L = {res.scale:.4f} m): {res.condition[0]:.3f}"
    )
    for why in res.why(0):
        lines.append("not reachable: " + why)
    return "\n".join(lines)


def cmd_robot(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    if args.json:
        _print_json(robot.to_dict())
        return 0
    d = robot.to_dict()
    print(f"robot {robot.name}: {robot.description}  ({robot.source})")
    print(f"home {d['home']}, platform radius {robot.characteristic_length:.4f} m")
    for i, rail in enumerate(d["rails"]):
        print(
            f"  chain {i}: rail y={rail['y']:+.4f} z={rail['z']:+.4f} stroke {rail['stroke']}"
            f"  rod {d['rod_length'][i]} m  joint {np.round(d['platform_joints'][i], 4).tolist()}"
            f"  mode {d['assembly'][i]:+d}"
        )
    print(f"  limits {d['limits']}")
    return 0


def cmd_ik(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    length, angle = _scale(args)
    pos = np.array(args.position, dtype=float) * length
    rot = matrix_from_rpy(np.array(args.rpy, dtype=float) * angle)
    res = inverse_kinematics(robot, pos, rot)
    error = None
    try:
        require_reachable(res)
    except PrrsError as exc:
        error = {"code": exc.code, "message": exc.message}
    if args.json:
        _print_json(
            {
                "reachable": bool(res.reachable[0]),
                "sliders": res.sliders[0].tolist(),
                "joints": res.joints[0].tolist(),
                "jacobian": res.jacobian[0].tolist(),
                "condition": float(res.condition[0]),
                "status": [int(s) for s in res.full_status[0]],
                "error": error,
            }
        )
    else:
        print(_ik_table(res, length, angle))
    return 0 if error is None else 1


def cmd_fk(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    length, angle = _scale(args)
    q = np.array(args.sliders, dtype=float) * length
    fk = forward_kinematics(robot, q)
    if args.json:
        _print_json(
            {
                "position": fk.position.tolist(),
                "rpy": fk.rpy.tolist(),
                "iterations": fk.iterations,
                "residual": fk.residual,
            }
        )
    else:
        print(f"position {np.round(fk.position / length, 6).tolist()} {'mm' if args.mm else 'm'}")
        print(f"rpy      {np.round(fk.rpy / angle, 6).tolist()} {'deg' if args.deg else 'rad'}")
        print(f"{fk.iterations} Newton iterations, slider residual {fk.residual:.2e} m")
    return 0


def cmd_workspace(args: argparse.Namespace) -> int:
    from control.workspace import travel_range
    from service.plots import plot_slices

    robot = load_robot(args.robot)
    length, angle = _scale(args)
    if args.png:
        plot_slices(robot, args.png)
        print(f"wrote {args.png}")
    if args.direction:
        pos = np.array(args.position if args.position else robot.home.position) * (
            length if args.position else 1.0
        )
        rpy = np.array(args.rpy) * angle if args.rpy else np.array(robot.home.rpy)
        t = travel_range(robot, pos, matrix_from_rpy(rpy), args.direction)
        out = {"distance": t.distance, "limiting_chain": t.limiting_chain, "reason": t.reason}
        _print_json(out) if args.json else print(f"travel {t.distance:.6f} ({t.reason})")
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from pathlib import Path

    from control.errors import InvalidRequestError
    from planner.plan import plan
    from planner.request import parse_request
    from planner.trajectory import CSV_COLUMNS

    robot = load_robot(args.robot)
    try:
        body = Path(args.request).read_bytes()
    except OSError as exc:
        raise InvalidRequestError(f"request file {args.request}: {exc.strerror}") from None
    req = parse_request(body)
    traj = plan(robot, req)
    if args.csv:
        np.savetxt(args.csv, traj.csv_table(), delimiter=",", header=",".join(CSV_COLUMNS),
                   comments="", fmt="%.10g")  # fmt: skip
    summary = {"ok": True, **traj.summary()}
    if req.tag is not None:
        summary["tag"] = req.tag
    if args.json:
        _print_json(summary)
    else:
        print(
            f"{traj.kind}: {traj.duration:.3f} s, {len(traj.t)} samples, "
            f"binding limit {traj.binding_limit}" + (f", wrote {args.csv}" if args.csv else "")
        )
    return 0


def cmd_paper_cases(args: argparse.Namespace) -> int:
    from pathlib import Path

    from service.paper_cases import format_comparison, run_paper_cases

    robot = load_robot(args.robot)
    results = run_paper_cases(robot, Path(args.out))
    print(
        f"wrote case1_complete.csv, case1_paper.csv, case2_complete.csv, case2_paper.csv "
        f"and case1_forces.png, case2_forces.png to {args.out}"
    )
    print(format_comparison(results))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from service.demo import format_table, run_demo

    robot = load_robot(args.robot)
    x = np.array([*robot.home.position, *robot.home.rpy]) + [0.02, 0.10, 0.03, 0.05, -0.03, 0.08]
    res = inverse_kinematics(robot, x[:3], matrix_from_rpy(x[3:]))
    pos, rpy = np.round(x[:3] * 1e3, 3).tolist(), np.round(np.degrees(x[3:]), 3).tolist()
    print(f"robot {robot.name} ({robot.source}); complete inverse kinematics of the pose")
    print(f"  position {pos} mm, rpy {rpy}°")
    print(_ik_table(res, 1e-3, np.pi / 180))
    print()
    out = Path(args.out)
    run = run_demo(robot, out, clock=args.clock)
    results = run.results
    print()
    print(format_table(results))
    print(f"\n{run.clock} clock: {run.sim_time:.2f} s of service time in {run.wall_time:.2f} s "
          f"of wall time ({run.speed:.2f} simulated seconds per wall second)")  # fmt: skip
    rrd = out / "demo.rrd"
    if rrd.exists():
        print(f"\nrerun recording: {rrd} ({rrd.stat().st_size / 1e6:.1f} MB); open it with "
              f"`rerun {rrd}` or summarize it with `prrs inspect {rrd}`")  # fmt: skip
    ok = len(results) == 5 and all(
        r.ended == "motion_finished"
        and r.final_position_error < 1e-4
        and np.degrees(r.final_angle_error) < 0.01
        for r in results
    )
    print("demo " + ("finished: every motion reached its target" if ok else "FAILED"))
    return 0 if ok else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="prrs", description="6-PRRS parallel robot motion control")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("robot", help="show the loaded robot description")
    _add_robot(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_robot)

    p = sub.add_parser("ik", help="complete inverse kinematics of one pose")
    _add_robot(p)
    _add_units(p)
    p.add_argument("--position", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"))
    p.add_argument("--rpy", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("R", "P", "Y"))
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics of six slider positions")
    _add_robot(p)
    _add_units(p)
    p.add_argument("--sliders", nargs=6, type=float, required=True, metavar="S")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser("workspace", help="workspace slice picture and travel along a direction")
    _add_robot(p)
    _add_units(p)
    p.add_argument("--png", metavar="FILE", help="write X-Y and Y-Z slices through home")
    p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"))
    p.add_argument("--rpy", nargs=3, type=float, metavar=("R", "P", "Y"))
    p.add_argument(
        "--direction", nargs=6, type=float, metavar="D", help="[dx dy dz wx wy wz], base frame"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_workspace)

    p = sub.add_parser("plan", help="plan a motion request offline (no robot moves)")
    _add_robot(p)
    p.add_argument("request", metavar="REQUEST.json", help="a motion request body")
    p.add_argument("--csv", metavar="OUT.csv", help="write the 1 ms samples")
    p.add_argument("--json", action="store_true", help="print the summary or error as JSON")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("paper-cases", help="the paper's two cases: forces of both models")
    _add_robot(p)
    p.add_argument("--out", default="paper_cases", metavar="DIR", help="output folder")
    p.set_defaults(func=cmd_paper_cases)

    from service.inspect import cmd_inspect

    p = sub.add_parser("inspect", help="summary of a recording of `prrs serve --rerun-save`")
    p.add_argument("file", metavar="FILE.rrd")
    p.add_argument("--csv", metavar="ENTITY", help="write one series (t, values...) to stdout")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_inspect)

    from service.commands import add_commands

    add_commands(sub, _add_robot, _add_units)

    p = sub.add_parser("demo", help="the main demo: service, simulated robot, client, rerun")
    _add_robot(p)
    p.add_argument("--out", default="demo_out", metavar="DIR", help="recording and logs")
    p.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="sim (default): the drives own time, exact on any machine; wall: real "
                   "time")  # fmt: skip
    p.set_defaults(func=cmd_demo)
    return ap


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # SIGTERM unwinds like a Ctrl-C (the finally blocks close sessions, recorders and
    # children) until a command that waits for a signal installs its own handlers; neither
    # prints a traceback.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except (PrrsError, TimeoutError) as exc:
        if not isinstance(exc, PrrsError):
            exc = PrrsError(str(exc))
        if getattr(args, "json", False):
            _print_json({"ok": False, "error": exc.to_dict()})
        else:
            print(f"prrs: error [{exc.code}]: {exc.message}", file=sys.stderr)
        return 2 if exc.code == "invalid_request" else 1


if __name__ == "__main__":
    sys.exit(main())
