"""One JSON line on standard output, written whole.

The supervisor's children share its standard output, and the lab runs them
with PYTHONUNBUFFERED=1, under which print() writes a text and its newline
as two system calls: two nodes ending together then put their summaries on
one line. emit() writes the record and its newline in a single write(2),
which a pipe keeps whole up to PIPE_BUF (4096 bytes on Linux, above every
summary the lab prints), so a reader can take each line as one record.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from typing import Any

__all__ = ["emit", "write_lines"]


def emit(record: Mapping[str, Any]) -> None:
    """Write `record` as one JSON line on standard output, after whatever was printed before it."""
    write_lines(json.dumps(record))


def write_lines(text: str) -> None:
    """Write `text` and a newline on standard output in one piece (a table no other node's line can split)."""
    sys.stdout.flush()
    data = (text + "\n").encode()
    while data:  # a regular file or a terminal may take it in parts; a pipe takes up to PIPE_BUF at once
        data = data[os.write(sys.stdout.fileno(), data):]
