"""What a recording holds: its application id, timelines and entities, and how each
series is named and coloured. The recorder, the writer and the read-back
(:mod:`service.diagnostics.recording`) share these names.

Timelines: ``time`` (a duration) is the service clock [s] from the service's start, rounded
to the nanosecond: the clock the setpoints, states and events carry (CLOCK_MONOTONIC, or
the simulated clock), less its value at the origin
(:meth:`~service.diagnostics.recorder.Recorder.set_clock`, else the first time the
recorder sees). ``wall_time`` (a timestamp) is when each row happened, in UTC: the recorder
pairs the service clock with the system clock every ``drain_period`` and the writer
interpolates. The origin is kept as the static ``clock`` entity (``origin_ns``), so a
reader gets the service clock back (:mod:`service.diagnostics.recording` does). Slider
series hold six values per row ("slider 0" … "slider 5", chains counted from 0 as in
:mod:`control`).

Entity tree::

    clock                      AnyValues origin_ns (service clock at time 0 [ns]), static
    robot                      ViewCoordinates (Z up), static
    robot/rails                6 rails over their strokes, static
    robot/sliders              Boxes3D, one per chain ("chain 0" …), at the measured slider
                               positions (3-D rate, 30 Hz)
    robot/rods                 LineStrips3D, one per chain, universal to spherical joint
                               (IK of the estimated pose)
    robot/platform             Transform3D of the estimated pose; axes, static
    robot/platform/joints      the polygon of the spherical joints, platform frame, static
    robot/platform/tool        Transform3D of the motion's tool frame (platform frame when
                               none), with axes, at each motion's start
    robot/work                 Transform3D of the motion's work frame (base frame when none)
    robot/plan/path            LineStrips3D of the planned positions, at each plan's start
    robot/plan/target          Transform3D of the target pose; its joint polygon below
    sliders/q_cmd, qd_cmd      commanded position [m] and speed [m/s]: every sample sent
    forces/tau_ff              commanded feedforward force [N]: every sample sent
    sliders/q, sliders/qd      measured (the drives' 1 kHz feedback)
    errors/following           following error q − q_cmd [m] (state, 50 Hz; 10 Hz at rest)
    platform/pose_cmd          x, y, z [m], roll, pitch, yaw [rad] planned, 1 ms
    platform/pose_est          the same estimated from feedback (state, 50 Hz; 10 Hz at rest)
    platform/servo_target      the latest servo target (the state's servo.target: the tool
                               in the work frame), against pose_cmd, which servo plans extend
    platform/condition         Jacobian condition number of the estimated pose (3-D rate)
    timing/lead                t_sample − t_send of a batch's first and last sample [s]
    timing/period              time between two setpoint batches sent [s]
    timing/late_samples        the drives' count of setpoints that came late (if sent)
    timing/diagnostics         per batch: wall and CPU time of the service's side, CPU
                               time of the writer process [s]
    events                     TextLog of the service's events; ``event``: the JSON
    plans                      TextLog of each plan's summary; ``summary``: the JSON

The commanded series are logged as sent, batch after batch, each row also on a second
timeline ``cmd_seq`` (a sequence: the ``seq`` of its batch). A batch supersedes the samples
sent before it from its own first timestamp on (a replacement or a stop rewinds up to the
lookahead), so a rewound stretch holds two rows per timestamp. Rerun sorts the rows of a
chunk by time, so the file does not keep the order of sending; ``cmd_seq`` does. What the
drives played is recovered by ordering the rows by (cmd_seq, time) and keeping a row only
if no later row has an earlier or equal time (:func:`service.diagnostics.recording.played`; the
drives' own rule).
``platform/pose_cmd`` is logged up to where a later plan or a stop replaced it (a stop's
own trajectory is not observed, so after a stop the line ends).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

APPLICATION_ID = "prrs"
TIMELINE = "time"
WALL_TIMELINE = "wall_time"  # when it happened (UTC)
CLOCK_ENTITY = "clock"  # static: origin_ns, the service clock at 0 on ``time``
SEQ_TIMELINE = "cmd_seq"  # the batch number of a commanded sample: the order of sending
SLIDERS = [f"slider {i}" for i in range(6)]
POSE = ["x", "y", "z", "roll", "pitch", "yaw"]
#: Entities whose rows supersede earlier rows from their own time on (see the module doc).
COMMANDED = ("sliders/q_cmd", "sliders/qd_cmd", "forces/tau_ff")
#: Series names of every time-series entity.
SERIES: dict[str, list[str]] = {
    "sliders/q_cmd": SLIDERS,
    "sliders/qd_cmd": SLIDERS,
    "forces/tau_ff": SLIDERS,
    "sliders/q": SLIDERS,
    "sliders/qd": SLIDERS,
    "errors/following": SLIDERS,
    "platform/pose_cmd": POSE,
    "platform/pose_est": POSE,
    "platform/servo_target": POSE,
    "platform/condition": ["condition"],
    "timing/lead": ["first sample", "last sample"],
    "timing/period": ["period"],
    "timing/late_samples": ["late samples"],
    "timing/diagnostics": ["wall (service)", "CPU (service)", "CPU (writer)"],
}
# One colour per chain, the same in the 3-D view and in every plot.
CHAIN_COLOURS = np.array(
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
     [140, 86, 75]], dtype=np.uint8,
)  # fmt: skip
POSE_COLOURS = np.array(
    [[228, 26, 28], [77, 175, 74], [55, 126, 184], [255, 127, 0], [152, 78, 163],
     [166, 86, 40]], dtype=np.uint8,
)  # fmt: skip
SLIDER_HALF_SIZE = (0.03, 0.02, 0.012)  # [m] only for drawing


def ns(t: Any) -> NDArray[np.int64]:
    """Service-clock seconds to integer nanoseconds, rounded (rerun truncates floats)."""
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
