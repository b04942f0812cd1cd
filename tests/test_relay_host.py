"""A relay host without the simulator (issue 14.4): the IED's install alone, in a network namespace of its own.

An install holding iq_msgs, iq_common and iq_relay only (built by colcon
from the sources with `--packages-select`, no grid_sim or iq_lab: `import
grid_sim` fails there) runs the relays, the comparison logger and the recorder in their own
network namespace, joined to the root namespace by a veth pair. A replay in
the root namespace feeds them a bag of a live run over Fast DDS on UDP
through the veth (shared memory is switched off on both sides, so nothing
can pass but through the link), and the relays decide exactly what the live
run's relays decided.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from _procs import HostLink, bag_trips as _trips, netns_up, own_domain

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "ros_ws" / "install"
VENV = ROOT / ".venv"
RELAY_SIDE = ("iq_msgs", "iq_common", "iq_relay")  # what an IED host installs (README, Layout)


def _verdicts(out_dir: Path) -> list[tuple]:
    rows = json.loads((out_dir / "comparison.json").read_text())
    return sorted((r["relay"], r["element"], r["criterion"], r["expected"], r["tripped"], r["trip_time_ms"],
                   r["verdict"]) for r in rows)




@pytest.fixture
def link() -> Iterator[HostLink]:
    yield from netns_up(HostLink("relay", 231))


@pytest.fixture(scope="module")
def relay_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An install of the relay side alone, built from the sources by colcon (`--packages-select`, a plain
    install: it holds copies, nothing points back into this checkout), as an IED host would be set up."""
    ws = tmp_path_factory.mktemp("relay_ws")
    env = {k: v for k, v in os.environ.items() if k not in ("CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH", "PYTHONPATH")}
    env.update(AMENT_PREFIX_PATH=str(VENV), PATH=f"{VENV}/bin:{env.get('PATH', '/usr/bin:/bin')}")
    done = subprocess.run(
        [str(VENV / "bin" / "colcon"), "--log-base", str(ws / "log"), "--log-level", "error", "build",
         "--base-paths", str(ROOT / "ros_ws" / "src"), "--packages-select", *RELAY_SIDE,
         "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
         "--event-handlers", "console_cohesion-", "summary-",
         "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={VENV / 'bin' / 'python'}"],
        capture_output=True, text=True, timeout=600, cwd=ws, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    base = ws / "install"
    assert sorted(p.name for p in base.iterdir() if p.is_dir()) == sorted(RELAY_SIDE)
    # A plain install: the relay's Python is a copy, not a link into the sources.
    installed = list(base.glob("iq_relay/lib/python*/site-packages/iq_relay/nodes/relay.py"))
    assert len(installed) == 1 and not installed[0].is_symlink()
    return base


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short default graph run (the simulator and the relays on this host), recorded."""
    out = tmp_path_factory.mktemp("live")
    with own_domain() as env:
        done = subprocess.run([sys.executable, "-m", "iq_lab.graph", "--out", str(out), "--open-loop", "--source",
                               "SG", "--mf", "0.45", "--rf", "2", "--duration", "0.4"], capture_output=True,
                              text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert _trips(out / "bag"), "the live run should trip (an internal fault)"
    return out


def _dds_env(domain: str, peer: str) -> dict[str, str]:
    # UDP only (no shared memory: both namespaces see the same /dev/shm, and Fast DDS would take it), on the
    # subnet (the lab's default is LOCALHOST), the other end of the link named as a static peer (multicast
    # discovery over the veth alone was seen to work as well; the peer keeps it so where multicast is filtered).
    return {"ROS_DOMAIN_ID": domain, "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_STATIC_PEERS": peer, "PYTHONUNBUFFERED": "1"}


def _relay_host_cmd(link: HostLink, install: Path, env: dict[str, str], *argv: str) -> list[str]:
    """argv run in the namespace with the relay install's environment only (none of this session's)."""
    exports = " ".join(f"{k}={v}" for k, v in env.items())
    script = (f'export AMENT_PREFIX_PATH="{VENV}" PATH="{VENV}/bin:/usr/bin:/bin" {exports}; '
              f'unset PYTHONPATH CMAKE_PREFIX_PATH COLCON_PREFIX_PATH; source "{install}/local_setup.bash"; exec "$@"')
    return ["ip", "netns", "exec", link.ns, "env", "-i", f"HOME={os.environ.get('HOME', '/root')}",
            f"NUMBA_CACHE_DIR={os.environ.get('NUMBA_CACHE_DIR', '')}", "bash", "-c", script, "relay_host", *argv]


# The relay side of scripts/replay (iq_relay.replay), started on the relay host: the relays, the logger and
# the recorder as supervised processes, with the run's id and on the source's /clock (as run_in_own_domain).
CONSUMERS = """
import argparse, dataclasses, sys
from pathlib import Path
from iq_relay.launch import consumer_nodes, run
out, run_id = Path(sys.argv[1]), sys.argv[2]
nodes = consumer_nodes(argparse.Namespace(pacing="max", record=True), out, source="replay")
sys.exit(run([dataclasses.replace(n, params={**n.params, "run_id": run_id, "use_sim_time": True}) for n in nodes],
             False))
"""


def test_relays_on_a_host_without_the_simulator_decide_over_the_link_as_on_localhost(
        link: HostLink, relay_install: Path, live_run: Path, tmp_path: Path) -> None:
    import argparse

    from iq_common.runs import new_run_id
    from iq_relay.launch import NodeSpec, consumers

    with own_domain() as session_env:
        domain = session_env["ROS_DOMAIN_ID"]
        relay_env = _dds_env(domain, link.host_addr)
        # The relay host cannot import the plant or the lab, and has all it runs.
        for module, importable in (("grid_sim", False), ("iq_lab", False), ("iq_relay.nodes.relay", True),
                                   ("iq_relay.nodes.logger", True), ("iq_relay.nodes.recorder", True)):
            done = subprocess.run(_relay_host_cmd(link, relay_install, relay_env, "python", "-c", f"import {module}"),
                                  capture_output=True, text=True, timeout=60, cwd=tmp_path)
            assert (done.returncode == 0) == importable, (module, done.stderr[-1000:])
            if not importable:
                assert f"No module named '{module}'" in done.stderr

        run_id, out = new_run_id(), tmp_path / "relay_host"
        sent_before = link.host_bytes("tx")
        relays = subprocess.Popen(_relay_host_cmd(link, relay_install, relay_env, "python", "-c", CONSUMERS,
                                                  str(out), run_id),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        replay = NodeSpec("replay", "iq_relay.nodes.replay", params=dict(
            path=str(live_run / "bag"), pacing="max", rate=1.0, run_id=run_id, use_sim_time=True,
            lockstep_consumers=consumers(argparse.Namespace(record=True)), channel_map="", sample_rate_hz=5000.0,
            batch_samples=0))
        source = subprocess.Popen([sys.executable, "-m", replay.module, *replay.ros_args()],
                                  env={**session_env, **_dds_env(domain, link.ns_addr)},
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        try:
            relay_out, relay_err = relays.communicate(timeout=90)
            source_out, source_err = source.communicate(timeout=30)
        finally:
            for p in (relays, source):
                if p.poll() is None:
                    p.kill()
                    p.communicate()
    assert relays.returncode == 0, relay_err[-3000:]
    assert source.returncode == 0, source_err[-3000:]
    # The stream went through the link: more bytes than the bag's samples (0.4 s × 5 kHz × 6 × 8 bytes).
    sent = link.host_bytes("tx") - sent_before
    assert sent > 0.4 * 5000 * 6 * 8, sent
    # The same decisions as the live run's relays on this host, to the sample, and the same verdicts.
    assert _trips(out / "bag") == _trips(live_run / "bag")
    assert _verdicts(out) == _verdicts(live_run)
