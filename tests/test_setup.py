"""scripts/setup is idempotent: a second run with nothing changed rebuilds nothing."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_setup_twice_rebuilds_nothing() -> None:
    # The session was set up by scripts/test, so this run and the next must both find nothing to do.
    stamp = ROOT / "ros_ws" / ".iq_build"
    build_log = ROOT / "ros_ws" / "build.log"
    before = (stamp.stat().st_mtime_ns, build_log.stat().st_mtime_ns)
    for _ in range(2):
        run = subprocess.run([str(ROOT / "scripts" / "setup")], capture_output=True, text=True, check=True)
        assert "building" not in run.stderr and "installing" not in run.stderr, run.stderr
        assert run.stderr.strip() == "setup: ready"
    assert (stamp.stat().st_mtime_ns, build_log.stat().st_mtime_ns) == before
