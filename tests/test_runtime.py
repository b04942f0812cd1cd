"""grid_sim.runtime's real-time option (IQ_LAB_RT_PRIORITY) and the hot-path logger."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from grid_sim.runtime import apply_rt_priority


@pytest.mark.parametrize("value", ["-1", "100", "fifo", "2.5"])
def test_an_rt_priority_out_of_range_is_refused_with_the_range(value: str) -> None:
    with pytest.raises(ValueError, match="1..99"):
        apply_rt_priority(value)


def test_off_by_default_and_fifo_when_asked() -> None:
    assert apply_rt_priority("") == 0 and apply_rt_priority("0") == 0
    probe = ("import os; from grid_sim.runtime import apply_rt_priority; p = apply_rt_priority(); "
             "print(p, os.sched_getscheduler(0) == os.SCHED_FIFO, os.sched_getparam(0).sched_priority)")
    out = subprocess.run([sys.executable, "-c", probe], env={**os.environ, "IQ_LAB_RT_PRIORITY": "7"},
                         capture_output=True, text=True, check=True)
    priority, fifo, param = out.stdout.split()
    if priority == "0":  # no CAP_SYS_NICE here: a warning, normal scheduling
        assert "not applied" in out.stderr and fifo == "False"
    else:
        assert (priority, fifo, param) == ("7", "True", "7")


def test_fast_logger_reaches_the_console_with_name_and_severity() -> None:
    probe = ("import rclpy; from grid_sim.fastlog import FastLogger; rclpy.init(); "
             "n = rclpy.create_node('fastlog_probe'); log = FastLogger(n.get_logger()); "
             "log.info('trip AG at sample 5'); log.warning('blocked'); log.error('suppressed'); rclpy.shutdown()")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    lines = out.stderr.splitlines()
    assert any("[INFO]" in x and "[fastlog_probe]: trip AG at sample 5" in x for x in lines), out.stderr
    assert any("[WARN]" in x and "blocked" in x for x in lines) and any("[ERROR]" in x and "suppressed" in x
                                                                          for x in lines)
