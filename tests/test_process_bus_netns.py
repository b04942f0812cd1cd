"""The process bus between two hosts (issue 15.7): the merging unit in the root network namespace, the IED in a
namespace of its own, joined by a veth pair.

The "merging unit" side runs grid_sim (its breaker listening for GOOSE on its end of the link), the
sv_publisher, the comparison logger and the recorder; the "IED" side runs the sv_subscriber, the
quadrilateral and the goose_publisher. SV frames and GOOSE cross the veth as raw Ethernet frames; the ROS
graph (the clock, the ground truth, trips and states for the logger) crosses it over Fast DDS on UDP, as
in tests/test_relay_host.py. The relay decides the internal fault, its GOOSE trip opens the breaker, and
the relay's decision is the one it makes on the loopback bus.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from _procs import HostLink, bag_trips, netns_up, own_domain

pytestmark = [pytest.mark.ros, pytest.mark.slow]

IED_SIDE = ("iq_relay.nodes.sv_subscriber", "iq_relay.nodes.relay", "iq_relay.nodes.goose_publisher")


@pytest.fixture
def bus() -> Iterator[HostLink]:
    yield from netns_up(HostLink("ied", 232))  # the root namespace is the merging unit


def _dds(domain: str, peer: str) -> dict[str, str]:
    return {"ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
            "ROS_STATIC_PEERS": peer}


def test_merging_unit_and_ied_on_two_hosts_close_the_loop_over_the_wire(bus: HostLink, tmp_path: Path) -> None:
    from iq_common.runs import new_run_id
    from iq_lab.graph import build_parser, default_graph, set_process_bus_args
    from iq_relay.launch import specs_to_json
    from iq_relay.settings_file import DEFAULT_RELAYS_FILE, load_relays

    doc = yaml.safe_load(DEFAULT_RELAYS_FILE.read_text())
    relays_file = tmp_path / "quad.yaml"
    relays_file.write_text(yaml.safe_dump({"quad": doc["quad"]}))
    parser = build_parser()
    args = parser.parse_args(["--process-bus", "x", "--source", "SG", "--mf", "0.5", "--rf", "0", "--duration", "3",
                              "--relays", str(relays_file)])
    set_process_bus_args(args, parser)
    out = tmp_path / "run"
    out.mkdir()
    run_id = new_run_id()
    nodes = [dataclasses.replace(n, params={**n.params, "run_id": run_id, "use_sim_time": True})
             for n in default_graph(args, out, load_relays(relays_file, args.sample_rate))]
    ied, mu = [], []
    for n in nodes:
        side = n.module in IED_SIDE
        params = dict(n.params)
        for key in ("interface", "goose_interface"):
            if params.get(key) == "x":
                params[key] = bus.ns_if if side else bus.host_if
        # The IED side runs until it is stopped: its input node stands for its end (run() ends with such nodes).
        ends = n.ends_run or n.module == "iq_relay.nodes.sv_subscriber"
        (ied if side else mu).append(dataclasses.replace(n, params=params, ends_run=ends))
    with own_domain() as env:
        domain = env["ROS_DOMAIN_ID"]
        ied_env = {**env, **_dds(domain, bus.host_addr)}
        mu_env = {**env, **_dds(domain, bus.ns_addr)}
        received_before = bus.host_bytes("rx")
        ied_proc = subprocess.Popen(["ip", "netns", "exec", bus.ns, sys.executable, "-m", "iq_relay.launch",
                                     specs_to_json(ied)],
                                    env=ied_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            done = subprocess.run([sys.executable, "-m", "iq_relay.launch", specs_to_json(mu)], env=mu_env,
                                  capture_output=True, text=True, timeout=100)
        finally:
            ied_proc.terminate()
            ied_out, ied_err = ied_proc.communicate(timeout=60)
    assert done.returncode == 0, done.stderr[-2000:] + "\nIED side:\n" + ied_err[-3000:]
    # The GOOSE came back over the link (the MU end received more than DDS alone would send: SV is outbound).
    assert bus.host_bytes("rx") > received_before
    stream = next(json.loads(line)["sv_subscriber"] for line in ied_out.splitlines()
                  if line.startswith('{"sv_subscriber"'))
    assert stream["asdus"] == 12000 and stream["gaps"] == stream["duplicates"] == 0, (stream, ied_err[-2000:])
    rows = {(r["element"]): (r["expected"], r["verdict"]) for r in csv.DictReader((out / "comparison.csv").open())}
    assert rows["quad.zone1"] == ("internal", "correct trip")

    from iq_msgs.msg import FaultEvent
    from iq_relay.bag import decode_message, read_bag

    events = [(m.event, m.relay_id) for m in (decode_message(r) for r in read_bag(out / "bag")
                                              if r.topic == "/grid_sim/fault_events")]
    assert (FaultEvent.EVENT_TRIP_COMMAND, "quad") in events  # by GOOSE: the breaker takes no ROS trip here
    assert any(e == FaultEvent.EVENT_BREAKER_OPEN for e, _ in events)
    # The first decision is the one the element makes on the simulated stream itself (offline, same rate).
    from grid_sim.emt import Scenario, simulate
    from iq_relay.channel import RelayChannel
    from iq_relay.stream import SampleBatch

    record = simulate(Scenario(source="SG", fault_type="ABCG", m_f=0.5, r_f_ohm=0.0, duration_s=3.0,
                               sample_rate_hz=4000.0))
    offline = RelayChannel("quad", load_relays(relays_file, 4000.0)[0].params, fs_hz=4000.0).feed(
        SampleBatch("x", 1, 0, 4000.0, 0, 0, record.v, record.i))
    expected = min(d.sample for d in offline.decisions if d.event.operate and d.event.element == "quad.zone1")
    first = bag_trips(out / "bag")[0]
    assert (first[0], first[1], first[3]) == ("quad", "quad.zone1", expected)
