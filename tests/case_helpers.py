"""Helpers shared by the sweep and CWC tests, whose cases run a fake model instead of a scenario.

Each fake run leaves a ``call-*`` file in its case folder, so a test counts how often each case ran."""

from __future__ import annotations

import json
from pathlib import Path


def fake_fingerprint(overrides):
    """A stand-in for the scenario fingerprint of the fake cases (no scenario file behind them)."""
    return "fake-" + json.dumps(overrides, sort_keys=True), {"overrides": dict(overrides)}


def calls_per_case(out_dir: Path) -> dict[str, int]:
    """How many times each case of the sweep or CWC in ``out_dir`` ran (its ``call-*`` files)."""
    return {d.name: len(list(d.glob("call-*"))) for d in (out_dir / "cases").iterdir()}
