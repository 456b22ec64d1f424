"""The master's cycle over the bus on the simulated clock: SYNC, RPDO, TPDO, and the
supervision of what the devices send (service/drives/canopen/master.py)."""

from __future__ import annotations

import struct
from typing import Any

import canopen
import numpy as np
import pytest

from service.drives.canopen.bringup import BringUp
from service.drives.canopen.master import Cia402Master, CycleFeedback
from service.drives.canopen.rack import Injection
from service.drives.cia402 import objects as ob
from service.drives.cia402.statemachine import State, state_of


def started(b: Any) -> Cia402Master:
    reports = BringUp(b.bus, b.cfg, b.robot).run()
    m = Cia402Master(b.bus, b.cfg, [r.position for r in reports], link=b.link)
    m.enable()
    return m


def move(b: Any, t: float) -> np.ndarray:
    """A smooth 5 mm move of every slider over 0.4 s from home, then a hold."""
    s = min(max(t / 0.4, 0.0), 1.0)
    return b.robot.home_sliders + 0.005 * (3 * s**2 - 2 * s**3) * np.array([1, -1, 1, -1, 1, -1])


def run(b: Any, m: Cia402Master, cycles: int) -> list[CycleFeedback]:
    out = []
    for _ in range(cycles):
        t_target = m.timing.target_index(m.k) * m.timing.dt
        out.append(m.cycle(move(b, t_target), np.zeros(6)))
    return out


def test_a_move_through_the_bus_tracks_and_is_stamped_on_the_sync_grid(make_bench: Any) -> None:
    b = make_bench()
    m = started(b)
    fbs = run(b, m, 150)
    assert [f.t for f in fbs[:3]] == [0.0, 0.004, 0.008]
    assert all(f.enabled and f.fault is None for f in fbs)
    # the target latched at SYNC k is the position one cycle later, in the drive's counts
    targets = [f for f in b.rack.frames if f.can_id == 0x203]
    for k in (10, 50, 120):
        latched = struct.unpack_from("<i", targets[k].data, 2)[0]
        assert latched == b.cfg.drives[2].scaling.counts(float(move(b, (k + 1) * 0.004)[2]))
    # without feedforward the drives' PD loops sag under the platform's weight: loosely
    err = max(np.abs(f.q - move(b, f.t)).max() for f in fbs)
    assert err < 1e-3
    assert fbs[-1].counters == {
        "lost_frames": 0, "late_frames": 0, "late_syncs": 0, "heartbeat_lost": 0
    }  # fmt: skip
    assert m.faults == dict.fromkeys(m.faults, 0)
    # one SYNC per cycle, each after the six RPDOs of its cycle
    ids = [f.can_id for f in b.rack.frames if f.can_id != 0x77F]  # not the master's heartbeat
    syncs = [i for i, c in enumerate(ids) if c == 0x080]
    assert len(syncs) == 150
    assert all(
        sorted(ids[s - 6 : s]) == [0x201, 0x202, 0x203, 0x204, 0x205, 0x206] for s in syncs[1:]
    )


def test_the_same_run_gives_the_same_numbers(make_bench: Any) -> None:
    runs = []
    for _ in range(2):
        b = make_bench()
        runs.append(np.array([f.q for f in run(b, started(b), 60)]))
    assert np.array_equal(runs[0], runs[1])


def test_an_outside_sdo_reader_agrees_with_the_feedback(make_bench: Any) -> None:
    b = make_bench()
    m = started(b)
    tool = canopen.Network()
    tool.connect(interface="virtual", channel=b.cfg.channel, receive_own_messages=False)
    try:
        for _ in range(4):
            fb = run(b, m, 20)[-1]
            for i, e in enumerate(b.cfg.drives):
                node = (
                    tool.add_node(e.node_id, canopen.ObjectDictionary())
                    if e.node_id not in tool
                    else tool[e.node_id]
                )
                pos = struct.unpack("<i", node.sdo.upload(ob.POSITION_ACTUAL, 0))[0]
                sw = struct.unpack("<H", node.sdo.upload(ob.STATUSWORD, 0))[0]
                # the drive has moved on one cycle since the TPDO: compare state exactly,
                # position within what one cycle of this move can travel
                assert state_of(sw) is state_of(fb.statuswords[i]) is State.OPERATION_ENABLED
                assert abs(e.scaling.metres(pos) - fb.q[i]) < 1e-4
            assert fb.counters["lost_frames"] == 0
    finally:
        tool.disconnect()


def test_lost_tpdos_are_counted_and_three_in_a_row_are_a_fault(make_bench: Any) -> None:
    b = make_bench()
    b.rack.inject(Injection(at=0.1, kind="lose_tpdos", node_id=3, code=2))
    b.rack.inject(Injection(at=0.3, kind="lose_tpdos", node_id=4, code=3))
    m = started(b)
    fbs = run(b, m, 100)
    by_t = {round(f.t, 3): f for f in fbs}
    assert by_t[0.2].counters["lost_frames"] == 2 and by_t[0.2].fault is None
    faults = [f.fault for f in fbs if f.fault is not None]
    assert len(faults) == 1
    f = faults[0]
    assert (f.kind, f.slider, f.node, f.t) == ("tpdo_lost", 3, 4, 0.308)
    assert m.faults["tpdo_lost"] == 1
    assert fbs[-1].counters["lost_frames"] == 5


def test_a_drive_fault_mid_move_names_slider_node_and_code_and_reset_re_enables_all(
    make_bench: Any,
) -> None:
    b = make_bench()
    b.rack.inject(Injection(at=0.2, kind="fault", node_id=2, code=0x7121))  # motor blocked
    m = started(b)
    fbs = run(b, m, 60)
    faults = [f for f in fbs if f.fault is not None]
    assert len(faults) == 1
    f = faults[0].fault
    assert f is not None
    assert (f.kind, f.slider, f.node, f.error_code, f.emcy, f.t) == (
        "drive_fault",
        1,
        2,
        0x7121,
        True,
        0.2,
    )
    assert not fbs[-1].enabled and state_of(fbs[-1].statuswords[1]) is State.FAULT
    held = fbs[-1].q
    assert np.abs(fbs[-2].q - held).max() < 1e-5  # the plant stands on its brakes
    m.disable()  # the service's brake after its stop
    run(b, m, 5)
    m.enable()  # reset: fault reset, then all six enabled together
    fbs = run(b, m, 10)
    assert fbs[-1].enabled and m.fault is None
    enables = [k for k, (_n, cw) in enumerate(b.rpdo_controlwords()) if cw == 0x0F]
    last = enables[-6:]
    assert last == list(range(last[0], last[0] + 6))  # the six in the same cycle


def test_a_node_dying_mid_move_is_a_fault_and_its_heartbeat_is_counted_lost(
    make_bench: Any,
) -> None:
    b = make_bench()
    b.rack.inject(Injection(at=0.2, kind="die", node_id=6))
    m = started(b)
    fbs = run(b, m, 150)
    faults = [f.fault for f in fbs if f.fault is not None]
    assert len(faults) == 1 and (faults[0].kind, faults[0].node, faults[0].slider) == (
        "tpdo_lost",
        6,
        5,
    )
    assert fbs[-1].counters["heartbeat_lost"] == 1
    # its last heartbeat was at 0.1 s (one per 0.1 s; dead from 0.2 s): lost past 0.4 s
    lost = {round(f.t, 3): f.counters["heartbeat_lost"] for f in fbs}
    assert (lost[0.4], lost[0.404]) == (0, 1)


def test_the_extended_pdo_set_reports_the_drives_own_velocity(make_bench: Any) -> None:
    b = make_bench(pdo_set="extended")
    m = started(b)
    fbs = run(b, m, 60)
    assert all(f.enabled for f in fbs)
    # TPDO2 carries 0x606C: q̇ is the drive's, not a difference of positions
    d = b.rack.drives[1]
    assert fbs[-1].qd[0] == b.cfg.drives[0].scaling.metres_per_second(
        struct.unpack_from("<i", [f for f in b.rack.frames if f.can_id == 0x281][-1].data)[0]
    )
    assert d.value(0x1A01, 1) == 0x606C0020 and d.value(0x1A01, 2) == 0x60F40020
    assert d.value(0x1601, 1) == 0x60B10020


def test_late_syncs_are_counted_and_three_in_a_row_are_a_fault(make_bench: Any) -> None:
    b = make_bench()
    m = started(b)
    m.late_at.update({10, 11, 20, 21, 22})
    fbs = run(b, m, 30)
    assert fbs[15].counters["late_syncs"] == 2 and fbs[15].fault is None
    faults = [f.fault for f in fbs if f.fault is not None]
    assert len(faults) == 1 and (faults[0].kind, faults[0].node, faults[0].t) == (
        "sync_late",
        None,
        0.088,
    )


@pytest.mark.parametrize(("state", "kind"), [("passive", "error_passive"), ("error", "bus_off")])
def test_error_passive_and_bus_off_are_faults(make_bench: Any, state: str, kind: str) -> None:
    b = make_bench()
    m = started(b)
    run(b, m, 5)
    b.bus.state = lambda: state  # what python-can says of a real adapter in trouble
    fbs = run(b, m, 3)
    f = fbs[0].fault
    assert f is not None and (f.kind, f.node, f.slider) == (kind, None, None)
    assert f.describe() == f"{kind.replace('_', ' ')} on the bus"
