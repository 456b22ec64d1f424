"""The offline commands of ``prrs``: the robot model and the planner, no service needed
(robot, ik, fk, workspace, plan, paper-cases, inspect)."""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from control import (
    PrrsError,
    forward_kinematics,
    inverse_kinematics,
    load_robot,
    matrix_from_rpy,
)
from control.kinematics import IKResult, require_reachable
from service.cli.arguments import add_robot, add_units, print_json, units


def ik_table(res: IKResult, length: float, angle: float) -> str:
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
        print_json(robot.to_dict())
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
    length, angle = units(args)
    pos = np.array(args.position, dtype=float) * length
    rot = matrix_from_rpy(np.array(args.rpy, dtype=float) * angle)
    res = inverse_kinematics(robot, pos, rot)
    error = None
    try:
        require_reachable(res)
    except PrrsError as exc:
        error = {"code": exc.code, "message": exc.message}
    if args.json:
        print_json(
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
        print(ik_table(res, length, angle))
    return 0 if error is None else 1


def cmd_fk(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    length, angle = units(args)
    q = np.array(args.sliders, dtype=float) * length
    fk = forward_kinematics(robot, q)
    if args.json:
        print_json(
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
    from service.diagnostics.plots import plot_slices

    robot = load_robot(args.robot)
    length, angle = units(args)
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
        print_json(out) if args.json else print(f"travel {t.distance:.6f} ({t.reason})")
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
        print_json(summary)
    else:
        print(
            f"{traj.kind}: {traj.duration:.3f} s, {len(traj.t)} samples, "
            f"binding limit {traj.binding_limit}" + (f", wrote {args.csv}" if args.csv else "")
        )
    return 0


def cmd_paper_cases(args: argparse.Namespace) -> int:
    from pathlib import Path

    from service.diagnostics.paper_cases import format_comparison, run_paper_cases

    robot = load_robot(args.robot)
    results = run_paper_cases(robot, Path(args.out))
    print(
        f"wrote case1_complete.csv, case1_paper.csv, case2_complete.csv, case2_paper.csv "
        f"and case1_forces.png, case2_forces.png to {args.out}"
    )
    print(format_comparison(results))
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    # Imported when run: pyarrow and rerun take 0.4 s, which every other command (and every
    # process of a stack) would pay for while it builds its parser.
    from service.diagnostics.inspect import cmd_inspect as inspect

    return inspect(args)


def _robot_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_robot)


def _ik_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    add_units(p)
    p.add_argument("--position", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"))
    p.add_argument("--rpy", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("R", "P", "Y"))
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ik)


def _fk_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    add_units(p)
    p.add_argument("--sliders", nargs=6, type=float, required=True, metavar="S")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fk)


def _workspace_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    add_units(p)
    p.add_argument("--png", metavar="FILE", help="write X-Y and Y-Z slices through home")
    p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"))
    p.add_argument("--rpy", nargs=3, type=float, metavar=("R", "P", "Y"))
    p.add_argument(
        "--direction", nargs=6, type=float, metavar="D", help="[dx dy dz wx wy wz], base frame"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_workspace)


def _plan_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    p.add_argument("request", metavar="REQUEST.json", help="a motion request body")
    p.add_argument("--csv", metavar="OUT.csv", help="write the 1 ms samples")
    p.add_argument("--json", action="store_true", help="print the summary or error as JSON")
    p.set_defaults(func=cmd_plan)


def _paper_cases_args(p: argparse.ArgumentParser) -> None:
    add_robot(p)
    p.add_argument("--out", default="paper_cases", metavar="DIR", help="output folder")
    p.set_defaults(func=cmd_paper_cases)


def _inspect_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.rrd")
    p.add_argument("--csv", metavar="ENTITY", help="write one series (t, values...) to stdout")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_inspect)


#: The offline commands' arguments by command (their help: :data:`service.cli.COMMANDS`).
ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], object]] = {
    "robot": _robot_args,
    "ik": _ik_args,
    "fk": _fk_args,
    "workspace": _workspace_args,
    "plan": _plan_args,
    "paper-cases": _paper_cases_args,
    "inspect": _inspect_args,
}
