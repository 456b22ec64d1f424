"""RecentFreezes: the longest gap between wake-ups over the window, usual gaps ignored."""

from service.node.freezes import RecentFreezes


def test_the_longest_recent_gap_is_reported_and_forgotten_after_the_window() -> None:
    f = RecentFreezes(window=10.0)
    assert f.longest() == 0.0  # nothing seen yet
    t = 100.0
    for _ in range(50):  # 20 ms frames: usual, not kept
        t += 0.02
        f.woke(t, usual=0.03)
    assert f.longest() == 0.0
    t += 0.12  # a 120 ms freeze
    f.woke(t, usual=0.03)
    t += 0.05
    f.woke(t, usual=0.03)
    assert abs(f.longest() - 0.12) < 1e-9
    for _ in range(600):  # 12 s of usual frames: the freeze falls out of the window
        t += 0.02
        f.woke(t, usual=0.03)
    assert f.longest() == 0.0


def test_a_gap_the_thread_chose_is_no_freeze() -> None:
    f = RecentFreezes()
    f.woke(0.0, usual=0.03)
    f.woke(0.05, usual=0.08)  # it waited 50 ms at rest
    assert f.longest() == 0.0
    f.woke(0.20, usual=0.08)
    assert abs(f.longest() - 0.15) < 1e-9
