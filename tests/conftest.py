"""Test-suite settings: hypothesis runs derandomized, so every run (``make test``, CI, a
developer's) draws the same examples and a red run reproduces exactly. To explore new
examples, run with ``PRRS_HYPOTHESIS=explore``; a failure it finds belongs in a test."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("exact", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("PRRS_HYPOTHESIS", "exact"))
