"""Starting the lab's node processes from tests, in the test session's environment."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from iq_common.domains import claim_domain

T = TypeVar("T")


def start(module: str, *args: str, env: Mapping[str, str] | None = None) -> subprocess.Popen[str]:
    """Start `python -m module args` with the session's environment (its ROS domain) plus `env`."""
    return subprocess.Popen([sys.executable, "-m", module, *args], env={**os.environ, **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"{proc.args} did not end within {timeout_s} s\nstdout:\n{out}\nstderr:\n{err}") from None
    return proc.returncode, out, err


@contextmanager
def own_domain() -> Iterator[dict[str, str]]:
    """A ROS domain of its own for one graph run: nothing of an earlier run can talk into it."""
    claim = claim_domain(export=False)
    try:
        yield {**os.environ, "ROS_DOMAIN_ID": str(claim.domain_id)}
    finally:
        claim.release()


def run_on_own_domain(argv: Sequence[str], timeout_s: float = 240.0) -> subprocess.CompletedProcess[str]:
    with own_domain() as env:
        return subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout_s, env=env)


def last_json(stdout: str) -> dict:
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    assert lines, f"no JSON line in output:\n{stdout}"
    return json.loads(lines[-1])


def run_all(procs: Sequence[subprocess.Popen[str]], timeout_s: float = 60.0) -> list[tuple[int, str, str]]:
    return [finish(p, timeout_s) for p in procs]


def bag_trips(bag: "os.PathLike[str] | str") -> list[tuple]:
    """The trips recorded in a bag, sorted: (relay_id, element, criterion, sample, loops, operate)."""
    from iq_relay.bag import decode_message, read_bag

    out = []
    for r in read_bag(bag, on_damage=lambda exc: None):
        if r.topic == "/relays/trips":
            t = decode_message(r)
            out.append((t.relay_id, t.element, t.criterion, t.sample, tuple(t.loops), t.operate))
    return sorted(out)


def ip(*args: str) -> subprocess.CompletedProcess[str]:
    """`ip ARGS`, its output captured."""
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)


def netns_up(made: "T") -> Iterator["T"]:
    """A fixture's body for a network namespace setup `made` (with .up(), .down() and .ns): skipped where
    `ip netns add` is not permitted; up for the test, down after it, and the namespace gone."""
    import pytest

    probe = ip("netns", "add", f"iqprobe{os.getpid()}")
    if probe.returncode != 0:
        pytest.skip(f"ip netns is not permitted here: {probe.stderr.strip()}")
    ip("netns", "del", f"iqprobe{os.getpid()}")
    try:
        made.up()
        yield made
    finally:
        made.down()
    assert made.ns not in ip("netns", "list").stdout


class HostLink:
    """A network namespace (a second host) joined to the root namespace by a veth pair, both ends up, with a
    /30 of the private range on it; the names carry the pid, so two test sessions at once do not meet
    (interface names are at most 15 characters)."""

    def __init__(self, name: str, subnet: int) -> None:
        pid = os.getpid()
        self.ns, self.host_if, self.ns_if = f"iq{name}{pid}", f"iqh{name[0]}{pid}", f"iq{name[0]}{pid}"
        n = pid % 250 + 1
        self.host_addr, self.ns_addr = f"10.{subnet}.{n}.1", f"10.{subnet}.{n}.2"

    def up(self) -> None:
        steps = [("netns", "add", self.ns),
                 ("link", "add", self.host_if, "type", "veth", "peer", "name", self.ns_if),
                 ("link", "set", self.ns_if, "netns", self.ns),
                 ("addr", "add", f"{self.host_addr}/30", "dev", self.host_if),
                 ("link", "set", self.host_if, "up"),
                 ("-n", self.ns, "addr", "add", f"{self.ns_addr}/30", "dev", self.ns_if),
                 ("-n", self.ns, "link", "set", self.ns_if, "up"),
                 ("-n", self.ns, "link", "set", "lo", "up"),
                 # Multicast (DDS discovery, 239.255.0.1) leaves the namespace by the link.
                 ("-n", self.ns, "route", "add", "224.0.0.0/4", "dev", self.ns_if)]
        for step in steps:
            done = ip(*step)
            assert done.returncode == 0, f"ip {' '.join(step)}: {done.stderr.strip()}"

    def down(self) -> None:
        ip("link", "del", self.host_if)  # deletes both ends
        ip("netns", "del", self.ns)

    def host_bytes(self, direction: str) -> int:
        """Bytes the root namespace's end has sent ("tx") or received ("rx")."""
        return int(Path(f"/sys/class/net/{self.host_if}/statistics/{direction}_bytes").read_text())
