"""The motion service: the zenoh node that plans requests, streams slider setpoints to the
drives, supervises what comes back and tells everyone what happens.

The rooms, in the order data flows through them:

- :mod:`~service.node.handlers` answers requests, planning them in child processes
  (:mod:`~service.node.planning`);
- :mod:`~service.node.stream` keeps the commanded :mod:`~service.node.timeline`, what was
  :mod:`~service.node.sent` of it, and the last-line :mod:`~service.node.guard`;
- :mod:`~service.node.supervisor` takes the feedback, trips faults and tells how each
  motion ended (:mod:`~service.node.outcomes`);
- :mod:`~service.node.events` numbers, keeps and publishes the events;
- :mod:`~service.node.clock` is what differs between the wall clock and the simulated
  one (now, the buffer ahead of the drives, when a motion may start, the stream's loop);
- :mod:`~service.node.context` is what every room shares, and
  :mod:`~service.node.motion_service` wires them to a zenoh session.
"""

from service.node.config import ServiceConfig
from service.node.motion_service import MotionService

__all__ = ["MotionService", "ServiceConfig"]
