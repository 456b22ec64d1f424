"""Scaling between SI and a drive's integers, and 0x60C2 (service/drives/cia402/objects.py)."""

from __future__ import annotations

import pytest

from service.drives.cia402.objects import (
    Scaling,
    interpolation_period,
    interpolation_period_record,
    rated_force,
)


def test_interpolation_period_record_of_4_ms_is_4_index_minus_3() -> None:
    assert interpolation_period_record(4e-3) == (4, -3)
    assert interpolation_period_record(1e-3) == (1, -3)
    assert interpolation_period_record(2.5e-3) == (25, -4)
    assert interpolation_period(4, -3) == pytest.approx(4e-3)


def test_a_period_without_a_record_is_refused() -> None:
    with pytest.raises(ValueError, match="0x60C2"):
        interpolation_period_record(1e-9)


def test_counts_round_trip_with_sign_and_offset() -> None:
    s = Scaling(counts_per_metre=1e6, sign=-1, offset=0.1, rated_force=700.0)
    assert s.counts(0.1) == 0
    assert s.counts(0.2) == -100000
    assert s.metres(s.counts(-0.3456789)) == pytest.approx(-0.345679, abs=1e-6)
    assert s.metres_per_second(s.counts_per_second(0.25)) == pytest.approx(0.25)
    assert s.limits_counts(-0.8, 0.8) == (-700000, 900000)


def test_torque_offset_per_mille_saturates_at_int16() -> None:
    s = Scaling(1e6, 1, 0.0, rated_force=700.0)
    assert s.per_mille(70.0) == 100
    assert s.newtons(100) == pytest.approx(70.0)
    assert s.per_mille(1e9) == 32767 and s.per_mille(-1e9) == -32768


def test_rated_force_of_a_motor_on_a_screw() -> None:
    assert rated_force(1.27, 0.01, 0.9) == pytest.approx(718.168, abs=1e-3)
