"""The CSP cycle's timing and the setpoints as it takes them (service/drives/cia402/cycle.py)."""

from __future__ import annotations

import numpy as np
import pytest

from service.drives.cia402.cycle import CycleTiming, SetpointBuffer, velocity_from_positions


def test_a_target_latched_at_sync_k_is_the_position_one_cycle_later() -> None:
    c = CycleTiming(period=4e-3, lead_cycles=1)
    assert c.steps == 4
    assert c.sync_time(3) == pytest.approx(0.012)
    assert c.target_index(3) == 16  # t = 16 ms
    assert c.torque_index(3) == 14  # the middle of 12..16 ms
    assert c.cycle_at_or_before(0.0139) == 3 and c.cycle_at_or_before(0.016) == 4


def test_periods_off_the_setpoint_grid_are_refused() -> None:
    with pytest.raises(ValueError, match="whole number"):
        CycleTiming(period=2.5e-3)


def test_a_batch_supersedes_the_buffer_from_its_first_sample() -> None:
    b = SetpointBuffer()
    t = np.arange(10) * 1e-3
    b.put(t, np.tile(np.arange(10.0)[:, None], (1, 6)), np.zeros((10, 6)))
    b.put(t[4:6], np.full((2, 6), -1.0), np.ones((2, 6)))
    assert b.covered_index == 5
    row = b.get(3)
    assert row is not None and row[0][0] == 3.0
    row = b.get(5)
    assert row is not None and row[0][0] == -1.0 and row[1][0] == 1.0
    assert b.get(7) is None  # superseded: the stop or retarget ends there
    b.drop_before(4)
    assert b.get(3) is None


def test_velocity_is_the_difference_of_two_samples() -> None:
    qd = velocity_from_positions(np.zeros(6), np.full(6, 0.004), 4e-3)
    assert np.allclose(qd, 1.0)
