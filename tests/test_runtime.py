"""iq_common.runtime's real-time option (IQ_LAB_RT_PRIORITY) and the hot-path logger."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from iq_common.runtime import apply_rt_priority


@pytest.mark.parametrize("value", ["-1", "100", "fifo", "2.5"])
def test_an_rt_priority_out_of_range_is_refused_with_the_range(value: str) -> None:
    with pytest.raises(ValueError, match="1..99"):
        apply_rt_priority(value)


def test_off_by_default_and_fifo_when_asked() -> None:
    assert apply_rt_priority("") == 0 and apply_rt_priority("0") == 0
    probe = ("import os; from iq_common.runtime import apply_rt_priority; p = apply_rt_priority(); "
             "print(p, os.sched_getscheduler(0) == os.SCHED_FIFO, os.sched_getparam(0).sched_priority)")
    out = subprocess.run([sys.executable, "-c", probe], env={**os.environ, "IQ_LAB_RT_PRIORITY": "7"},
                         capture_output=True, text=True, check=True)
    priority, fifo, param = out.stdout.split()
    if priority == "0":  # no CAP_SYS_NICE here: a warning, normal scheduling
        assert "not applied" in out.stderr and fifo == "False"
    else:
        assert (priority, fifo, param) == ("7", "True", "7")


def test_fast_logger_reaches_the_console_with_name_and_severity() -> None:
    probe = ("import rclpy; from iq_common.fastlog import FastLogger; rclpy.init(); "
             "n = rclpy.create_node('fastlog_probe'); log = FastLogger(n.get_logger()); "
             "log.info('trip AG at sample 5'); log.warning('blocked'); log.error('suppressed'); rclpy.shutdown()")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    lines = out.stderr.splitlines()
    assert any("[INFO]" in x and "[fastlog_probe]: trip AG at sample 5" in x for x in lines), out.stderr
    assert any("[WARN]" in x and "blocked" in x for x in lines) and any("[ERROR]" in x and "suppressed" in x
                                                                          for x in lines)


def test_a_hanging_ros_teardown_ends_the_process_with_the_runs_own_code_and_says_where() -> None:
    # Seen in CI: a relay's rclpy teardown never returned after its run was complete, the supervisor
    # killed it and the whole run failed. The teardown is bounded; past the bound the process leaves
    # with the code it would have had, and its stack says where it hung.
    probe = ("import time, rclpy; from iq_common import runtime\n"
             "class Stuck:\n"
             "    def shutdown(self):\n"
             "        time.sleep(60)\n"
             "rclpy.init()\n"
             "runtime._teardown(Stuck(), [], 130, bound_s=0.5)\n"
             "print('not reached')\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=30)
    assert out.returncode == 130, out.stderr
    assert "not reached" not in out.stdout
    assert "did not finish within 0.5 s" in out.stderr and "in shutdown" in out.stderr, out.stderr


def test_a_teardown_that_returns_is_not_cut_short() -> None:
    probe = ("import rclpy; from iq_common import runtime; from rclpy.executors import SingleThreadedExecutor\n"
             "rclpy.init(); n = rclpy.create_node('teardown_probe'); e = SingleThreadedExecutor(); e.add_node(n)\n"
             "runtime._teardown(e, [n], 0, bound_s=20.0); print('after', rclpy.ok())\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.split() == ["after", "False"], out.stderr


def test_the_supervisor_aborts_a_node_that_does_not_stop_so_that_its_stack_is_in_the_log(capfd) -> None:
    from iq_common.supervisor import ProcessSpec, supervise

    stuck = ("import faulthandler, signal, time; faulthandler.enable()\n"
             "for s in (signal.SIGINT, signal.SIGTERM):\n    signal.signal(s, signal.SIG_IGN)\n"
             "def waiting_forever():\n    time.sleep(60)\nprint('up', flush=True); waiting_forever()\n")
    code = supervise([ProcessSpec("stuck", [sys.executable, "-c", stuck], ends_run=False),
                      ProcessSpec("quick", [sys.executable, "-c", "import time; time.sleep(1.0)"])], grace_s=0.5)
    err = capfd.readouterr().err
    assert code != 0
    assert "stuck did not stop within 0.5 s; aborting it" in err
    assert "waiting_forever" in err, err  # the hung process's own stack, from faulthandler on SIGABRT


def test_a_node_that_dies_in_the_teardown_after_declaring_its_code_ends_with_that_code(capfd) -> None:
    """rcl/Fast DDS has aborted a relay in destroy_node after its results were written (the watchdog cannot
    act: the call holds the interpreter). Declared before the teardown, the code stands; undeclared, the
    abort is a failure as before."""
    from iq_common.runtime import _declare_exit
    from iq_common.supervisor import ProcessSpec, supervise

    crash = "import os, sys; from iq_common.runtime import _declare_exit; {}; os.abort()"
    declared = supervise([ProcessSpec("relay", [sys.executable, "-c", crash.format("_declare_exit(0)")])])
    assert declared == 0
    assert "relay died by signal 6 in the middleware's teardown, after finishing with exit code 0" in \
        capfd.readouterr().err
    assert supervise([ProcessSpec("relay", [sys.executable, "-c", crash.format("pass")])]) != 0
    assert supervise([ProcessSpec("relay", [sys.executable, "-c", crash.format("_declare_exit(1)")])]) == 1
    _declare_exit(0)  # outside a supervisor: nothing to tell, nothing written
