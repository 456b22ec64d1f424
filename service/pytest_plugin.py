"""The pytest plugin of prrs: one simulated robot for a whole test session, a new world for
every test.

Installing prrs registers it (the ``pytest11`` entry point ``prrs``). A test that asks for
the fixture ``prrs_robot`` gets a :class:`service.testing.SimRobot` (the service and the
simulated drives on the simulated clock, as :func:`service.testing.sim_robot` starts them),
started once per session (once per worker under pytest-xdist) in a folder of
``tmp_path_factory``. Before each test that uses it the world is started over
(:meth:`~service.stack.runner.SimRun.reset_world`, about 10 ms instead of a stack's
start-up), so a test's result does not depend on which tests ran before it::

    def test_a_move_arrives(prrs_robot):
        reply = prrs_robot.client.move([0.0, 0.1, -0.1282])
        end = prrs_robot.wait(reply["motion_id"])
        assert end["event"] == "motion_finished"
        assert prrs_robot.t > prrs_robot.t0    # t0: where this test's world began

A test that needs other plant flags (``--payload 15``) starts its own stack with
:func:`service.testing.sim_robot`. A stack that dies fails the test it died in with the
exit status and where its logs are, and the next test gets a new one.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from service.testing import SimRobot


@pytest.fixture(scope="session")
def prrs_robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimRobot]:
    """The session's simulated robot (see the module docstring)."""
    from service.testing import SimRobot  # here: a session without it does not pay for it

    robot = SimRobot(tmp_path_factory.mktemp("prrs_robot"), record=True)
    try:
        yield robot
    finally:
        robot.close()


@pytest.fixture(autouse=True)
def prrs_world(request: pytest.FixtureRequest) -> Iterator[None]:
    """A new world before each test that uses ``prrs_robot``; after it, a clear error if
    the stack died meanwhile. Autouse, so that it runs before the test's own fixtures."""
    if "prrs_robot" not in request.fixturenames:
        yield
        return
    robot: SimRobot = request.getfixturevalue("prrs_robot")
    if robot.dead():  # the test it died in failed saying so: this one gets a new stack
        robot.restart()
    robot.reset_world()
    yield
    dead = robot.dead()
    if dead:
        pytest.fail(
            f"the prrs_robot stack died during this test: {', '.join(dead)}; logs in "
            f"{robot.tmp}; the next test starts a new one",
            pytrace=False,
        )
