"""Process runtime for the lab's nodes: init, one executor, own signal handling, clean shutdown.

rclpy 9.1.2's default SIGINT handler races with running callbacks (a Ctrl-C
then exits 1 most of the time), so rclpy is initialised with
SignalHandlerOptions.NO and SIGINT/SIGTERM only set a flag that the spin loop
reads between callbacks. One single-threaded executor serves every node of
the process (the MultiThreadedExecutor of this rclpy starves 1 ms timers when
a subscription shares it): rclpy's EventsExecutor by default, which dispatches
from a C++ event queue instead of rebuilding a Python wait set of every
entity on each wake-up; measured here it halves a relay's CPU at 1 kHz batches
(455 µs against 910 µs a batch). IQ_LAB_EXECUTOR=single selects the classic
SingleThreadedExecutor.

IQ_LAB_RT_PRIORITY=N (1-99) runs the process under SCHED_FIFO at priority N,
set before rclpy starts so that the middleware's threads inherit it: the way a
hardware-in-the-loop bench keeps a protection path's wake-ups on time when
the machine is busy (it needs CAP_SYS_NICE; without, a warning and normal
scheduling). Every lab process sleeps between messages, so a real-time
priority cannot starve the machine unless a callback loops.
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from iq_common.supervisor import DECLARED_EXIT_ENV

if TYPE_CHECKING:
    from iq_common.params import ParamSpec

__all__ = ["descriptor", "LabNode", "spin_until_done", "run_nodes", "EXIT_OK", "EXIT_INTERRUPTED", "EXIT_FAILED"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130  # shell convention for "ended by SIGINT", after a clean shutdown
DRAIN_S = 0.3  # at shutdown, callbacks already queued are served for this long before finish()
# Teardown (executor, nodes, rcl context) after every node has finished: bounded, see _teardown.
TEARDOWN_BOUND_S = 3.0


class LabNode(Protocol):
    """What the runtime asks of a node beyond rclpy's Node (both optional)."""

    def is_done(self) -> bool: ...

    def finish(self) -> None: ...


def descriptor(description: str, lo: float | None = None, hi: float | None = None,
               integer: bool = False) -> ParameterDescriptor:
    """A parameter descriptor with its allowed range (closed), as `ros2 param describe` shows it."""
    d = ParameterDescriptor(description=description)
    if lo is not None and hi is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def check_ranges(table: Sequence[ParamSpec], values: dict[str, tuple[str, Any]]) -> None:
    """Check values against the ranges their parameters declare, before a node is started.

    table: a node's parameters (iq_common.params). values: parameter name -> (the option the user gave
    it as, its value). ValueError naming the option, the range and the value: the one line a command
    line prints instead of a node's traceback later.
    """
    descriptors = {spec.name: spec.descriptor() for spec in table}
    for name, (option, value) in values.items():
        desc = descriptors[name]
        ranges = list(desc.floating_point_range) + list(desc.integer_range)
        if not ranges:
            continue
        lo, hi = ranges[0].from_value, ranges[0].to_value
        number = float(value)
        if not (lo <= number <= hi):  # NaN fails too
            raise ValueError(f"{option} must be in [{lo:g}, {hi:g}] ({desc.description}), got {value!r}")


def rt_priority(value: str | int) -> int:
    """An IQ_LAB_RT_PRIORITY value as a priority, 0 for off; ValueError with the allowed range otherwise."""
    if value in ("", "0", 0):
        return 0
    try:
        priority = int(value)
    except ValueError:
        priority = -1
    if not 1 <= priority <= 99:
        raise ValueError(f"IQ_LAB_RT_PRIORITY must be an integer in 1..99 (0 or empty: off), got {value!r}")
    return priority


def apply_rt_priority(value: str | None = None) -> int:
    """SCHED_FIFO at IQ_LAB_RT_PRIORITY (see the module docstring); returns the priority in effect (0: none)."""
    priority = rt_priority(os.environ.get("IQ_LAB_RT_PRIORITY", "") if value is None else value)
    if not priority:
        return 0
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        print(f"warning: IQ_LAB_RT_PRIORITY={priority} not applied ({exc}); normal scheduling", file=sys.stderr)
        return 0
    return priority


def make_executor() -> Any:
    """The process's one executor: rclpy's EventsExecutor, or with IQ_LAB_EXECUTOR=single the
    SingleThreadedExecutor (see the module docstring)."""
    choice = os.environ.get("IQ_LAB_EXECUTOR", "events")
    if choice not in ("events", "single"):
        raise ValueError(f"IQ_LAB_EXECUTOR must be 'events' or 'single', got {choice!r}")
    if choice == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def _is_done(node: Node) -> bool:
    probe = getattr(node, "is_done", None)
    return bool(probe()) if probe is not None else False


def spin_until_done(executor: SingleThreadedExecutor, nodes: Sequence[Node], stop: threading.Event,
                    *, any_done: bool = False, done_when: Sequence[str] | None = None) -> None:
    """Spin until `stop` is set or the nodes that can finish are done (all of them, or any).

    `done_when` names the nodes whose end ends the run (default: every node that has is_done()).
    """
    finishing = [n for n in nodes if getattr(n, "is_done", None) is not None
                 and (done_when is None or n.get_name() in done_when)]
    while not stop.is_set() and rclpy.ok():
        executor.spin_once(timeout_sec=0.05)
        if finishing:
            states = [_is_done(n) for n in finishing]
            if (any(states) if any_done else all(states)):
                return


def run_nodes(make_nodes: Callable[[], Sequence[Node]], argv: Sequence[str] | None = None,
              *, any_done: bool = False, done_when: Sequence[str] | None = None) -> int:
    """Run nodes in this process on one executor until done or interrupted; return the exit code."""
    apply_rt_priority()
    # A fatal signal (SIGSEGV, SIGABRT: the supervisor's last word to a node that does not stop) prints
    # every thread's Python stack to stderr first: a hang leaves its place in the log.
    faulthandler.enable(all_threads=True)
    rclpy.init(args=list(argv) if argv is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    interrupted = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        interrupted.set()
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    executor = make_executor()
    nodes: Sequence[Node] = []
    code = EXIT_OK
    try:
        nodes = make_nodes()
        for node in nodes:
            executor.add_node(node)
        # Everything built so far (modules, type support, compiled kernels, the nodes) lives as long as
        # the process: out of the collector's way, so that a full collection during the run walks only
        # what the run allocates and does not stall a callback for milliseconds.
        gc.freeze()
        spin_until_done(executor, nodes, stop, any_done=any_done, done_when=done_when)
    except Exception as exc:  # a node's failure ends the process with a clear message and code
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        if os.environ.get("IQ_LAB_TRACEBACK"):
            traceback.print_exc()
        code = EXIT_FAILED
    finally:
        # Drain: messages already delivered to this process (a recorder's last trips, a logger's last
        # events) are handled before the nodes finish, so nothing received is dropped at shutdown.
        drain_until = time.monotonic() + DRAIN_S
        while nodes and rclpy.ok() and time.monotonic() < drain_until:
            executor.spin_once(timeout_sec=0.02)
        for node in nodes:
            finish = getattr(node, "finish", None)
            if finish is not None:
                try:
                    finish()
                except Exception as exc:
                    print(f"error while finishing {node.get_name()}: {exc}", file=sys.stderr)
                    code = EXIT_FAILED
        # A node may end its process with a code of its own (e.g. replay of a damaged recording).
        code = max([code, *(int(getattr(node, "exit_code", 0)) for node in nodes)])
        if code == EXIT_OK and interrupted.is_set():
            code = EXIT_INTERRUPTED
        _declare_exit(code)
        _teardown(executor, nodes, code)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


def _declare_exit(code: int) -> None:
    """Tell the supervisor this process's code before the middleware's teardown (iq_common.supervisor:
    a crash in rcl/Fast DDS there, an abort the watchdog below cannot catch, then ends with it)."""
    path = os.environ.get(DECLARED_EXIT_ENV)
    if path:
        try:
            with open(path + ".tmp", "w") as f:
                f.write(str(code))
            os.replace(path + ".tmp", path)
        except OSError as exc:
            print(f"warning: cannot declare the exit code to the supervisor: {exc}", file=sys.stderr)


def _teardown(executor: Any, nodes: Sequence[Node], code: int, bound_s: float = TEARDOWN_BOUND_S) -> None:
    """Shut the executor, the nodes and the rcl context down; if that hangs, end the process anyway.

    Everything a run produces is written by then (the nodes' finish()), so what is left is the
    middleware's own teardown. In about one of six full test-suite runs (some hundreds of node
    processes each, on two busy cores) one relay process never came back from it and had to be killed by the supervisor, failing a run whose results were
    complete. A watchdog thread bounds it: past `bound_s` it prints every thread's stack (where the
    teardown hung) and exits with the run's own code.
    """
    done = threading.Event()

    def watchdog() -> None:
        if done.wait(bound_s):
            return
        print(f"warning: ROS teardown did not finish within {bound_s:g} s (every result is already written); "
              f"exiting with code {code}; where it hung:", file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(code)

    guard = threading.Thread(target=watchdog, name="teardown-watchdog", daemon=True)
    guard.start()
    try:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    finally:
        done.set()
        guard.join()
