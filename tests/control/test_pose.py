"""Poses: the fixed-axis rpy convention round trip and the protocol form's validation."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from control.errors import InvalidRequestError, describe, is_finite_number
from control.pose import Pose, matrix_from_rpy, rpy_from_matrix


def test_rpy_round_trip_away_from_gimbal_lock() -> None:
    """rpy → R → rpy is the identity for |pitch| < π/2 (seeded), and R is a rotation."""
    rng = np.random.default_rng(12)
    rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], (200, 3))
    R = matrix_from_rpy(rpy)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(rpy_from_matrix(R), rpy, atol=1e-9)


@pytest.mark.parametrize(
    ("value", "ok"),
    [(0, True), (-2.5, True), (1e308, True), (10**400, False), (float("inf"), False),
     (float("nan"), False), (True, False), (None, False), ("1", False), ([1.0], False)],
)  # fmt: skip
def test_is_finite_number(value: Any, ok: bool) -> None:
    """Finite JSON numbers only: booleans, NaN, infinity and integers beyond double range
    are not (``math.isfinite(10**400)`` would raise OverflowError)."""
    assert is_finite_number(value) is ok


@pytest.mark.parametrize(
    ("d", "field"),
    [
        ([0, 0, 0], "goal"),
        (None, "goal"),
        ({"rpy": [0, 0, 0]}, "goal.position"),
        ({"position": [0, 0, 0], "quat": [1, 0, 0, 0]}, "goal.quat"),
        ({"position": {"x": 0}}, "goal.position"),
        ({"position": [0, 0]}, "goal.position"),
        ({"position": [0, [0], 0]}, "goal.position"),
        ({"position": [0, 0, 0], "rpy": None}, "goal.rpy"),
        ({"position": [0, 0, 0], "rpy": [0, 0, 10**400]}, "goal.rpy"),
    ],
)
def test_from_dict_names_the_field_whatever_the_value(d: Any, field: str) -> None:
    """Pose.from_dict raises InvalidRequestError naming ``where`` and the wrong field, and
    describes the value by its JSON type."""
    with pytest.raises(InvalidRequestError) as err:
        Pose.from_dict(d, "goal")
    assert err.value.details["field"] == field, err.value.message


def test_describe_cuts_long_values() -> None:
    """A value in a message is its JSON type and at most ``limit`` characters of it."""
    text = describe(list(range(10_000)), limit=30)
    assert text.startswith("array [0, 1, 2") and len(text) <= len("array ") + 30
    assert describe({"a": 1}) == 'object {"a": 1}'
    assert describe(object()) == "non-JSON object <object>"
