"""A study's cases run at scale: local processes or a Dask cluster, Parquet results in parts, resumable.

    scripts/sweep --spec study.yaml --out DIR [--scheduler tcp://HOST:PORT | --cluster N] [--batch N]

Each case (iq_lab.design: a point of the design space) is simulated open loop
and judged by every relay element as the node graph would (iq_lab.sweep's
judge_record). Cases go out in batches (a task of `--batch` cases keeps the
scheduler's overhead per case small). Results land in DIR/results/ as
Parquet parts, one row per case and relay element with every dimension as
a column; a part holds whole cases and is renamed into place only when
complete, so a killed study leaves whole parts and runs again from where it
stopped. A case comes back once however its task went (a worker that died
has its tasks run again by the scheduler, and a case already written is not
written twice). DIR/results.csv is written too while the table stays below
CSV_MAX_ROWS rows.

On a cluster the workers need only the installed lab (this repository's
scripts/lib/python, or its venv and workspace on their host): the tasks are
functions of this module, the points plain mappings.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from iq_common.errors import LabError
from iq_lab.design import DIMENSION_NAMES, DIMENSIONS, Study, case_id, point_relays, point_scenario

__all__ = ["COLUMNS", "RESULT_FIELDS", "PARTS_DIR", "CSV_MAX_ROWS", "StudyError", "run_point", "run_batch",
           "run_study", "read_study_rows", "done_cases", "StudyRun"]

RESULT_FIELDS = ("relay", "element", "criterion", "expected", "tripped", "trip_time_ms", "verdict", "note")
COLUMNS = ("case_id", *DIMENSION_NAMES, *RESULT_FIELDS, "status")
PARTS_DIR = "results"
STUDY_NAME = "study.json"
CSV_NAME = "results.csv"
# results.csv beside the Parquet parts up to this many rows (about 2000 cases of the lab's 4 elements):
# beyond, a spreadsheet or a CSV reader is the wrong tool and the file only costs time.
CSV_MAX_ROWS = 10_000
PART_MIN_ROWS = 4_000  # rows gathered before a part is written (and at most every PART_EVERY_S)
PART_EVERY_S = 30.0
DEFAULT_BATCH = 8  # cases per task: a case takes ~40 ms; Dask's overhead is ~1 ms a task
CONNECT_TIMEOUT_S = 30.0  # to reach a scheduler (a cluster starting up takes a few seconds)


class StudyError(LabError, RuntimeError):
    """A study that cannot run or resume (the message says why and what to do)."""


# --- one case, one task -------------------------------------------------------------------------------

def run_point(point: Mapping[str, Any], duration_s: float | None = None) -> list[dict[str, Any]]:
    """The rows of one case. A point the simulator refuses (no pre-fault operating point, say) gives a
    row per element with verdict "not judged" and the reason in `status`: it is part of the design space."""
    from grid_sim.emt import SimulationError, simulate
    from iq_relay.comparison import case_info
    from iq_relay.kinds import relay_kind
    from iq_lab.sweep import judge_record

    cid = case_id(point)
    relays = point_relays(point)
    base = {"case_id": cid, **{n: point[n] for n in DIMENSION_NAMES}}
    try:
        record = simulate(point_scenario(point, duration_s))
    except (SimulationError, ValueError) as exc:
        reason = " ".join(str(exc).split())
        return [{**base, "relay": r.relay_id, "element": e, "criterion": relay_kind(r.kind).criterion_of(r.params),
                 "expected": "", "tripped": False, "trip_time_ms": None, "verdict": "not judged", "note": "",
                 "status": f"not simulated: {reason}"} for r in relays for e in relay_kind(r.kind).elements]
    inception = next((e.sample for e in record.events if e.kind == "fault_inception"), None)
    info = case_info(cid, point["source"], point["fault_type"], point["m_f"], point["r_f_ohm"],
                     point["inception_deg"], record.sample_rate_hz, inception, end_sample=record.v.shape[0])
    rows, _, _ = judge_record(record, info, relays)
    return [{**base, **{f: getattr(row, f) for f in RESULT_FIELDS}, "status": "ok"} for row in rows]


def run_batch(points: Sequence[Mapping[str, Any]], duration_s: float | None = None) -> list[dict[str, Any]]:
    """The rows of a batch of cases: the unit of work a worker takes."""
    return [row for point in points for row in run_point(point, duration_s)]


# --- the table ----------------------------------------------------------------------------------------

def _schema() -> Any:
    import pyarrow as pa

    types = {"str": pa.string(), "float": pa.float64(), "bool": pa.bool_()}
    dims = [(d.name, types["float"] if d.is_float else types["bool" if isinstance(d.default, bool) else "str"])
            for d in DIMENSIONS]
    return pa.schema([("case_id", pa.string()), *dims, ("relay", pa.string()), ("element", pa.string()),
                      ("criterion", pa.string()), ("expected", pa.string()), ("tripped", pa.bool_()),
                      ("trip_time_ms", pa.float64()), ("verdict", pa.string()), ("note", pa.string()),
                      ("status", pa.string())])


def _parts(out_dir: Path) -> list[Path]:
    return sorted((out_dir / PARTS_DIR).glob("part-*.parquet"))


def done_cases(out_dir: Path) -> set[str]:
    """The case ids the parts in out_dir hold; StudyError naming a part that cannot be read."""
    import pyarrow.parquet as pq

    done: set[str] = set()
    for part in _parts(out_dir):
        try:
            done.update(pq.read_table(part, columns=["case_id"]).column("case_id").to_pylist())
        except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...: each is "cannot be read"
            raise StudyError(f"{part}: not a readable Parquet part ({exc}); move it away to run its cases "
                             "again") from None
    return done


def read_study_rows(path: Path) -> list[dict[str, Any]]:
    """Every row of a study: DIR (its Parquet parts), a .parquet file, or a results.csv of a study."""
    if path.is_dir() and _parts(path):
        import pyarrow.parquet as pq

        return [row for part in _parts(path) for row in pq.read_table(part).to_pylist()]
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return list(pq.read_table(path).to_pylist())
    csv_path = path / CSV_NAME if path.is_dir() else path
    return _read_csv(csv_path)


def _read_csv(path: Path) -> list[dict[str, Any]]:
    kinds = {d.name: d for d in DIMENSIONS}
    out = []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or tuple(reader.fieldnames) != COLUMNS:
            raise StudyError(f"{path}: not a study's results table (its columns are not {', '.join(COLUMNS)})")
        for number, rec in enumerate(reader, start=2):
            try:
                row: dict[str, Any] = dict(rec)
                for name, d in kinds.items():
                    row[name] = (float(rec[name]) if d.is_float else
                                 {"True": True, "False": False}[rec[name]] if isinstance(d.default, bool) else rec[name])
                row["tripped"] = {"True": True, "False": False}[rec["tripped"]]
                row["trip_time_ms"] = float(rec["trip_time_ms"]) if rec["trip_time_ms"] else None
            except (KeyError, ValueError) as exc:
                raise StudyError(f"{path} line {number}: cannot be read ({exc})") from None
            out.append(row)
    return out


class _PartWriter:
    """Rows gathered and written as Parquet parts of whole cases (temporary name, then renamed)."""

    def __init__(self, out_dir: Path) -> None:
        self.dir = out_dir / PARTS_DIR
        self.dir.mkdir(parents=True, exist_ok=True)
        existing = _parts(out_dir)
        self.next = 1 + max((int(p.stem.split("-")[1]) for p in existing), default=-1)
        self.rows: list[dict[str, Any]] = []
        self.last = time.monotonic()
        self.schema = _schema()

    def add(self, rows: list[dict[str, Any]]) -> None:
        self.rows += rows
        if len(self.rows) >= PART_MIN_ROWS or time.monotonic() - self.last >= PART_EVERY_S:
            self.flush()

    def flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.last = time.monotonic()
        if not self.rows:
            return
        path = self.dir / f"part-{self.next:06d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(pa.Table.from_pylist(self.rows, schema=self.schema), tmp)
        os.replace(tmp, path)
        self.next += 1
        self.rows = []


# --- progress -------------------------------------------------------------------------------------------

class _Progress:
    """`1234/10000 cases, 41.2 cases/s, ETA 3 min 33 s` on stderr: redrawn in place on a terminal, a line
    every 10 % otherwise (a log file)."""

    def __init__(self, total: int, done: int, enabled: bool = True) -> None:
        self.total, self.done, self.enabled = total, done, enabled
        self.start_done, self.start = done, time.monotonic()
        self.tty = sys.stderr.isatty()
        self.said = -1
        self.last = 0.0

    def advance(self, n: int) -> None:
        self.done += n
        now = time.monotonic()
        decile = 10 * self.done // max(self.total, 1)
        if not self.enabled or (self.tty and now - self.last < 0.2 and self.done < self.total) or (
                not self.tty and decile == self.said):
            return
        self.last, self.said = now, decile
        print(("\r" if self.tty else "") + self.text(now), end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def text(self, now: float) -> str:
        ran, spent = self.done - self.start_done, now - self.start
        rate = ran / spent if spent > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        eta = "-" if not math.isfinite(left) else (f"{left:.0f} s" if left < 120 else
                                                  f"{left // 60:.0f} min {left % 60:.0f} s")
        return f"study: {self.done}/{self.total} cases, {rate:.1f} cases/s, ETA {eta}"

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr, flush=True)


# --- engines --------------------------------------------------------------------------------------------

Batches = Sequence[list[dict[str, Any]]]


def _local(batches: Batches, duration_s: float | None, workers: int) -> Iterator[list[dict[str, Any]]]:
    from iq_lab.sweep import in_processes

    return in_processes(functools.partial(run_batch, duration_s=duration_s), batches, workers)


def _dask(batches: Batches, duration_s: float | None, scheduler: str | None,
          cluster_workers: int | None) -> Iterator[list[dict[str, Any]]]:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        # One single-threaded process a worker: the EMT and the relays hold the GIL.
        cluster = LocalCluster(n_workers=cluster_workers or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
    try:
        try:
            client = Client(scheduler if scheduler is not None else cluster, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError) as exc:
            raise StudyError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        with client:
            # One task a batch, named by its first case: a retried task (its worker died) is the same task,
            # and what it returns arrives once.
            futures = [client.submit(run_batch, batch, duration_s, key=f"study-{case_id(batch[0])}-{len(batch)}",
                                     retries=1, pure=False) for batch in batches]
            for future in as_completed(futures):
                try:
                    rows = future.result()
                except Exception as exc:  # the task's own error, or KilledWorker: it took down workers
                    raise StudyError(f"a task failed on the cluster ({type(exc).__name__}: {exc}); the cases "
                                     "written so far are kept, run the study again to go on") from None
                yield rows
                future.release()
    finally:
        if cluster is not None:
            cluster.close()


@dataclass(frozen=True)
class StudyRun:
    """What a run of a study did: its cases, those already there, those it ran, its time and the table."""

    cases: int
    resumed: int
    ran: int
    wall_s: float
    rows: int
    out_dir: Path


def _check_same_study(out_dir: Path, study: Study) -> None:
    """A results directory belongs to one study: resuming another into it would mix two tables."""
    path = out_dir / STUDY_NAME
    ids = study.ids
    digest = hashlib.sha256(",".join(ids).encode()).hexdigest()[:16]
    mine = {"cases": len(ids), "cases_digest": digest, "file": study.source}
    if path.exists():
        try:
            theirs = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise StudyError(f"{path}: cannot be read ({exc})") from None
        if theirs.get("cases_digest") != digest:
            raise StudyError(f"{out_dir} holds another study's results ({theirs.get('cases')} cases, not these "
                             f"{len(ids)}); use another --out")
        return
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(mine, indent=1, default=str))
    os.replace(tmp, path)


def run_study(study: Study, out_dir: Path, *, workers: int = 1, scheduler: str | None = None,
              cluster_workers: int | None = None, batch: int = DEFAULT_BATCH, progress: bool = True,
              on_rows: Callable[[int], None] | None = None) -> StudyRun:
    """Run the study's cases not yet in out_dir (local processes, a LocalCluster of `cluster_workers`, or the
    Dask scheduler at `scheduler`); the caller holds out_dir (iq_lab.sweep.lock_out_dir). `on_rows`: told
    the number of cases written so far, after each batch (tests use it to act mid-run)."""
    start = time.monotonic()
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_same_study(out_dir, study)
    done = done_cases(out_dir)
    # A study that names one case twice runs it once (the same id is the same values).
    todo = list({cid: point for cid, point in zip(study.ids, study.points) if cid not in done}.values())
    total = len(set(study.ids))
    if done:
        print(f"study: resuming: {total - len(todo)} of {total} cases already in {out_dir / PARTS_DIR}; "
              f"running {len(todo)}", file=sys.stderr, flush=True)
    batches = [todo[k:k + batch] for k in range(0, len(todo), batch)]
    if scheduler is not None or cluster_workers is not None:
        results: Iterable[list[dict[str, Any]]] = _dask(batches, study.duration_s, scheduler, cluster_workers)
    else:
        results = _local(batches, study.duration_s, max(1, min(workers, len(batches) or 1)))
    writer = _PartWriter(out_dir)
    bar = _Progress(total, total - len(todo), progress)
    written: set[str] = set()
    ran = 0
    try:
        for rows in results:
            fresh = [r for r in rows if r["case_id"] not in done and r["case_id"] not in written]
            ids = {r["case_id"] for r in fresh}
            written |= ids
            writer.add(fresh)
            ran += len(ids)
            bar.advance(len(ids))
            if on_rows is not None:
                on_rows(ran)
    finally:
        writer.flush()  # what came back is kept, also when the run is interrupted
        bar.close()
    n_rows = _write_csv(out_dir)
    return StudyRun(total, total - len(todo), ran, time.monotonic() - start, n_rows, out_dir)


def _write_csv(out_dir: Path) -> int:
    """results.csv from the parts, while the table is small enough for one; the number of rows."""
    import pyarrow.parquet as pq

    n = sum(pq.ParquetFile(p).metadata.num_rows for p in _parts(out_dir))
    path = out_dir / CSV_NAME
    if n > CSV_MAX_ROWS:
        path.unlink(missing_ok=True)  # a stale small table would be read as the study's
        return n
    rows = sorted(read_study_rows(out_dir), key=lambda r: (r["case_id"], r["relay"], r["element"]))
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        w.writerows([("" if r[c] is None else r[c]) for c in COLUMNS] for r in rows)
    os.replace(tmp, path)
    return n
