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


def test_numba_cache_directory_follows_the_compiled_sources() -> None:
    import hashlib
    import os

    files = sorted((ROOT / "ros_ws/src/grid_sim/grid_sim/emt").glob("*.py")) + sorted(
        (ROOT / "ros_ws/src/iq_relay/iq_relay/core").glob("*.py"))
    digest = hashlib.sha1(b"".join(f.read_bytes() for f in files)).hexdigest()[:16]
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run(["bash", "-c", f"source {ROOT}/scripts/lib/env.sh && echo $NUMBA_CACHE_DIR"], env=env,
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(ROOT / ".cache" / "numba" / digest)  # an edit to any of them gives a fresh cache
