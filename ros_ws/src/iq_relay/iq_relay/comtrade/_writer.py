"""Writing a record: channels in, .cfg + .dat out."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._cfg import DATA_FORMATS, REVISIONS, AnalogInfo, Config, StatusInfo, format_cfg
from ._dat import Scaling, choose_scaling, encode_dat
from ._errors import ComtradeError

__all__ = ["AnalogChannel", "StatusChannel", "write_comtrade"]

NAME_MAX = 64  # clause 7.4.3 / 7.4.4: ch_id is at most 64 characters
TIMESTAMP_MAX = 0xFFFFFFFE  # clause 8.4.2: u32 timestamps, 0xFFFFFFFF meaning "none"
NOMINAL_F_HZ = 50.0  # SPEC §1: the lab's system frequency, the cfg's lf unless told otherwise


@dataclass(frozen=True)
class AnalogChannel:
    name: str
    phase: str
    unit: str
    values: np.ndarray  # primary values, one per sample; NaN for a missing sample
    ccbm: str = ""


@dataclass(frozen=True)
class StatusChannel:
    name: str
    values: np.ndarray  # bool, one per sample
    phase: str = ""
    ccbm: str = ""


def _check_text(what: str, text: str, limit: int | None = None) -> None:
    # Fields are comma-separated with no quoting (clause 7.3), and the files are ASCII text.
    if "," in text or not text.isascii() or any(c in text for c in "\r\n"):
        raise ComtradeError(f"{what} {text!r}: COMTRADE fields must be ASCII without commas or line breaks")
    if limit is not None and len(text) > limit:
        raise ComtradeError(f"{what} {text!r} is longer than {limit} characters")


def _timemult(n: int, sample_rate_hz: float) -> float:
    """1 (µs timestamps) unless the record outlasts the u32 field (71.6 min), then the next power of ten."""
    last_us = (n - 1) * 1e6 / sample_rate_hz if n else 0.0
    return float(10 ** max(0, math.ceil(math.log10(last_us / TIMESTAMP_MAX)))) if last_us > TIMESTAMP_MAX else 1.0


def _write_atomic(path: Path, content: bytes) -> None:
    # A reader never sees half a file: the new file replaces the old one whole.
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_bytes(content)
    os.replace(temporary, path)


def write_comtrade(path_stem: str | os.PathLike[str], *, station: str, device: str, t0_ns: int,
                   sample_rate_hz: float, analog: Sequence[AnalogChannel], status: Sequence[StatusChannel] = (),
                   revision: int = 1999, data_format: str = "ASCII", f_hz: float = NOMINAL_F_HZ,
                   trigger_ns: int | None = None) -> tuple[Path, Path]:
    """Write PATH_STEM.cfg and PATH_STEM.dat; returns their paths.

    t0_ns: the first sample's time, ns since the Unix epoch (UTC), written to
    the µs (clause 7.4.7) with time_code 0 (UTC) in 2013. trigger_ns: the
    trigger time (default t0_ns). Analog values are scaled per channel as the
    _dat module describes; status values are written as 0/1.
    """
    data_format = data_format.upper()
    if revision not in REVISIONS:
        raise ComtradeError(f"revision {revision!r} is not written; choose one of {REVISIONS}")
    if data_format not in DATA_FORMATS[revision]:
        raise ComtradeError(f"data format {data_format!r} is not part of revision {revision}; "
                            f"choose one of {DATA_FORMATS[revision]}")
    if not (sample_rate_hz > 0.0 and math.isfinite(sample_rate_hz)):
        raise ComtradeError(f"sample_rate_hz must be a positive finite number, got {sample_rate_hz!r}")
    if not analog and not status:
        raise ComtradeError("a record needs at least one channel")
    _check_text("station", station)
    _check_text("device", device)
    channels: list[AnalogChannel | StatusChannel] = [*analog, *status]
    for c in channels:
        _check_text("channel name", c.name, NAME_MAX)
        _check_text(f"channel {c.name!r} phase/ccbm", c.phase + c.ccbm)
    for c in analog:
        _check_text(f"channel {c.name!r} unit", c.unit)
    lengths = {len(c.values) for c in channels}
    if len(lengths) != 1:
        raise ComtradeError(f"channels differ in length ({sorted(lengths)}); each needs one value per sample")
    (n,) = lengths
    scaled = [choose_scaling(c.values, data_format) for c in analog]
    raw = np.column_stack([s.raw for s in scaled]) if scaled else np.zeros((n, 0))
    states = np.column_stack([np.asarray(c.values, dtype=bool) for c in status]) if status else np.zeros((n, 0), bool)
    timemult = _timemult(n, sample_rate_hz)
    timestamps = np.rint(np.arange(n) * (1e6 / (sample_rate_hz * timemult)))

    def info(c: AnalogChannel, s: Scaling) -> AnalogInfo:
        finite = s.raw[np.isfinite(s.raw)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
        return AnalogInfo(name=c.name, phase=c.phase, ccbm=c.ccbm, unit=c.unit, a=s.a, b=s.b, skew_s=0.0,
                          min_raw=lo, max_raw=hi)

    cfg = Config(station=station, device=device, revision=revision,
                 analog=tuple(info(c, s) for c, s in zip(analog, scaled)),
                 status=tuple(StatusInfo(name=c.name, phase=c.phase, ccbm=c.ccbm) for c in status),
                 f_hz=f_hz, sample_rate_hz=sample_rate_hz, n_samples=n, start_ns=int(t0_ns),
                 trigger_ns=int(t0_ns if trigger_ns is None else trigger_ns), data_format=data_format,
                 timemult=timemult)
    stem = Path(path_stem)
    cfg_path, dat_path = stem.with_name(stem.name + ".cfg"), stem.with_name(stem.name + ".dat")
    try:
        # .dat first: a .cfg on disk always describes a complete .dat next to it.
        _write_atomic(dat_path, encode_dat(data_format, revision, timestamps, raw, states))
        _write_atomic(cfg_path, format_cfg(cfg).encode("ascii"))
    except OSError as exc:
        raise ComtradeError(f"cannot write {stem}.cfg/.dat: {exc}") from exc
    return cfg_path, dat_path
