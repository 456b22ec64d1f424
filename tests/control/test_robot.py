"""The robot description: the default robot loads whole and immutable, and a bad file is
refused with an error that names the field, the value and what was expected."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from control import RobotDescriptionError, load_robot
from control.robot import robot_from_dict
from control.workspace import travel_range
from tests.control.default_robot import default_description


def test_default_robot_has_the_papers_numbers() -> None:
    """Rails 195 mm apart, 26 mm height step, 320 mm rods, X along the rails."""
    r = load_robot()
    np.testing.assert_allclose(np.diff(r.rail_y), 0.195)
    np.testing.assert_allclose(np.abs(np.diff(r.rail_z)), 0.026)
    np.testing.assert_allclose(r.rod_length, 0.320)
    assert r.name == "hit6"


def test_model_is_immutable() -> None:
    """Arrays are read-only and attributes cannot be rebound."""
    r = load_robot()
    with pytest.raises(ValueError):
        r.rail_y[0] = 1.0
    with pytest.raises(AttributeError):
        r.name = "other"  # type: ignore[misc]


def test_json_view_holds_the_contract_fields() -> None:
    """``to_dict`` carries rails, rods, joints, home, masses and limits as promised."""
    d = load_robot().to_dict()
    assert len(d["rails"]) == 6 and set(d["rails"][0]) == {"y", "z", "stroke"}
    assert len(d["rod_length"]) == 6 and len(d["platform_joints"]) == 6
    assert set(d["home"]) == {"position", "rpy"}
    assert set(d["platform"]) == {"mass", "com", "inertia"}
    assert set(d["rods"][0]) == {"mass", "com_fraction", "inertia"}
    assert set(d["sliders"][0]) == {"mass"}
    assert set(d["limits"]["slider"]) == {"velocity", "acceleration", "jerk", "force"}
    assert "velocity" in d["limits"]["platform"]


def test_universal_axes_are_perpendicular_and_the_rod_is_perpendicular_to_the_second() -> None:
    """The derived second universal axis is ⊥ the first and ⊥ the rod at home."""
    r = load_robot()
    u1, u2 = r.universal_axes[:, 0], r.universal_axes[:, 1]
    rod = r.joint_centres_home[:, 1] - r.joint_centres_home[:, 0]
    np.testing.assert_allclose(np.sum(u1 * u2, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(rod * u2, axis=1), 0.0, atol=1e-12)


def test_paper_cases_lie_inside_the_workspace_with_margin() -> None:
    """From home the platform reaches ±150 mm in Y and ±100 mm in Z with ≥ 15 mm to spare."""
    r = load_robot()
    p, R = np.array(r.home.position), r.home.rotation
    for d, need in (([0, 1, 0], 0.15), ([0, -1, 0], 0.15), ([0, 0, 1], 0.10), ([0, 0, -1], 0.10)):
        t = travel_range(r, p, R, [*d, 0, 0, 0])
        assert t.distance >= need + 0.015, (d, t)


@pytest.mark.parametrize(
    ("path", "value", "expect"),
    [
        (("chain", 2, "rod_length"), -0.32, "chain[2].rod_length: got -0.32"),
        (("platform", "mass"), "heavy", "platform.mass: got 'heavy'"),
        (("chain", 0, "assembly"), 0, "chain[0].assembly: got 0"),
        (("limits", "slider", "force"), float("nan"), "limits.slider.force: got nan"),
        (("home", "position"), [0.0, 0.0], "home.position: got [0.0, 0.0]"),
    ],
)
def test_bad_field_is_named_with_its_value(path: tuple[Any, ...], value: Any, expect: str) -> None:
    """A wrong type, sign or shape names the field and the value it got."""
    raw = default_description()
    node = raw
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(RobotDescriptionError) as err:
        robot_from_dict(raw)
    assert expect in str(err.value)
    assert "expected" in str(err.value)


def test_unknown_and_missing_fields_are_refused() -> None:
    """A typo'd field or a missing one is an error, not silently ignored or defaulted."""
    raw = default_description()
    raw["platform"]["masss"] = 1.0
    with pytest.raises(RobotDescriptionError, match=r"platform\.masss"):
        robot_from_dict(raw)
    raw = default_description()
    del raw["chain"][3]["rod"]
    with pytest.raises(RobotDescriptionError, match=r"chain\[3\]\.rod: missing"):
        robot_from_dict(raw)


def test_geometric_nonsense_is_refused() -> None:
    """Non-unit axes, rods that cannot reach home, home outside the stroke, bad inertia."""
    cases = [
        (lambda r: r["chain"][1].__setitem__("universal_axis", [0, 2, 0]), "unit vector"),
        (lambda r: r["chain"][4].__setitem__("rod_length", 0.1), "cannot reach"),
        (lambda r: r["chain"][0].__setitem__("stroke", [0.0, 0.5]), "chain[0].stroke"),
        (
            lambda r: r["platform"].__setitem__("inertia", [[1, 0, 0], [0, 1, 0], [0, 0, 5]]),
            "platform.inertia",
        ),
    ]
    for edit, text in cases:
        raw = default_description()
        edit(raw)
        with pytest.raises(RobotDescriptionError) as err:
            robot_from_dict(raw)
        assert text in str(err.value)


def test_unreadable_file_is_a_description_error(tmp_path: Path) -> None:
    """A missing file or broken TOML raises the same typed error, naming the file."""
    with pytest.raises(RobotDescriptionError, match=r"nope\.toml"):
        load_robot(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(RobotDescriptionError, match="not valid TOML"):
        load_robot(bad)
