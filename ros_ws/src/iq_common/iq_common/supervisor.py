"""Starting and supervising node processes without launch files.

Each node runs in its own process; on SIGINT/SIGTERM the supervisor stops all
of them (with SIGTERM), waits for them to shut down cleanly (killing any that hang past
a grace period) and returns one exit code: 0 when every process ended with 0,
130 when the run was interrupted and every process shut down cleanly, else
the first failing code. No ROS import.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from iq_common.jsonline import emit

__all__ = ["ProcessSpec", "supervise", "interruptible"]

EXIT_INTERRUPTED = 130
ABORT_WAIT_S = 2.0  # after SIGABRT (stack dump), before SIGKILL
# A lab node writes its exit code to the file this names once its results are written, before the
# middleware's teardown (iq_common.runtime); a node that then dies in that teardown ended with it.
DECLARED_EXIT_ENV = "IQ_LAB_DECLARED_EXIT"


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    argv: Sequence[str]
    env: Mapping[str, str] = field(default_factory=dict)
    # The run ends when every process marked `ends_run` has ended; the others are then stopped.
    ends_run: bool = True
    # Restart the process when it dies during the run (a relay IED that reboots), instead of ending the run.
    respawn: bool = False


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM when the supervisor dies, however it dies (Linux
    prctl PR_SET_PDEATHSIG), so that no node outlives its run and talks into the next one."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


RESPAWN_NICE = 10  # a restarted node yields to the running ones (see _spawn)


def _spawn(spec: ProcessSpec, respawned: bool = False, declared: str = "") -> subprocess.Popen[bytes]:
    # Own process group: a Ctrl-C in the terminal reaches only the supervisor, which
    # then stops the children in order instead of all of them racing at once.
    # A restarted node starts niced: its start-up (about 2.5 s of CPU: imports, compiled kernels) took
    # its share of the two cores from the running relays, one of which then lagged 0.3 s behind the
    # stream (seen with the outage detection); niced, it runs on what they leave.
    linux = sys.platform.startswith("linux")

    def prepare() -> None:
        _die_with_parent()
        if respawned:
            os.nice(RESPAWN_NICE)

    env = {**os.environ, **spec.env, **({DECLARED_EXIT_ENV: declared} if declared else {})}
    return subprocess.Popen(list(spec.argv), env=env, start_new_session=True, preexec_fn=prepare if linux else None)


def _declared(path: str) -> int | None:
    try:
        with open(path) as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


def _cpu_s(pid: int) -> float | None:
    """User + system CPU time of a live process, from /proc (Linux)."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def supervise(specs: Sequence[ProcessSpec], *, grace_s: float = 10.0, poll_s: float = 0.05,
              report_cpu: bool = False) -> int:
    """Run the processes; with report_cpu, print one JSON line per process with its CPU use at the end."""
    interrupted = False
    cpu: dict[str, float] = {}
    restarts: dict[str, int] = {}

    def on_signal(signum: int, _frame: object) -> None:
        nonlocal interrupted
        interrupted = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    procs: dict[str, subprocess.Popen[bytes]] = {}
    declared_dir = tempfile.TemporaryDirectory(prefix="iq_lab_exit_")
    declared = {spec.name: os.path.join(declared_dir.name, f"{k}.code") for k, spec in enumerate(specs)}
    try:
        for spec in specs:
            procs[spec.name] = _spawn(spec, declared=declared[spec.name])
        enders = [spec.name for spec in specs if spec.ends_run]
        started = time.monotonic()
        polls = 0
        by_name = {spec.name: spec for spec in specs}
        while not interrupted and any(procs[n].poll() is None for n in enders):
            polls += 1
            for n, p in list(procs.items()):
                if by_name[n].respawn and p.poll() is not None:
                    print(f"supervisor: {n} ended with exit code {p.returncode}; restarting it", file=sys.stderr,
                          flush=True)
                    with contextlib.suppress(OSError):
                        os.remove(declared[n])  # the new process declares its own
                    procs[n] = _spawn(by_name[n], respawned=True, declared=declared[n])
                    restarts[n] = restarts.get(n, 0) + 1
            if report_cpu and polls % 20 == 0:  # about once a second: the last reading before each ends
                for n, p in procs.items():
                    used = _cpu_s(p.pid)
                    if used is not None:
                        cpu[n] = used
            failed = [n for n, p in procs.items() if p.poll() is not None and _code(n, p, declared[n]) != 0]
            if failed:
                print(f"supervisor: {failed[0]} exited with {procs[failed[0]].returncode}; stopping the others",
                      file=sys.stderr)
                break
            time.sleep(poll_s)
        wall_s = time.monotonic() - started
        _stop_all(procs, grace_s)
        if report_cpu:
            for n in procs:
                used = cpu.get(n, 0.0)
                emit({"node": n, "cpu_s": round(used, 2), "wall_s": round(wall_s, 2),
                      "cpu_pct_of_one_core": round(100.0 * used / wall_s, 1)})
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if restarts:
        emit({"supervisor_restarts": restarts})
    codes = {n: _code(n, p, declared[n], say=True) for n, p in procs.items()}
    declared_dir.cleanup()
    bad = {n: c for n, c in codes.items() if c not in (0, EXIT_INTERRUPTED, -signal.SIGTERM)}
    if bad:
        for n, c in bad.items():
            print(f"supervisor: {n} ended with exit code {c}", file=sys.stderr)
        return next(iter(bad.values())) if next(iter(bad.values())) > 0 else 1
    return EXIT_INTERRUPTED if interrupted else 0


def _code(name: str, proc: subprocess.Popen[bytes], declared: str, say: bool = False) -> int:
    """A process's exit code; a lab node that died by a signal after declaring its code (its results
    written, only the middleware's teardown left: a crash or hang in rcl/Fast DDS there, seen about once in
    a full test run) ended with the code it declared."""
    code = proc.returncode
    assert code is not None
    if code < 0 and code != -signal.SIGTERM:
        mine = _declared(declared)
        if mine is not None:
            if say:
                print(f"supervisor: {name} died by signal {-code} in the middleware's teardown, after finishing "
                      f"with exit code {mine}: taking {mine}", file=sys.stderr, flush=True)
            return mine
    return code


def interruptible(label: str, main: Callable[[], int]) -> int:
    """main(), and on a Ctrl-C before it has its own handling (imports, argument checks) one line and
    exit code 130 instead of a KeyboardInterrupt traceback."""
    try:
        return main()
    except KeyboardInterrupt:
        print(f"{label}: interrupted", file=sys.stderr, flush=True)
        sys.stdout.flush()
        # At once: an interrupt inside a C extension's import (numba, rclpy: the first ~0.3 s) left the
        # interpreter to end by re-raising SIGINT (exit -2) after this returned. Nothing has started that
        # needs a shutdown (the node processes and rclpy have handlers of their own by then).
        os._exit(EXIT_INTERRUPTED)


def _stop_all(procs: Mapping[str, subprocess.Popen[bytes]], grace_s: float) -> None:
    # SIGTERM, not SIGINT: a node past its start handles both alike (iq_common.runtime: a clean shutdown,
    # everything written), while one still importing its modules ends at once and silently on SIGTERM,
    # where SIGINT gave a KeyboardInterrupt traceback from each (a Ctrl-C in the first seconds of a run).
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for name, proc in procs.items():
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            # SIGABRT first: a lab node prints every thread's stack on it (iq_common.runtime enables
            # faulthandler), so the log says where it hung; then SIGKILL.
            print(f"supervisor: {name} did not stop within {grace_s} s; aborting it", file=sys.stderr, flush=True)
            proc.send_signal(signal.SIGABRT)
            try:
                proc.wait(timeout=ABORT_WAIT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
