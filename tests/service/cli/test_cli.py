"""The command line: JSON contracts of robot, ik and fk, unit flags, and error exits."""

from __future__ import annotations

import json

import numpy as np
import pytest

from control import inverse_kinematics_rpy, load_robot
from service.cli import main

ROBOT = load_robot()


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict]:
    code = main(list(argv))
    return code, json.loads(capsys.readouterr().out)


def test_robot_json_has_the_contract_fields(capsys: pytest.CaptureFixture[str]) -> None:
    """`prrs robot --json` prints rails, rods, joints, home, masses and limits in SI."""
    code, d = _run(capsys, "robot", "--json")
    assert code == 0
    for key in (
        "rails",
        "rod_length",
        "platform_joints",
        "home",
        "platform",
        "rods",
        "sliders",
        "limits",
    ):
        assert key in d
    assert d["rod_length"] == [0.32] * 6


def test_ik_json_matches_the_library(capsys: pytest.CaptureFixture[str]) -> None:
    """`prrs ik` returns the library's sliders, joints, Jacobian and condition for the pose."""
    x = [0.01, 0.05, -0.12, 0.02, -0.01, 0.03]
    code, d = _run(
        capsys, "ik", "--position", *map(str, x[:3]), "--rpy", *map(str, x[3:]), "--json"
    )
    ref = inverse_kinematics_rpy(ROBOT, [x])
    assert code == 0 and d["reachable"] is True and d["error"] is None
    np.testing.assert_allclose(d["sliders"], ref.sliders[0], atol=1e-15)
    np.testing.assert_allclose(d["joints"], ref.joints[0], atol=1e-15)
    np.testing.assert_allclose(d["jacobian"], ref.jacobian[0], atol=1e-15)
    assert d["condition"] == pytest.approx(float(ref.condition[0]))


def test_mm_and_deg_flags_convert_input_only(capsys: pytest.CaptureFixture[str]) -> None:
    """The same pose typed in mm/deg gives the same SI JSON as typed in m/rad."""
    _, si = _run(
        capsys, "ik", "--position", "0.01", "0.05", "-0.12", "--rpy", "0.02", "0", "0", "--json"
    )
    _, hu = _run(
        capsys, "ik", "--mm", "--deg", "--position", "10", "50", "-120",
        "--rpy", str(np.degrees(0.02)), "0", "0", "--json",
    )  # fmt: skip
    np.testing.assert_allclose(hu["sliders"], si["sliders"], atol=1e-12)


def test_unreachable_pose_reports_error_and_exits_nonzero(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A pose above the rails is not reachable: reachable false, code 'unreachable', exit 1."""
    code, d = _run(capsys, "ik", "--position", "0", "0", "0.3", "--json")
    assert code == 1
    assert d["reachable"] is False
    assert d["error"]["code"] == "unreachable"
    assert "chain" in d["error"]["message"]


def test_fk_json_inverts_ik(capsys: pytest.CaptureFixture[str]) -> None:
    """`prrs fk` on IK sliders gives back the pose and the iteration count."""
    x = [0.02, -0.1, -0.1, 0.0, 0.03, -0.02]
    q = inverse_kinematics_rpy(ROBOT, [x]).sliders[0]
    code, d = _run(capsys, "fk", "--sliders", *map(str, q), "--json")
    assert code == 0
    np.testing.assert_allclose(d["position"], x[:3], atol=1e-9)
    np.testing.assert_allclose(d["rpy"], x[3:], atol=1e-9)
    assert isinstance(d["iterations"], int)


def test_fk_that_cannot_converge_is_a_json_error(capsys: pytest.CaptureFixture[str]) -> None:
    """Slider values no pose can produce give {ok: false, error: {code, message}} and exit 1."""
    q = ROBOT.home_sliders + np.array([0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    code, d = _run(capsys, "fk", "--sliders", *map(str, q), "--json")
    assert code == 1
    assert d["ok"] is False and d["error"]["code"] == "unreachable"


def test_demo_runs_every_motion_to_its_target_and_records(
    tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`prrs demo` (the README's first command): the joint table, five motions that each
    finish at their target, the summary table, a rerun recording; exit 0."""
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "θ6" in out and "paper case 1" in out and "6-D path" in out
    assert "every motion reached its target" in out
    assert (tmp_path / "demo.rrd").stat().st_size > 100_000


def test_paper_cases_writes_the_promised_csvs(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """`prrs paper-cases --out DIR` writes four CSVs with the contract columns at 1 ms and
    two plots; the complete-model CSV holds the complete model's forces."""
    from control.dynamics import complete_inverse_dynamics
    from control.kinematics import inverse_kinematics
    from control.paper_cases import paper_case

    assert main(["paper-cases", "--out", str(tmp_path)]) == 0
    header = "t,x,y,z,roll,pitch,yaw,q1,q2,q3,q4,q5,q6,tau1,tau2,tau3,tau4,tau5,tau6"
    for name in ("case1_complete", "case1_paper", "case2_complete", "case2_paper"):
        lines = (tmp_path / f"{name}.csv").read_text().splitlines()
        assert lines[0] == header
    data = np.loadtxt(tmp_path / "case2_complete.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(data[:, 0]), 1e-3, atol=1e-9)
    assert data[-1, 0] == pytest.approx(1.414, abs=1e-3)
    m = paper_case(ROBOT, 2)
    ik = inverse_kinematics(ROBOT, m.position, m.rotation)
    tau = complete_inverse_dynamics(ROBOT, ik, m.twist, m.accel)
    np.testing.assert_allclose(data[:, 13:], tau, rtol=1e-8, atol=1e-8)
    assert (tmp_path / "case1_forces.png").stat().st_size > 10_000


def test_a_reader_that_stops_early_ends_the_command_quietly() -> None:
    """``prrs ik --json ... | head``: the reader closes the pipe before the command prints;
    no BrokenPipeError traceback, and the exit status a shell gives a tool SIGPIPE stopped."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "ik", "--json", "--position", "0", "0.02", "-0.1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the command writes (its imports take ~1 s)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def _modules_after(code: str) -> set[str]:
    """The modules a fresh interpreter has imported once it ran ``code``."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys; print(' '.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return set(out.split())


def test_prrs_run_parses_and_reads_its_script_before_it_imports_numpy_or_zenoh() -> None:
    """What ``prrs run`` does before it starts its children (its parser, the stack's
    modules, the script check) imports neither numpy, zenoh, pydantic nor another command's
    module: the children boot while the launcher imports those."""
    loaded = _modules_after(
        "from service.cli import build_parser\n"
        "build_parser('run').parse_args(['run', 'one.json'])\n"
        "import service.stack.runner, service.stack.script\n"
        "from service.stack.script import parse_script\n"
        "parse_script({'steps': [{'stop': {}}]})"
    )
    heavy = {"numpy", "zenoh", "pydantic", "service.cli.offline", "service.cli.requests"}
    assert not heavy & loaded, heavy & loaded


@pytest.mark.parametrize("command", ["serve", "sim"])
def test_a_stack_process_imports_no_other_command(command: str) -> None:
    """``prrs serve`` and ``prrs sim`` (a stack's children) build only their own parser."""
    loaded = _modules_after(
        f"from service.cli import build_parser\nbuild_parser({command!r}).parse_args([{command!r}])"
    )
    assert not {"service.cli.offline", "service.cli.requests", "rerun", "pyarrow"} & loaded


def test_control_imports_what_is_used_when_it_is_used() -> None:
    """``from control.errors import PrrsError`` needs no numpy; every name ``control``
    exports is there when asked for."""
    assert "numpy" not in _modules_after("from control.errors import PrrsError")
    import control

    for name in control.__all__:
        assert getattr(control, name) is not None
    with pytest.raises(AttributeError):
        control.no_such_name  # noqa: B018


@pytest.mark.parametrize("command", ["run", "serve", "sim", "ik", "status", "move", "inspect"])
def test_a_command_parses_alone_as_among_all(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A command's parser built alone (what ``prrs COMMAND`` does) is the one in the parser
    of every command: the same help."""
    from service.cli import build_parser

    helps = []
    for parser in (build_parser(), build_parser(command)):
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--help"])
        helps.append(capsys.readouterr().out)
    assert helps[0] == helps[1] and "usage: prrs " + command in helps[0]
