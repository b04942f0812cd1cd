"""Studies: the design space's dimensions, study files, the engines (local, Dask), Parquet parts, the report."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from iq_lab.design import (DIMENSIONS, DesignError, case_id, check_point, default_point, load_study, point_relays,
                           point_scenario, study_from_mapping)
from iq_lab.study import COLUMNS, StudyError, done_cases, read_study_rows, run_study

# A small study: a grid of faults crossed with a Latin hypercube over two GFM2 dimensions and the FRT.
SMALL = {"duration_s": 0.3, "fixed": {"source": "GFM2"},
         "grid": {"m_f": [0.5, 0.9], "r_f_ohm": [0.0, 10.0]},
         "design": {"method": "lhs", "n": 3, "seed": 7,
                    "dimensions": {"i_limit_pu": [1.1, 1.6], "vi_x_over_r": [1.0, 12.0], "gfm_frt": [True, False]}}}


def _key(row: dict) -> tuple:
    return row["case_id"], row["relay"], row["element"]


def _sorted(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=_key)


# --- dimensions ---------------------------------------------------------------------------------------

def test_every_dimension_has_its_unit_range_reason_and_a_default_inside() -> None:
    for d in DIMENSIONS:
        assert d.why and d.group in ("gfm", "network", "fault", "relay"), d.name
        if d.is_float:
            assert d.lo < d.hi and d.lo <= d.default <= d.hi, d.name
        else:
            assert d.default in d.choices, d.name
    assert check_point({}) == default_point()


@pytest.mark.parametrize(("values", "says"), [
    ({"i_limit_pu": 0.9}, "i_limit_pu = 0.9 pu is outside its valid range [1.05, 2] pu"),
    ({"vi_x_over_r": float("nan")}, "vi_x_over_r = nan"),
    ({"line_length_km": 1000}, "[20, 300] km"),
    ({"p_prefault_pu": -1.5}, "[-1, 1] pu"),
    ({"fault_type": "XY"}, "fault_type = 'XY' is not one of"),
    ({"gfm_frt": "yes"}, "gfm_frt = 'yes' is not one of [True, False]"),
    ({"gfm_frt": 1}, "gfm_frt = 1 is not one of"),
    ({"m_f": "0.5"}, "m_f = '0.5' is not a number"),
    ({"droop": 0.02}, "unknown dimension 'droop'"),
])
def test_a_value_outside_its_dimension_is_refused_with_the_reason(values: dict, says: str) -> None:
    with pytest.raises(DesignError) as info:
        check_point(values)
    assert says in str(info.value)


def test_the_default_point_is_the_lab_s_case_and_relays() -> None:
    from grid_sim.emt import Scenario, simulate
    from iq_relay.settings_file import DEFAULT_RELAYS_FILE, load_relays

    point = check_point({"source": "GFM2", "m_f": 0.7, "r_f_ohm": 5.0})
    assert point_relays(point) == load_relays(DEFAULT_RELAYS_FILE)
    ours = simulate(point_scenario(point, 0.3))
    lab = simulate(Scenario(source="GFM2", m_f=0.7, r_f_ohm=5.0, duration_s=0.3))
    assert np.array_equal(ours.v, lab.v) and np.array_equal(ours.i, lab.i)


def test_the_design_dimensions_reach_the_simulator_and_the_relays() -> None:
    point = check_point({"source": "GFM2", "vi_x_over_r": 2.0, "vi_gain_scale": 0.5, "vi_time_constant_ms": 2.0,
                         "line_length_km": 150.0, "td21_k": 1.5, "quad_r_lg_ohm": 20.0, "p_prefault_pu": -0.5})
    scenario = point_scenario(point)
    gfm = scenario.gfm_parameters
    assert gfm is not None and (gfm.vi_x_over_r, gfm.k_vi_scale, gfm.omega_vi) == (2.0, 0.5, 500.0)
    assert scenario.system.line.length_km == 150.0 and scenario.system.p_prefault_pu == -0.5
    td21, _, quad = point_relays(point)
    assert td21.params["k_restraint"] == 1.5 and quad.params["zone1.r_lg_ohm"] == 20.0
    assert td21.params["r1_ohm"] == pytest.approx(0.0714 * 150.0)  # set for the line's length


def test_a_reverse_pre_fault_flow_has_its_operating_point_and_an_impossible_one_says_why() -> None:
    from dataclasses import replace

    from grid_sim.system import DEFAULT_SYSTEM, operating_point

    for p_pu in (-1.0, -0.3, 0.0, 1.0):
        op = operating_point(replace(DEFAULT_SYSTEM, p_prefault_pu=p_pu))
        assert op.p_bus1_w == pytest.approx(p_pu * DEFAULT_SYSTEM.s_base_va, abs=1.0)
        assert abs(abs(op.v_bus1) / DEFAULT_SYSTEM.v_base_phase_v - 1.0) < 1e-12
    weak = replace(DEFAULT_SYSTEM, sir_grid=10.0, line=replace(DEFAULT_SYSTEM.line, length_km=300.0))
    with pytest.raises(ValueError, match=r"P = 1 pu is beyond what the line and the grid carry .*0\.13 pu"):
        operating_point(weak)


# --- study files --------------------------------------------------------------------------------------

def test_a_study_file_gives_the_same_cases_on_every_run_with_the_same_seed(tmp_path: Path) -> None:
    doc = {"grid": {"fault_type": ["ABCG", "AG"], "m_f": [0.3, 0.9]},
           "design": {"method": "sobol", "n": 16, "seed": 42,
                      "dimensions": {"source": ["GFM1", "GFM2"], "i_limit_pu": [1.1, 1.8], "sir_s": [0.1, 3.0],
                                     "vi_time_constant_ms": [0.2, 2.0], "gfm_frt": [True, False]}}}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    first, again = load_study(path), load_study(path)
    assert len(first.points) == 16 * 4 and first.points == again.points and first.ids == again.ids
    assert len(set(first.ids)) == len(first.ids)
    # Each case from its row: the values as a table prints them (repr) read back give the same case.
    for point in first.points:
        row = {k: (float(repr(v)) if isinstance(v, float) else v) for k, v in point.items()}
        assert case_id(check_point(row)) == case_id(point)
    # The design covers its ranges, and another seed is another design.
    i_limit = [p["i_limit_pu"] for p in first.points]
    assert 1.1 <= min(i_limit) < 1.2 and 1.7 < max(i_limit) <= 1.8
    assert {p["source"] for p in first.points} == {"GFM1", "GFM2"}
    doc["design"]["seed"] = 43
    assert study_from_mapping(doc).points != first.points


@pytest.mark.parametrize(("change", "says"), [
    ({"design": {"method": "sobol", "n": 10, "seed": 1, "dimensions": {"m_f": [0.1, 0.9]}}}, "a power of 2"),
    ({"design": {"method": "lhs", "n": 10, "dimensions": {"m_f": [0.1, 0.9]}}}, "seed must be"),
    ({"design": {"method": "halton", "n": 8, "seed": 1, "dimensions": {"m_f": [0.1, 0.9]}}}, "sobol or lhs"),
    ({"design": {"method": "lhs", "n": 8, "seed": 1, "dimensions": {"m_f": [0.1, 1.2]}}}, "m_f = 1.2"),
    ({"design": {"method": "lhs", "n": 8, "seed": 1, "dimensions": {"m_f": [0.9, 0.1]}}}, "lo < hi"),
    ({"grid": {"m_f": [0.5, 0.5]}}, "repeats a value"),
    ({"grid": {"m_f": [0.5]}, "fixed": {"m_f": 0.4}}, "given twice"),
    ({"grid": {"sir": [0.3]}}, "unknown dimension 'sir'"),
    ({"grids": {"m_f": [0.5]}}, "unknown key 'grids'"),
    ({}, "needs a grid, a design or both"),
    ({"design": ["lhs", 8]}, "design: a mapping"),
    ({"grid": {"m_f": 0.5}}, "takes a list of values"),
    ({"grid": {"m_f": [0.5]}, "duration_s": 0.1}, "duration_s must be in"),
])
def test_a_study_file_that_cannot_be_run_is_refused_with_the_reason(change: dict, says: str) -> None:
    with pytest.raises(DesignError) as info:
        study_from_mapping(change)
    assert says in str(info.value)


# --- running a study ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    out = tmp_path_factory.mktemp("study") / "small"
    run = run_study(study_from_mapping(SMALL), out, workers=1, batch=2, progress=False)
    assert (run.cases, run.ran, run.resumed) == (12, 12, 0)
    return out, read_study_rows(out)


def test_a_study_writes_a_row_per_case_and_element_with_every_dimension(small_run: tuple[Path, list[dict]]) -> None:
    out, rows = small_run
    study = study_from_mapping(SMALL)
    assert {r["case_id"] for r in rows} == set(study.ids)
    assert len(rows) == 4 * 12 == len({_key(r) for r in rows})
    assert all(tuple(r) == COLUMNS for r in rows) and all(r["status"] == "ok" for r in rows)
    points = {case_id(p): p for p in study.points}
    assert all(all(r[k] == v for k, v in points[r["case_id"]].items()) for r in rows)
    # A solid fault at half the line: every zone-1 element must see it as internal.
    solid = [r for r in rows if r["m_f"] == 0.5 and r["r_f_ohm"] == 0.0 and r["element"] != "quad.zone2"]
    assert solid and {r["expected"] for r in solid} == {"internal"}
    # results.csv holds the same rows, and reads back to them.
    assert _sorted(read_study_rows(out / "results.csv")) == _sorted(rows)


def test_an_interrupted_study_resumes_to_the_same_rows_without_doubles(
        small_run: tuple[Path, list[dict]], tmp_path: Path) -> None:
    _, whole = small_run
    study = study_from_mapping(SMALL)

    def stop(ran: int) -> None:
        if ran >= 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(study, tmp_path, workers=1, batch=2, progress=False, on_rows=stop)
    kept = done_cases(tmp_path)
    assert 4 <= len(kept) < 12  # what came back before the interruption is in a part
    again = run_study(study, tmp_path, workers=1, batch=2, progress=False)
    assert (again.resumed, again.ran) == (len(kept), 12 - len(kept))
    assert _sorted(read_study_rows(tmp_path)) == _sorted(whole)
    assert run_study(study, tmp_path, workers=1, progress=False).ran == 0
    # Another study into the same directory would mix two tables: refused.
    other = study_from_mapping({**SMALL, "grid": {"m_f": [0.4]}})
    with pytest.raises(StudyError, match="another study"):
        run_study(other, tmp_path, progress=False)


def test_a_point_the_simulator_refuses_is_a_row_that_says_why() -> None:
    from iq_lab.study import run_point

    point = check_point({"sir_g": 10.0, "line_length_km": 300.0})  # 1 pu does not cross this line
    rows = run_point(point, 0.3)
    assert len(rows) == 4 and {r["verdict"] for r in rows} == {"not judged"}
    assert all(r["status"].startswith("not simulated: no pre-fault operating point") for r in rows)


def test_a_scheduler_that_does_not_answer_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    from iq_lab import study as study_module

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(study_module, "CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(StudyError, match=f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}"):
        run_study(study_from_mapping(SMALL), tmp_path, scheduler=f"tcp://127.0.0.1:{port}", progress=False)


def test_the_scheduler_address_and_the_engines_are_checked_before_anything_runs(tmp_path: Path) -> None:
    from iq_lab.sweep import main

    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(SMALL))
    for argv, says in ((["--scheduler", "localhost:8786"], "a Dask scheduler address"),
                       (["--scheduler", "tcp://h:1", "--cluster", "2"], "one engine at a time"),
                       (["--cluster", "0"], "--cluster must be >= 1")):
        done = subprocess.run([sys.executable, "-m", "iq_lab.sweep", "--spec", str(spec), "--out",
                               str(tmp_path / "o"), *argv], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and says in done.stderr, done.stderr
    with pytest.raises(SystemExit):
        main(["--cluster", "2", "--out", str(tmp_path / "o")])  # without --spec


# --- the sensitivity report ---------------------------------------------------------------------------

def test_the_first_order_index_finds_the_dimension_that_decides() -> None:
    from scipy.stats import qmc

    from iq_lab.sensitivity import first_order_index

    u = qmc.Sobol(3, scramble=True, seed=5).random_base2(10)
    y = (u[:, 0] > 0.6).astype(float)  # only the first dimension decides
    s = [first_order_index(list(u[:, j]), y) for j in range(3)]
    assert s[0] > 0.8 and s[1] < 0.02 and s[2] < 0.02


def test_the_report_reads_the_parquet_parts_or_the_csv_alike(small_run: tuple[Path, list[dict]],
                                                             tmp_path: Path) -> None:
    from iq_lab.sensitivity import write_report

    out, _ = small_run
    a = write_report(out, tmp_path / "a").read_text().splitlines()
    b = write_report(out / "results.csv", tmp_path / "b").read_text().splitlines()
    assert a[3:] == b[3:] and "i_limit_pu" in a[2] and "## Designs" in "\n".join(a)
    assert sorted(p.name for p in (tmp_path / "a").glob("*.png")) == sorted(p.name for p in (tmp_path / "b").glob("*.png"))
    assert any((tmp_path / "a").glob("pd_td21_time*.png"))


# --- a real Dask cluster ------------------------------------------------------------------------------

def _start(args: list[str], log: Path) -> subprocess.Popen:
    # Its own session: a kill takes the worker's nanny and the process it runs the tasks in, as a host
    # that goes down would.
    return subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=log.open("w"), stderr=subprocess.STDOUT,
                            start_new_session=True)


@pytest.mark.slow
def test_a_study_on_a_real_cluster_survives_a_killed_worker_with_the_local_run_s_rows(tmp_path: Path) -> None:
    from distributed import Client

    study = study_from_mapping({"duration_s": 0.3, "fixed": {"source": "GFM2"},
                                "grid": {"m_f": [0.5, 0.9], "r_f_ohm": [0.0, 10.0], "fault_type": ["ABCG", "AG"]},
                                "design": {"method": "lhs", "n": 25, "seed": 11,
                                           "dimensions": {"i_limit_pu": [1.1, 1.6], "vi_x_over_r": [1.0, 12.0],
                                                          "gfm_frt": [True, False]}}})
    assert len(study.points) == 200
    scheduler_file = tmp_path / "scheduler.json"
    procs = [_start(["scheduler", "--scheduler-file", str(scheduler_file), "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard"], tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        for k in range(2):
            procs.append(_start(["worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                                 "--name", f"w{k}"], tmp_path / f"worker{k}.log"))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        killed_at: list[int] = []

        def kill_one(ran: int) -> None:
            if ran >= 40 and not killed_at:
                os.killpg(procs[1].pid, signal.SIGKILL)
                killed_at.append(ran)

        remote = run_study(study, tmp_path / "cluster", scheduler=address, batch=4, progress=False, on_rows=kill_one)
        assert procs[1].wait(timeout=10) == -signal.SIGKILL and killed_at and killed_at[0] < 200
        with Client(address, timeout="60s") as client:
            assert len(client.scheduler_info()["workers"]) == 1  # the survivor finished the study
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
    assert remote.ran == 200
    rows = read_study_rows(tmp_path / "cluster")
    assert len(rows) == len({_key(r) for r in rows}) == 800  # none missing, none twice
    local = run_study(study, tmp_path / "local", workers=2, batch=4, progress=False)
    assert local.ran == 200
    assert _sorted(rows) == _sorted(read_study_rows(tmp_path / "local"))


def test_the_docs_list_every_dimension_as_the_code_has_it_and_the_example_study_loads() -> None:
    from iq_lab.design import dimensions_table

    root = Path(__file__).resolve().parents[1]
    assert dimensions_table() in (root / "docs" / "studies.md").read_text()
    example = load_study(root / "docs" / "studies" / "gfm_design.yaml")
    assert len(example.points) == 256 * 6 and {p["source"] for p in example.points} == {"GFM2"}


def test_a_source_weak_enough_to_hold_the_limit_alone_gets_no_virtual_impedance() -> None:
    # Found by the 10 000-case design: sizing K_vi at SIR_s 2 on a 177 km line and a 1.8 pu limit took the
    # square root of a negative number. There Zs + Zt keep a bolted close-in fault under the limit: K_vi = 0.
    from grid_sim.emt import simulate
    from grid_sim.emt._sources import GFM2_PARAMETERS

    point = check_point({"source": "GFM2", "sir_s": 2.0, "i_limit_pu": 1.8, "line_length_km": 180.0})
    system = point_scenario(point).system
    z_out = abs(system.z_source_ohm + system.z_transformer_ohm) / system.z_base_ohm
    assert z_out * 1.8 > 1.0  # the source impedance alone holds |i| = 1/|Zs + Zt| below 1.8 pu
    assert GFM2_PARAMETERS.k_vi(system, 1.0) == 0.0
    assert GFM2_PARAMETERS.k_vi(point_scenario(check_point({"source": "GFM2"})).system, 1.0) > 0.0
    record = simulate(point_scenario(point, 0.3))
    assert np.isfinite(record.i).all()
