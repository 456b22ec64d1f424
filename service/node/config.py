"""The motion service's settings: timing on either clock, supervision, the goal
tolerance. Every number is SI."""

from __future__ import annotations

from dataclasses import dataclass, field

from service.node.outcomes import GoalTolerance


@dataclass(frozen=True)
class ServiceConfig:
    """Timing and supervision settings of the service [SI]."""

    dt: float = 1e-3  # setpoint period
    # Wall clock: the drives' setpoint buffer is kept this far ahead of now, longer than a
    # host freeze (slow-host: 20-120 ms), and refilled in messages of ``refill``; a stop or
    # a retarget still takes effect at once (a batch supersedes from its first timestamp).
    lookahead: float = 0.300
    refill: float = 0.100
    react: float = 0.010  # wall clock: a stop starts this soon after it is planned, a
    # motion from rest this much later than the longest recent freeze (service.node.freezes)
    # (4 ms: with 50 clients' queries, 210 setpoints of 171 motions reached the drives
    # after their time)
    # Sim clock: time waits for setpoints. They go out this far ahead, refilled once less
    # than ``sim_lookahead - sim_refill`` is left. That must reach two frames of the
    # drives' feedback (2 x 20 ms), so that the drives can step a frame while the service
    # takes the one before; less, and the two processes take turns. A request starts
    # after what was sent (``SimClock.schedule_motion``), so about this long after it.
    sim_lookahead: float = 0.045
    sim_refill: float = 0.005
    tick: float = 0.020  # wall clock: the stream wakes at least this often without feedback
    rest_tick: float = 0.050  # wall clock, holding still with nothing planned: this often
    state_period: float = 0.020  # ~50 Hz state messages
    splice_margin: float = 0.030  # a replacement starts this far after the request
    # Wall clock: a retarget starts this far after the request, or twice its usual plan
    # time if that is longer (a retarget's ptp plan takes ~5 ms here): within a tick.
    retarget_margin: float = 0.015
    feedback_timeout: float = 0.250  # feedback older than this while enabled: fault (a shared
    # 2-core machine stalls Python processes for 100 ms now and then; a real drive bus
    # would allow far less)
    following_error_limit: float = 0.005  # [m] on any slider: fault
    model: str = "complete"
    clock: str = "wall"  # "wall" or "sim" (see service.node.clock)
    sim_timeout: float = 5.0  # sim clock: wall seconds without a sign of the drives: fault
    goal: GoalTolerance = field(default_factory=GoalTolerance)
    # Wall clock: servo messages are planned at most this often (the latest one; the
    # others are judged and counted): a plan costs a few ms, a 1 kHz stream would fill a
    # core. The simulated clock plans every message.
    servo_period: float = 0.010
