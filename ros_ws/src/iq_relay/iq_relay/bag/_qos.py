"""Offered QoS profiles in rosbag2's YAML layout (metadata version 9, Jazzy and later).

rosbag2_storage (qos.cpp) writes one mapping per publisher: history, depth,
reliability, durability, deadline, lifespan, liveliness,
liveliness_lease_duration, avoid_ros_namespace_conventions; policies as the
rmw policy strings ("keep_last", "reliable", "transient_local", "unknown"),
durations as {sec, nsec}. The MCAP channel metadata `offered_qos_profiles`
holds that list as a YAML string; metadata.yaml holds it as a YAML sequence.
Profiles are read by attribute (rclpy's QoSProfile fits), so no ROS import.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol

import yaml

__all__ = ["QoSLike", "offered_qos_yaml"]

NS_PER_S = 1_000_000_000


class _Policy(Protocol):
    @property
    def name(self) -> str: ...


class _Duration(Protocol):
    @property
    def nanoseconds(self) -> int: ...


class QoSLike(Protocol):
    """What is read of a QoS profile; rclpy.qos.QoSProfile has it."""

    @property
    def history(self) -> _Policy: ...
    @property
    def depth(self) -> int: ...
    @property
    def reliability(self) -> _Policy: ...
    @property
    def durability(self) -> _Policy: ...
    @property
    def deadline(self) -> _Duration: ...
    @property
    def lifespan(self) -> _Duration: ...
    @property
    def liveliness(self) -> _Policy: ...
    @property
    def liveliness_lease_duration(self) -> _Duration: ...
    @property
    def avoid_ros_namespace_conventions(self) -> bool: ...


def _duration(d: _Duration) -> dict[str, int]:
    return {"sec": d.nanoseconds // NS_PER_S, "nsec": d.nanoseconds % NS_PER_S}


def _profile(q: QoSLike) -> dict[str, Any]:
    # rclpy's policy enum names, lower-cased, are the rmw policy strings rosbag2 writes.
    return {
        "history": q.history.name.lower(),
        "depth": int(q.depth),
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": _duration(q.deadline),
        "lifespan": _duration(q.lifespan),
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def offered_qos_yaml(profiles: Iterable[QoSLike]) -> str:
    """The publishers' offered QoS as the `offered_qos_profiles` YAML string of rosbag2's MCAP channels."""
    return str(yaml.safe_dump([_profile(q) for q in profiles], sort_keys=False, default_flow_style=False))
