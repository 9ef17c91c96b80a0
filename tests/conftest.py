"""Test configuration: under CI (``CI`` set) hypothesis runs derandomised, so a landing never depends on luck;
locally and with ``make fuzz`` it explores new random examples each run."""
from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
