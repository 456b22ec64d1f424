"""The sent-setpoint history: its O(1) lookup equals the plain backwards search, and a
rewind keeps what came before."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from service.node.sent import SentHistory
from service.node.timeline import Samples

DT = 1e-3


def _run(k0: int, n: int, seed: int) -> Samples:
    t = np.arange(k0, k0 + n) * DT
    q = np.random.default_rng(seed).normal(size=(n, 6))
    z = np.zeros((n, 6))
    return Samples(t, q, z, z, z, None)


@given(
    k0=st.integers(0, 10**7),
    n=st.integers(1, 300),
    cut=st.integers(0, 299),
    more=st.integers(1, 50),
    probe=st.floats(-0.5, 1.5),
)
def test_lookup_equals_the_backwards_search(k0: int, n: int, cut: int, more: int,
                                            probe: float) -> None:  # fmt: skip
    """After a run, a rewind into it and a new run from right after the cut, the
    interpolated command at any time equals the plain search's (to rounding)."""
    h = SentHistory(DT, keep=400)
    h.extend(_run(k0, n, 1))
    t_cut = (k0 + min(cut, n - 1)) * DT
    last = h.rewind(t_cut)
    assert last is not None
    h.extend(_run(k0 + min(cut, n - 1) + 1, more, 2))
    t = (k0 + probe * (n + more)) * DT
    fast, slow = h.commanded_q(t), h._search(t)
    if slow is None:
        assert fast is None
    else:
        assert fast is not None
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)


def test_between_two_samples_the_command_is_interpolated() -> None:
    h = SentHistory(DT)
    run = _run(5000, 3, 3)
    h.extend(run)
    q = run.q
    mid = h.commanded_q(5000.25 * DT)
    assert mid is not None
    np.testing.assert_allclose(mid, q[0] + 0.25 * (q[1] - q[0]), atol=1e-12)
    assert h.commanded_q(4999 * DT) is None
    np.testing.assert_array_equal(h.commanded_q(6000 * DT), q[-1])


@given(runs=st.lists(st.integers(1, 120), min_size=1, max_size=40), seed=st.integers(0, 99))
def test_a_long_stream_keeps_the_newest_and_a_batch_lookup_equals_one_by_one(
    runs: list[int], seed: int
) -> None:
    """Many runs through a small history (its buffer moves rows to the front again and
    again): it holds exactly the newest ``keep`` samples, and looking up a batch of times
    at once gives what looking each up alone and the plain search give."""
    h = SentHistory(DT, keep=100)
    k, all_t = 7000, []
    for j, n in enumerate(runs):
        r = _run(k, n, seed + j)
        h.extend(r)
        all_t += r.t.tolist()
        k += n
    assert len(h) == min(100, len(all_t))
    probes = np.random.default_rng(seed).uniform(all_t[0] - 0.01, all_t[-1] + 0.01, 64)
    many = h.commanded_q_many(probes)
    for t, row in zip(probes, many, strict=True):
        one, slow = h.commanded_q(t), h._search(t)
        if slow is None:
            assert one is None and np.isnan(row).all()
        else:
            assert one is not None
            np.testing.assert_allclose(row, slow, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(row, one)
