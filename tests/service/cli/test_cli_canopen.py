"""``prrs canopen``'s own flags (service/cli/canopen.py)."""

from __future__ import annotations

import argparse

import pytest

from service.cli import build_parser
from service.cli.canopen import parse_injection
from service.drives.canopen.rack import Injection


def test_injections_as_typed() -> None:
    assert parse_injection("fault:3@1.25:0x7121") == Injection(1.25, "fault", 3, 0x7121)
    assert parse_injection("die:6@0.5") == Injection(0.5, "die", 6, 1)
    assert parse_injection("lose_tpdos:2@0.1:4") == Injection(0.1, "lose_tpdos", 2, 4)
    assert parse_injection("late_sync:0@0.2").kind == "late_sync"


@pytest.mark.parametrize("text", ["fault:3", "melt:3@1", "fault:x@1", "fault:3@soon"])
def test_bad_injections_say_the_form(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="KIND:NODE@T"):
        parse_injection(text)


def test_the_command_and_its_defaults() -> None:
    args = build_parser().parse_args(["canopen", "--simulate"])
    assert (args.clock, args.simulate, args.check, args.drives_config) == ("sim", True, False, None)
