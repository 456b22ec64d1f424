"""``prrs run`` with a servo step: a stream with jitter and drops, delivered at simulated
instants, gives the same feedback hash every run."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from control.errors import InvalidRequestError
from service.stack.script import parse_script

HOME = (0.0, 0.0, -0.1282)


def _script(tmp: Path) -> Path:
    rows = ["t,x,y,z,roll,pitch,yaw"]
    for k in range(101):  # 1 s of a 1 Hz ±20 mm sine in y, 100 rows
        t = k * 0.01
        y = HOME[1] + 0.02 * math.sin(2 * math.pi * t)
        rows.append(f"{t:.3f},{HOME[0]},{y:.9f},{HOME[2]},0,0,0")
    (tmp / "sine.csv").write_text("\n".join(rows) + "\n")
    script = {"steps": [
        {"servo": {"file": "sine.csv", "timeout": 0.1}, "rate": 250, "jitter": 0.02,
         "drop": 0.1, "seed": 3},
        {"request": {"kind": "ptp", "target": {"position": list(HOME)}}},
    ]}  # fmt: skip
    path = tmp / "script.json"
    path.write_text(json.dumps(script))
    return path


def test_a_servo_script_with_jitter_and_drops_gives_the_same_hash_three_times(
    tmp_path: Path,
) -> None:
    path = _script(tmp_path)
    reports = []
    for _ in range(3):
        out = subprocess.run([sys.executable, "-m", "service.cli", "run", str(path), "--json"],
                             capture_output=True, text=True, timeout=600)  # fmt: skip
        assert out.returncode == 0, out.stdout + out.stderr
        reports.append(json.loads(out.stdout))
    first = reports[0]
    assert [m["outcome"] for m in first["motions"]] == ["ended", "finished"]
    assert first["ok"] and first["fault"] is None
    assert len({r["feedback_sha256"] for r in reports}) == 1, [
        r["feedback_sha256"] for r in reports
    ]
    assert len({r["sim_time"] for r in reports}) == 1


@pytest.mark.parametrize(
    ("step", "field"),
    [
        ({"servo": {"times": [0, 1], "poses": [[0, 0, -0.1]]}}, "times"),
        ({"servo": {"times": [0, 0], "poses": [[0, 0, -0.1], [0, 0, -0.1]]}}, "times"),
        ({"servo": {"times": [0], "poses": [[0, 0]]}}, "poses"),
        ({"servo": {"file": "missing.csv"}}, "file"),
        ({"servo": {"times": [0], "poses": [[0, 0, -0.1]]}, "drop": 2}, "drop"),
        ({"servo": {"times": [0], "poses": [[0, 0, -0.1]]}, "seed": -1}, "seed"),
        ({"servo": {"times": [0], "poses": [[0, 0, -0.1]], "rate": 5}}, "rate"),
        ({"servo": [1]}, "servo"),
    ],
)
def test_a_bad_servo_step_is_named_before_anything_starts(
    tmp_path: Path, step: dict[str, object], field: str
) -> None:
    with pytest.raises(InvalidRequestError) as err:
        parse_script({"steps": [step]}, tmp_path)
    assert err.value.details["field"] == field
