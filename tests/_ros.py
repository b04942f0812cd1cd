"""In-process ROS helpers for tests: a node that collects messages, spun in a background thread."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile


class Spinner:
    """A context, one node and its executor spinning in a thread; `with Spinner("name") as s: ...`."""

    def __init__(self, name: str) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self.lock = threading.Lock()
        self.received: dict[str, list[Any]] = {}

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def collect(self, topic: str, msg_type: type, qos: QoSProfile | int = 100) -> list[Any]:
        bucket: list[Any] = self.received.setdefault(topic, [])

        def keep(msg: Any) -> None:
            with self.lock:
                bucket.append(msg)

        self.node.create_subscription(msg_type, topic, keep, qos)
        return bucket

    def wait_for(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if condition():
                    return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def __enter__(self) -> "Spinner":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def snapshot(items: Iterable[Any], lock: threading.Lock) -> list[Any]:
    with lock:
        return list(items)
