"""Claiming a free ROS_DOMAIN_ID on this machine, so that concurrent runs never cross-talk.

A claim is an exclusive lock on a file per domain id, held for the life of the
process (released by the OS even if the process dies). Together with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST this isolates test sessions and runs
from each other. No ROS import: call it before rclpy is initialised.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from typing import IO

__all__ = ["claim_domain", "DomainClaim"]

# Fast DDS derives its ports from the domain id; 0-101 is the range where every
# participant index still gets valid ports on Linux (ROS 2 docs, "The ROS_DOMAIN_ID").
_FIRST, _LAST = 1, 101


class DomainClaim:
    def __init__(self, domain_id: int, handle: IO[str]) -> None:
        self.domain_id = domain_id
        self._handle = handle

    def release(self) -> None:
        self._handle.close()


def claim_domain(first: int = _FIRST, last: int = _LAST, *, export: bool = True) -> DomainClaim:
    """Lock the first free domain id in [first, last] and (by default) export it in os.environ."""
    lock_dir = os.path.join(tempfile.gettempdir(), "iq_relay_lab_domains")
    os.makedirs(lock_dir, exist_ok=True)
    for domain_id in range(first, last + 1):
        handle = open(os.path.join(lock_dir, f"{domain_id}.lock"), "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        handle.write(str(os.getpid()))
        handle.flush()
        if export:
            os.environ["ROS_DOMAIN_ID"] = str(domain_id)
            os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        return DomainClaim(domain_id, handle)
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {first}..{last}: every one is held by another run")
