"""The .dat file of IEEE C37.111-1999 and -2013: sample layout, scaling, encoding and tolerant decoding.

Each sample is: sample number, timestamp, one value per analog channel, then
the status channels (clause 8). Binary files are little-endian (clause 8.4):
u32 number, u32 timestamp, the analog values as int16 (BINARY), int32
(BINARY32) or float32 (FLOAT32), then the status channels packed 16 to a
u16 word, channel 1 in the least significant bit.

Scaling (the cfg's a, b: value = a·raw + b) for the integer formats uses the
full symmetric raw range of each channel: b is the middle of the channel's
values, a = (max − min) / (2·RAW_MAX), so the round-trip error of a value is
at most a/2 (half an LSB) plus the float64 rounding of a·raw + b. FLOAT32
stores the values themselves (a = 1, b = 0): error ≤ half a float32 ulp,
|x|·2⁻²⁴.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RAW_MAX", "Scaling", "choose_scaling", "row_dtype", "encode_dat", "decode_dat", "DecodedDat"]

# Largest |raw| of each integer format. Binary: the most negative value of the
# signed type marks a missing sample (clause 8.4.2: 0x8000 for 16 bits, 0x80000000
# for 32 bits), so the symmetric range stops one above it. ASCII 1999: 99999 marks a
# missing value, so ±99998 is the widest symmetric range both revisions read as integers.
RAW_MAX = {"ASCII": 99_998, "BINARY": 32_767, "BINARY32": 2**31 - 1}
_RAW_TYPE = {"BINARY": "<i2", "BINARY32": "<i4", "FLOAT32": "<f4"}
_MISSING_BINARY = {"BINARY": -(2**15), "BINARY32": -(2**31)}
# Clause 8.3: an ASCII missing value is 99999 in 1999 and an empty field in 2013.
_MISSING_ASCII = {1999: "99999", 2013: ""}
_STATUS_PER_WORD = 16


@dataclass(frozen=True)
class Scaling:
    a: float
    b: float
    raw: np.ndarray  # the file's values: integers, or float32 for FLOAT32; NaN where a value is missing


def choose_scaling(values: np.ndarray, data_format: str) -> Scaling:
    """a, b and the raw values of one channel (see the module docstring for the error bound)."""
    x = np.asarray(values, dtype=np.float64)
    if data_format == "FLOAT32":
        return Scaling(1.0, 0.0, x.astype(np.float32))
    finite = x[np.isfinite(x)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
    b = 0.5 * (lo + hi)
    # A constant channel is b exactly with raw 0; any a > 0 then serves, 1 keeps the cfg readable.
    a = (hi - lo) / (2.0 * RAW_MAX[data_format]) if hi > lo else 1.0
    raw = np.clip(np.rint((x - b) / a), -RAW_MAX[data_format], RAW_MAX[data_format])
    return Scaling(a, b, raw)


def row_dtype(data_format: str, n_analog: int, n_status: int) -> np.dtype:
    words = math.ceil(n_status / _STATUS_PER_WORD)
    return np.dtype([("n", "<u4"), ("t", "<u4"), ("analog", _RAW_TYPE[data_format], (n_analog,)),
                     ("status", "<u2", (words,))])


def _pack_status(status: np.ndarray) -> np.ndarray:
    n, n_status = status.shape
    words = np.zeros((n, math.ceil(n_status / _STATUS_PER_WORD)), dtype=np.uint16)
    for k in range(n_status):
        words[:, k // _STATUS_PER_WORD] |= status[:, k].astype(np.uint16) << (k % _STATUS_PER_WORD)
    return words


def _unpack_status(words: np.ndarray, n_status: int) -> np.ndarray:
    k = np.arange(n_status)
    return ((words[:, k // _STATUS_PER_WORD] >> (k % _STATUS_PER_WORD)) & 1).astype(bool)


def _encode_ascii(revision: int, timestamps: np.ndarray, raw: np.ndarray, status: np.ndarray,
                  missing: np.ndarray) -> bytes:
    n, n_analog = raw.shape
    table = np.column_stack([np.arange(1, n + 1), timestamps, np.where(missing, 0, raw), status]).astype(np.int64)
    row = ",".join(["%d"] * table.shape[1])
    lines = [row % values for values in map(tuple, table.tolist())]
    for k in np.flatnonzero(missing.any(axis=1)):  # rare (recorder losses): those rows are rebuilt as text
        fields = lines[k].split(",")
        for j in np.flatnonzero(missing[k]):
            fields[2 + j] = _MISSING_ASCII[revision]
        lines[k] = ",".join(fields)
    return ("\r\n".join(lines) + "\r\n").encode("ascii") if lines else b""


def encode_dat(data_format: str, revision: int, timestamps: np.ndarray, raw: np.ndarray,
               status: np.ndarray) -> bytes:
    """The .dat bytes; raw (n, n_analog) from choose_scaling, status (n, n_status) bool."""
    n = raw.shape[0]
    missing = ~np.isfinite(raw)
    if data_format == "ASCII":
        return _encode_ascii(revision, timestamps, raw, status, missing)
    rows = np.zeros(n, dtype=row_dtype(data_format, raw.shape[1], status.shape[1]))
    rows["n"] = np.arange(1, n + 1)
    rows["t"] = timestamps
    if data_format == "FLOAT32":
        rows["analog"] = raw  # NaN stays NaN: C37.111-2013 gives float32 no other missing code
    else:
        rows["analog"] = np.where(missing, _MISSING_BINARY[data_format], np.nan_to_num(raw))
    rows["status"] = _pack_status(status)
    return rows.tobytes()


@dataclass(frozen=True)
class DecodedDat:
    raw: np.ndarray  # (n, n_analog) float64, NaN where missing
    status: np.ndarray  # (n, n_status) bool
    problem: str | None  # why fewer samples than expected were read


def _decode_binary(data: bytes, data_format: str, n_analog: int, n_status: int, n_expected: int) -> DecodedDat:
    dtype = row_dtype(data_format, n_analog, n_status)
    n_whole = len(data) // dtype.itemsize
    n = min(n_whole, n_expected)
    rows = np.frombuffer(data, dtype=dtype, count=n)
    raw = rows["analog"].astype(np.float64)
    if data_format in _MISSING_BINARY:
        raw[rows["analog"] == _MISSING_BINARY[data_format]] = np.nan
    problem = None
    if n < n_expected:
        cut = len(data) - n_whole * dtype.itemsize
        problem = (f".dat holds {len(data)} bytes, {n_whole} whole samples of {dtype.itemsize} bytes"
                   + (f" and {cut} bytes of a cut sample" if cut else ""))
    return DecodedDat(raw, _unpack_status(rows["status"], n_status), problem)


def _decode_ascii(data: bytes, revision: int, n_analog: int, n_status: int, n_expected: int) -> DecodedDat:
    width = 2 + n_analog + n_status
    lines = data.decode("latin-1").splitlines()
    raw = np.full((min(len(lines), n_expected), n_analog), np.nan)
    status = np.zeros((raw.shape[0], n_status), dtype=bool)
    missing = _MISSING_ASCII[revision]  # an empty field is missing in either revision
    n, problem = 0, None
    for line_no, line in enumerate(lines[:raw.shape[0]], 1):
        fields = line.split(",")
        try:
            if len(fields) < width:
                raise ValueError(f"{len(fields)} fields, {width} expected")
            values = [f.strip() for f in fields[2:2 + n_analog]]
            raw[n] = [float(v) if v and v != missing else np.nan for v in values]
            status[n] = [int(f) != 0 for f in fields[2 + n_analog:width]]
        except ValueError as exc:
            problem = f".dat line {line_no} cannot be read ({exc})"
            break
        n += 1
    if problem is None and n < n_expected:
        problem = f".dat holds {n} sample lines"
    return DecodedDat(raw[:n], status[:n], problem)


def decode_dat(data: bytes, data_format: str, revision: int, n_analog: int, n_status: int,
               n_expected: int) -> DecodedDat:
    """Every whole sample up to n_expected; a cut or short file gives what precedes the damage and why."""
    if data_format == "ASCII":
        return _decode_ascii(data, revision, n_analog, n_status, n_expected)
    return _decode_binary(data, data_format, n_analog, n_status, n_expected)
