"""System tests: the product end to end, in real processes on loopback (the service, the
simulated drives, routers, the command line), on the simulated clock unless a test is
about the wall clock. ``pytest -m "not system"`` runs the rest alone."""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if HERE in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.system)
