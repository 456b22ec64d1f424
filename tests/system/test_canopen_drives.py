"""The service through the CiA 402 master over CANopen and six simulated CiA 402 drives
(``prrs canopen --simulate``), in real processes on the simulated clock: a move, a drive
fault mid-move and its reset, a node dying, lost TPDOs, the brake after a fault stop,
Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from control import load_robot
from service.stack.launch import free_port
from service.testing import SimRobot, sim_robot

ROBOT = load_robot()
HOME = list(ROBOT.home.position)
OUT = [HOME[0], HOME[1] + 0.1, HOME[2]]


def inject(robot: SimRobot, **body: Any) -> None:
    """A fault for the simulated drives, at a simulated time (``{ns}/sim/run/inject``)."""
    key = robot.keys["sim_run"] + "/inject"
    for reply in robot.session.get(key, payload=json.dumps(body).encode(), timeout=10.0):
        assert reply.ok is not None and json.loads(reply.ok.payload.to_bytes())["ok"]


def test_a_move_through_the_bus_arrives(tmp_path: Path) -> None:
    with sim_robot(tmp_path, drives="canopen") as robot:
        move = robot.client.move(OUT)
        end = robot.wait(move["motion_id"])
        assert end["event"] == "motion_finished"
        assert end["detail"]["position_error"] < 1e-5
        robot.advance(0.2)
        p, _R = robot.true_pose()
        assert abs(p[1] - OUT[1]) < 1e-4
        fb = robot.feedback()
        assert np.allclose(np.diff(fb["t"]), 0.004)  # one sample per SYNC
        report = robot.drives()
        assert report["period"] == 0.004 and not report["braked"]
        last = robot.stack.latest("feedback")
        assert last is not None
        assert (last["lost_frames"], last["late_syncs"], last["heartbeat_lost"]) == (0, 0, 0)


def test_a_drive_fault_mid_move_stops_the_robot_and_reset_re_enables_all_six(
    tmp_path: Path,
) -> None:
    with sim_robot(tmp_path, drives="canopen") as robot:
        move = robot.client.move(OUT)
        seq = robot.last_seq
        inject(robot, at=move["starts_at"] + 0.2, kind="fault", node=3, code=0x7121)
        fault = robot.wait_event("fault", since_seq=seq)
        detail = fault["detail"]
        assert detail["code"] == "drive_fault"
        df = detail["drive_fault"]
        assert (df["slider"], df["node"], df["error_code"], df["emcy"]) == (2, 3, 0x7121, True)
        assert "slider 2" in detail["message"] and "node 3" in detail["message"]
        assert "0x7121" in detail["message"]
        stopped = robot.wait_event("stopped", since_seq=seq)
        assert stopped["detail"]["brake"] is True
        robot.advance(0.2)
        drives = robot.drives()
        assert drives["braked"]  # the service's brake after its fault stop
        # disable operation on the five (0x605C), the faulted one still in fault
        states = drives["drive_states"]
        assert states[2] == "fault" and states[:2] + states[3:] == ["switched_on"] * 5
        fb = robot.feedback()
        assert np.abs(fb["qd"][-20:]).max() < 1e-3  # the robot stands still
        assert robot.client.reset()["cleared"]["code"] == "drive_fault"
        robot.advance(0.1)
        report = robot.drives()
        assert not report["braked"]  # fault reset, all six enabled again
        assert report["drive_states"] == ["operation_enabled"] * 6
        home = robot.client.move(HOME)
        end = robot.wait(home["motion_id"])
        assert end["event"] == "motion_finished" and end["detail"]["position_error"] < 1e-5


def fault_and_reset(robot: SimRobot) -> str:
    """A drive fault mid-move, its stop and brake, reset, a move home: the hash."""
    move = robot.client.move(OUT)
    seq = robot.last_seq
    inject(robot, at=move["starts_at"] + 0.2, kind="fault", node=3, code=0x7121)
    robot.wait_event("stopped", since_seq=seq)
    robot.advance(0.2)
    robot.client.reset()
    robot.advance(0.1)
    home = robot.client.move(HOME)
    assert robot.wait(home["motion_id"])["event"] == "motion_finished"
    robot.advance(0.2)
    return str(robot.drives()["feedback_sha256"])


def test_a_fault_and_its_reset_give_the_same_numbers_every_run(tmp_path: Path) -> None:
    hashes = []
    for i in range(2):
        with sim_robot(tmp_path / str(i), drives="canopen") as robot:
            hashes.append(fault_and_reset(robot))
    assert hashes[0] == hashes[1]


def test_a_node_dying_mid_move_is_a_fault_and_its_heartbeat_is_missed(tmp_path: Path) -> None:
    with sim_robot(tmp_path, drives="canopen") as robot:
        move = robot.client.move(OUT)
        seq = robot.last_seq
        inject(robot, at=move["starts_at"] + 0.1, kind="die", node=5)
        fault = robot.wait_event("fault", since_seq=seq)
        df = fault["detail"]["drive_fault"]
        assert (df["kind"], df["slider"], df["node"]) == ("tpdo_lost", 4, 5)
        robot.wait_event("stopped", since_seq=seq)
        robot.advance(0.5)
        last = robot.stack.latest("feedback")
        assert last is not None and last["heartbeat_lost"] == 1 and last["lost_frames"] > 3


def test_lost_tpdos_are_counted_and_a_few_are_no_fault(tmp_path: Path) -> None:
    with sim_robot(tmp_path, drives="canopen") as robot:
        move = robot.client.move(OUT)
        inject(robot, at=move["starts_at"] + 0.1, kind="lose_tpdos", node=2, code=2)
        end = robot.wait(move["motion_id"])
        assert end["event"] == "motion_finished"
        last = robot.stack.latest("feedback")
        assert last is not None and last["lost_frames"] == 2
        assert robot.client.status()["fault"] is None


def test_ctrl_c_disables_the_drives_and_sets_them_pre_operational(tmp_path: Path) -> None:
    dump = tmp_path / "frames.log"
    argv = [sys.executable, "-m", "service.cli", "canopen", "--simulate", "--clock", "sim"]
    argv += ["--robot-id", f"ctrlc{os.getpid()}", "--candump", str(dump)]
    argv += ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            if "running" in line or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    frames = [f for f in dump.read_text().split() if "#" in f and not f.startswith("77F#")]
    # the end: each drive's RPDO with controlword 0 (disable voltage), the SYNC that
    # latches it, and NMT pre-operational to all, the last frame on the bus
    assert frames[-1] == "000#8000"
    last_sync = max(i for i, f in enumerate(frames) if f == "080#")
    before = frames[last_sync - 6 : last_sync]
    assert [f.split("#")[0] for f in before] == ["201", "202", "203", "204", "205", "206"]
    assert all(f.split("#")[1].startswith("0000") for f in before)


def test_check_through_the_command_line_reads_and_enables_nothing() -> None:
    argv = [sys.executable, "-m", "service.cli", "canopen", "--simulate", "--check", "--json"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["ok"] and [d["node_id"] for d in report["drives"]] == [1, 2, 3, 4, 5, 6]
    assert {d["state"] for d in report["drives"]} == {"switch_on_disabled"}


def test_a_bad_drives_file_names_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "drives.toml"
    bad.write_text('[bus]\ninterface = "udp_multicast"\nchannel = "x"\n')
    argv = [sys.executable, "-m", "service.cli", "canopen", "--simulate", "--check"]
    out = subprocess.run([*argv, "--drives-config", str(bad)], capture_output=True, text=True,
                         timeout=120, check=False)  # fmt: skip
    assert out.returncode == 1
    assert "bus.interface" in out.stdout and "motor: missing" in out.stdout


def test_a_new_world_brings_the_drives_up_anew_at_home(tmp_path: Path) -> None:
    with sim_robot(tmp_path, drives="canopen") as robot:
        inject(robot, at=0.3, kind="die", node=4)  # the old world's: gone with it
        move = robot.client.move(OUT)
        robot.wait_event("fault", since_seq=robot.last_seq)
        robot.reset_world()
        assert robot.t0 == robot.t and robot.t0 == int(robot.t0) and robot.t0 >= 1.0
        report = robot.drives()
        assert report["origin"] == robot.t0 and report["drive_states"] == ["operation_enabled"] * 6
        p, _R = robot.true_pose()
        assert np.allclose(p, HOME, atol=1e-6)
        assert robot.client.status()["fault"] is None
        move = robot.client.move(OUT)
        end = robot.wait(move["motion_id"])
        assert end["event"] == "motion_finished" and end["detail"]["position_error"] < 1e-5
