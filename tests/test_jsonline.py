"""Summaries of processes that share one standard output stay one record a line (iq_common.jsonline)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

_WRITER = """
import sys
from iq_common.jsonline import emit
for k in range(400):
    emit({"writer": int(sys.argv[1]), "k": k, "pad": "x" * 300})
"""


def test_unbuffered_processes_writing_to_one_pipe_never_share_a_line() -> None:
    # PYTHONUNBUFFERED=1 as the lab runs its nodes: print() would write the text and its newline apart.
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    read_end, write_end = os.pipe()
    writers = [subprocess.Popen([sys.executable, "-c", _WRITER, str(w)], stdout=write_end, env=env)
               for w in range(4)]
    os.close(write_end)
    with os.fdopen(read_end, "rb") as shared:
        out = shared.read()  # to the end: every writer has exited
    assert all(w.wait(timeout=60) == 0 for w in writers)
    records = [json.loads(line) for line in out.decode().splitlines()]
    for w in range(4):
        assert [r["k"] for r in records if r["writer"] == w] == list(range(400))
