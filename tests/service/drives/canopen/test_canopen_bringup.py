"""The master's bring-up and --check against simulated CiA 402 devices, as the devices
saw it on the bus (service/drives/canopen/bringup.py)."""

from __future__ import annotations

from typing import Any

import pytest

from service.drives.canopen.bringup import BringUp
from service.drives.canopen.errors import BringUpError
from service.drives.canopen.master import Cia402Master
from service.drives.cia402 import objects as ob
from service.drives.cia402.statemachine import ENABLE_OPERATION, SWITCH_ON

IDS = [1, 2, 3, 4, 5, 6]


def writes(bench: Any, node: int) -> list[tuple[int, int, int]]:
    return [(i, s, v) for n, rw, i, s, v in bench.sdo_requests() if n == node and rw == "w"]


def test_the_bring_up_sequence_as_the_devices_saw_it(make_bench: Any) -> None:
    b = make_bench()
    reports = BringUp(b.bus, b.cfg, b.robot).run()
    assert [r.node_id for r in reports] == IDS
    assert [r.serial for r in reports] == [1001, 1002, 1003, 1004, 1005, 1006]
    # NMT: reset all, pre-operational, and start only at the end
    assert b.nmt() == [(0x81, 0), (0x80, 0), (0x01, 0)]
    frames = b.rack.frames
    start = next(i for i, f in enumerate(frames) if f.can_id == 0 and f.data[0] == 0x01)
    boot = [f.can_id - 0x700 for f in frames if 0x701 <= f.can_id <= 0x706 and f.data == b"\0"]
    assert boot == IDS
    # node 1 in order: identity and the checks before any write, then the configuration
    reqs = [(rw, i, s) for n, rw, i, s, _v in b.sdo_requests() if n == 1]
    reads = [(i, s) for rw, i, s in reqs[:10]]
    assert reads[:3] == [(ob.DEVICE_TYPE, 0), (ob.IDENTITY, 1), (ob.IDENTITY, 2)]
    assert all(rw == "r" for rw, _i, _s in reqs[:10])
    assert (ob.SUPPORTED_MODES, 0) in reads and (ob.RATED_TORQUE, 0) in reads
    w = writes(b, 1)
    # RPDO1: invalid, mapping cleared, three objects, count, transmission type 1, valid
    assert w[:7] == [
        (0x1400, 1, 0x80000201), (0x1600, 0, 0),
        (0x1600, 1, 0x60400010), (0x1600, 2, 0x607A0020), (0x1600, 3, 0x60B20010),
        (0x1600, 0, 3), (0x1400, 2, 1),
    ]  # fmt: skip
    assert (0x1400, 1, 0x201) in w and (0x1800, 1, 0x181) in w and (0x1800, 2, 1) in w
    assert (0x1A00, 1, 0x60410010) in w and (0x1A00, 2, 0x60640020) in w
    assert (0x1401, 1, 0x80000301) in w and (0x1801, 1, 0x80000281) in w  # unused: invalid
    assert (ob.SYNC_PERIOD, 0, 4000) in w and (ob.INTERPOLATION_PERIOD, 1, 4) in w
    assert (ob.INTERPOLATION_PERIOD, 2, 0xFD) in w  # -3 as a signed byte
    assert (ob.PRODUCER_HEARTBEAT, 0, 100) in w
    assert (ob.CONSUMER_HEARTBEAT, 1, (127 << 16) | 300) in w and (ob.ABORT_CONNECTION, 0, 1) in w
    assert (ob.QUICK_STOP_OPTION, 0, 2) in w and (ob.DISABLE_OPERATION_OPTION, 0, 1) in w
    e = b.cfg.drives[0].scaling
    lo, hi = e.limits_counts(*b.robot.stroke[0])
    assert (ob.SOFTWARE_POSITION_LIMIT, 1, lo & 0xFFFFFFFF) in w
    assert (ob.SOFTWARE_POSITION_LIMIT, 2, hi & 0xFFFFFFFF) in w
    assert (ob.MAX_TORQUE, 0, round(600 / e.rated_force * 1000)) in w
    assert (ob.FOLLOWING_ERROR_WINDOW, 0, round(0.006 * e.counts_per_metre)) in w
    # CSP, then confirmed by 0x6061
    i_mode = reqs.index(("w", ob.MODES, 0))
    assert reqs[i_mode + 1] == ("r", ob.MODES_DISPLAY, 0)
    # all six switched on before any target is set, every target = its position actual
    all_reqs = b.sdo_requests()
    last_switch_on = max(
        k for k, r in enumerate(all_reqs) if r[2] == ob.CONTROLWORD and r[4] == SWITCH_ON
    )
    first_target = min(k for k, r in enumerate(all_reqs) if r[2] == ob.TARGET_POSITION)
    assert last_switch_on < first_target
    assert sum(1 for r in all_reqs if r[2] == ob.CONTROLWORD and r[4] == SWITCH_ON) == 6
    for node in IDS:
        target = [v for i, s, v in writes(b, node) if i == ob.TARGET_POSITION]
        assert target == [b.rack.drives[node].value(ob.POSITION_ACTUAL) & 0xFFFFFFFF]
    # nothing enabled by bring-up, and nothing after NMT start but the start itself
    assert not any(r[2] == ob.CONTROLWORD and r[4] == ENABLE_OPERATION for r in all_reqs)
    after = [(f.can_id, f.data[:4]) for f in frames[start + 1 :] if 0x601 <= f.can_id <= 0x606]
    assert after == [(0x600 + n, bytes([0x40, 0x41, 0x60, 0])) for n in IDS]  # 0x6041 reads
    assert not [f for f in frames[start + 1 :] if not 0x581 <= f.can_id <= 0x606]
    assert all(d.nmt == 0x05 for d in b.rack.drives.values())


def test_enabling_is_all_six_in_one_sync(make_bench: Any) -> None:
    b = make_bench()
    reports = BringUp(b.bus, b.cfg, b.robot).run()
    m = Cia402Master(b.bus, b.cfg, [r.position for r in reports], link=b.link)
    m.enable()
    q = b.robot.home_sliders
    fb = m.cycle(q, q * 0)
    assert fb.enabled and fb.t == 0.0
    assert b.rpdo_controlwords() == [(n, ENABLE_OPERATION) for n in IDS]
    assert all(s & 0x1000 for s in fb.statuswords)  # bit 12: following the target


def test_a_missing_node_is_named_and_nothing_is_enabled(make_bench: Any) -> None:
    b = make_bench(nodes=[1, 2, 3, 5, 6])
    with pytest.raises(BringUpError, match="node 4: no boot-up") as err:
        BringUp(b.bus, b.cfg, b.robot).run()
    assert err.value.details["node"] == 4 and err.value.code == "drive_bringup"
    assert b.nmt() == [(0x81, 0)]
    assert not b.sdo_requests() and not b.rpdo_controlwords()


def test_a_wrong_device_is_named_and_nothing_is_enabled(make_bench: Any) -> None:
    b = make_bench(overrides={3: {(ob.IDENTITY, 2): 0x12345678}})
    with pytest.raises(BringUpError, match=r"node 3: the wrong device.*product 0x12345678") as err:
        BringUp(b.bus, b.cfg, b.robot).run()
    assert err.value.details["object"] == "0x1018"
    assert (0x01, 0) not in b.nmt()
    assert not any(r[1] == "w" for r in b.sdo_requests())  # identities are all read first
    assert not b.rpdo_controlwords()


def test_a_drive_without_csp_is_refused(make_bench: Any) -> None:
    b = make_bench(overrides={2: {(ob.SUPPORTED_MODES, 0): 0x1}})
    with pytest.raises(BringUpError, match=r"node 2: 0x6502.*no cyclic synchronous position"):
        BringUp(b.bus, b.cfg, b.robot).run()


def test_a_drive_in_fault_is_named_with_its_error_code(make_bench: Any) -> None:
    b = make_bench()
    b.rack.drives[5].persistent_fault = 0x2310  # over current, found again at every reset
    with pytest.raises(BringUpError, match="node 5: the drive reports a fault, error code 0x2310"):
        BringUp(b.bus, b.cfg, b.robot).run()
    assert (0x01, 0) not in b.nmt()


def test_check_reads_everything_and_writes_nothing(make_bench: Any) -> None:
    b = make_bench()
    reports = BringUp(b.bus, b.cfg, b.robot).check()
    assert [r.state for r in reports] == ["switch_on_disabled"] * 6
    assert [r.position for r in reports] == [
        b.cfg.drives[i].scaling.counts(float(b.robot.home_sliders[i])) for i in range(6)
    ]
    assert b.nmt() == [(0x80, 0)]
    assert b.sdo_requests() and all(r[1] == "r" for r in b.sdo_requests())
    assert not b.rpdo_controlwords()
