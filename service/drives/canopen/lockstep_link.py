"""How the master and the simulated devices share simulated time.

On the simulated clock the master hands out time in cycles: it sends the six targets,
then SYNC k; the devices answer, step the plant by one cycle and say through this link
how many frames they have sent in all. The master then waits until it has received that
many. The bus (python-can ``virtual``) is lossless and ordered within the process, so a
frame the devices sent that does not arrive is a bug: the run fails naming the cycle,
and nothing is retried. A frame the devices did not send (a dead node, an injected lost
TPDO) is what the master supervises, as it would on a real bus.
"""

from __future__ import annotations

import threading

from service.drives.canopen.errors import BusRunError


class LockstepLink:
    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._done = -1  # the latest SYNC the devices have answered
        self._sent = 0  # frames the devices have sent in all, as of that SYNC

    def done(self, k: int, sent: int) -> None:
        with self._cond:
            self._done, self._sent = k, sent
            self._cond.notify_all()

    def sent(self) -> int:
        """Frames the devices have sent in all so far (outside a cycle: their answers to
        NMT and SDO)."""
        with self._cond:
            return self._sent

    def update_sent(self, sent: int) -> None:
        with self._cond:
            self._sent = sent
            self._cond.notify_all()

    def wait(self, k: int, timeout: float) -> int:
        """Wait until the devices have answered SYNC k; the frames sent in all by then."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._done >= k, timeout):
                raise BusRunError(
                    f"cycle {k}: the simulated devices did not answer SYNC {k} within "
                    f"{timeout:g} s of wall time",
                    cycle=k,
                )
            return self._sent
