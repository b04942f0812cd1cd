"""The one error hierarchy of the COMTRADE code: every failure to write or read a record is a ComtradeError."""

from __future__ import annotations

from pathlib import Path

__all__ = ["ComtradeError", "TruncatedComtradeError"]


class ComtradeError(Exception):
    """Base of every error raised by iq_relay.comtrade (bad path, malformed .cfg, unwritable data)."""


class TruncatedComtradeError(ComtradeError):
    """The .dat holds fewer whole samples than the .cfg announces, or ends inside a sample; the rest was read.

    Carries what was recovered so a caller can judge whether it is still
    useful: `samples_read` (complete samples) of `samples_expected`.
    """

    def __init__(self, path: Path, detail: str, *, samples_read: int, samples_expected: int) -> None:
        self.path = path
        self.detail = detail
        self.samples_read = samples_read
        self.samples_expected = samples_expected
        super().__init__(f"{path}: {detail}; {samples_read} of {samples_expected} samples read")
