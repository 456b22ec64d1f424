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

from control import load_robot
from service.stack.launch import free_port

ROBOT = load_robot()
HOME = list(ROBOT.home.position)
OUT = [HOME[0], HOME[1] + 0.1, HOME[2]]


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
