"""The foundation's main job: a SampledValues publisher and a monitor, each its own process."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from grid_sim.domains import claim_domain
from grid_sim.supervisor import python_module, supervise


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/run", description=__doc__)
    parser.add_argument("--batches", type=int, default=1000, help="1 ms batches to send (default 1000)")
    args = parser.parse_args(argv)
    claim = None if "ROS_DOMAIN_ID" in os.environ else claim_domain()
    print(f"run: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}", file=sys.stderr)
    try:
        return supervise([
            python_module("sv_monitor", "iq_relay.sv_monitor", "--expect", str(args.batches), "--idle-timeout", "5"),
            python_module("sv_smoke_publisher", "grid_sim.sv_smoke", "--batches", str(args.batches)),
        ])
    finally:
        if claim is not None:
            claim.release()


if __name__ == "__main__":
    sys.exit(main())
