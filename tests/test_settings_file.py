"""Relay settings as files (issue 14.2) and foreign records judged against their own truth (issue 14.3).

The relays file round trip (scripts/settings derives, load_relays loads, the settings are from_line's), the
shipped files (the lab's gives today's relays, the feeder's is the record's), CT/VT ratios, refusals in one
line, --relays in scripts/run, scripts/replay and the sweep, and the replay of the third-party COMTRADE
record judged against --fault-at / --expect, with the frequency warning.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from _procs import run_on_own_domain
from iq_relay.channel import RelayChannel, build_settings
from iq_relay.comparison import CaseInfo, judge
from iq_relay.comtrade import comtrade_batches, parse_channel_map
from iq_relay.core import QuadSettings, TD21Settings
from iq_relay.launch import DEFAULT_RELAYS
from iq_relay.line import LAB_LINE, nominal_fs_hz
from iq_relay.settings_file import DEFAULT_RELAYS_FILE, SettingsFileError, derive, load_relays, main as settings_main

ROOT = Path(__file__).resolve().parents[1]
RECORD_DIR = ROOT / "tests" / "data" / "comtrade" / "oedisi_ieee123"
ATP_CFG = RECORD_DIR / "f3_43abc675run.cfg"
FEEDER_RELAYS = RECORD_DIR / "feeder_relays.yaml"
ATP_MAP = ("va=SBUS A V-node,vb=SBUS B V-node,vc=SBUS C V-node,"
           "ia=SBUS A 25 A I-branch,ib=SBUS B 25 B I-branch,ic=SBUS C 25 C I-branch")
# ATP's fault switch closes at 0.15724 s: the first instant the record's own fault-branch current (FAULTA)
# exceeds 1 A (tests/test_comtrade.py _inception_s).
ATP_FAULT_AT_S = 0.15724


def _settings(argv: list[str], out: Path) -> int:
    return settings_main([*argv, "--out", str(out)])


def _line(z1: complex, z0: complex, f_hz: float) -> SimpleNamespace:
    w = 2 * math.pi * f_hz
    return SimpleNamespace(r1_ohm=z1.real, l1_h=z1.imag / w, r0_ohm=z0.real, l0_h=z0.imag / w)


# --- the file and its round trip ------------------------------------------------------------------------------

def test_a_derived_file_loads_to_the_settings_from_line_gives(tmp_path: Path) -> None:
    """A 132 kV, 60 Hz, 45 km line: scripts/settings, then load_relays: the settings objects of from_line."""
    out = tmp_path / "relays.yaml"
    done = subprocess.run([str(ROOT / "scripts" / "settings"), "--line-z1", "0.12+j0.39", "--line-z0", "0.36+j1.21",
                           "--per", "km", "--length", "45", "--f", "60", "--v-nominal-kv", "132",
                           "--s-nominal-mva", "150", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    relays = load_relays(out)
    assert [(r.relay_id, r.kind) for r in relays] == [("td21_time", "td21"), ("td21_threshold", "td21"),
                                                        ("quad", "quad")]
    line = _line(complex(0.12, 0.39) * 45, complex(0.36, 1.21) * 45, 60.0)
    fs = nominal_fs_hz(60.0)
    assert fs == 4800.0  # 80 samples a cycle (5 kHz is no whole number of samples a 60 Hz cycle)
    nominal = dict(f_hz=60.0, v_nominal_ll_v=132e3, s_nominal_va=150e6)
    by_id = {r.relay_id: r for r in relays}
    assert build_settings("td21", by_id["td21_time"].params, fs) == TD21Settings.from_line(line, fs, **nominal)
    assert build_settings("td21", by_id["td21_threshold"].params, fs) == TD21Settings.from_line(
        line, fs, criterion="threshold", **nominal)
    assert build_settings("quad", by_id["quad"].params, fs) == QuadSettings.from_line(line, fs, **nominal)
    # The file is a ROS 2 parameters file: node name -> ros__parameters, kind and ratios with the settings.
    doc = yaml.safe_load(out.read_text())
    assert doc["quad"]["ros__parameters"]["kind"] == "quad" and doc["quad"]["ros__parameters"]["zone1"]["reach"] == 0.8
    assert "Derived by: scripts/settings --line-z1 0.12+j0.39" in out.read_text()


def test_totals_per_km_and_per_mile_describe_the_same_line(tmp_path: Path) -> None:
    base = ["--line-z1", "{z1}", "--line-z0", "{z0}", "--length", "10", "--f", "50"]
    files = {}
    for per, scale in (("km", 1.0), ("mile", 1.609344), ("total", 10.0)):
        args = [a.format(z1=f"{0.03 * scale:.12g}+j{0.3 * scale:.12g}", z0=f"{0.1 * scale:.12g}+j{1.0 * scale:.12g}")
                for a in base] + ["--per", per]
        assert _settings(args, tmp_path / f"{per}.yaml") == 0
        files[per] = {r.relay_id: r.params for r in load_relays(tmp_path / f"{per}.yaml")}
    for per in ("mile", "total"):
        for relay, params in files[per].items():
            for name, value in params.items():
                want = files["km"][relay][name]
                assert value == (pytest.approx(want, rel=1e-12) if isinstance(want, float) else want), (per, name)


def test_the_shipped_lab_file_gives_todays_relays_and_is_what_scripts_settings_derives(tmp_path: Path) -> None:
    relays = load_relays(DEFAULT_RELAYS_FILE)
    assert [(r.relay_id, r.kind) for r in relays] == [(r.relay_id, r.kind) for r in DEFAULT_RELAYS]
    for loaded, today in zip(relays, DEFAULT_RELAYS):
        assert build_settings(loaded.kind, loaded.params, 5000.0) == build_settings(today.kind, today.params, 5000.0)
    assert yaml.safe_load(DEFAULT_RELAYS_FILE.read_text()) == derive(LAB_LINE, v_nominal_ll_v=220e3,
                                                                     s_nominal_va=300e6)
    assert _settings(["--lab"], tmp_path / "lab.yaml") == 0
    assert yaml.safe_load((tmp_path / "lab.yaml").read_text()) == yaml.safe_load(DEFAULT_RELAYS_FILE.read_text())


FEEDER_ARGS = ["--line-z1", "0.3061+j0.6271", "--line-z0", "0.7736+j1.9372", "--per", "mile", "--length", "2",
               "--f", "60", "--v-nominal-kv", "4.16", "--s-nominal-mva", "5",
               *[a for zone, r_ohm in (("zone1", 1.5), ("zone2", 2.0)) for a in (
                   "--set", f"{zone}.tilt_deg=0.0", "--set", f"{zone}.tilt_lg_deg=0.0", "--set", f"{zone}.r_lg_ohm={r_ohm}",
                   "--set", f"{zone}.r_ll_ohm={r_ohm}", "--set", f"{zone}.r_left_ohm=0.2")]]


def test_the_feeder_file_is_the_records_settings_and_scripts_settings_derives_it(tmp_path: Path) -> None:
    """The settings that lived in tests/test_comtrade.py (atp_settings), now the shipped file: 2.0 km of the
    IEEE 123-bus configuration 1 (Z1 0.3061+j0.6271, Z0 0.7736+j1.9372 Ω/mile), 4.16 kV, 5 MVA, 60 Hz;
    zones scaled to the feeder (blinders 1.5 / 2.0 Ω, left 0.2 Ω, no tilt)."""
    assert _settings(FEEDER_ARGS, tmp_path / "feeder.yaml") == 0
    assert yaml.safe_load((tmp_path / "feeder.yaml").read_text()) == yaml.safe_load(FEEDER_RELAYS.read_text())
    mile = 1.609344
    line = _line(complex(0.3061, 0.6271) / mile * 2.0, complex(0.7736, 1.9372) / mile * 2.0, 60.0)
    nominal = dict(f_hz=60.0, v_nominal_ll_v=4160.0, s_nominal_va=5e6)
    relays = {r.relay_id: r for r in load_relays(FEEDER_RELAYS)}
    assert build_settings("td21", relays["td21_time"].params, 4800.0) == TD21Settings.from_line(line, 4800.0, **nominal)
    quad = build_settings("quad", relays["quad"].params, 4800.0)
    want = QuadSettings.from_line(line, 4800.0, **nominal)
    assert replace(quad, zone1=want.zone1, zone2=want.zone2) == want
    assert (quad.zone1.r_lg_ohm, quad.zone1.r_ll_ohm, quad.zone2.r_lg_ohm, quad.zone1.r_left_ohm,
            quad.zone1.tilt_deg, quad.zone2.tilt_lg_deg, quad.zone1.reach, quad.zone2.delay_s) == (
        1.5, 1.5, 2.0, 0.2, 0.0, 0.0, 0.8, 0.3)


def test_ratios_set_the_relay_in_secondary_values_and_it_decides_the_same(tmp_path: Path) -> None:
    """VT 4160:120 and CT 600:5: the relay takes the stream in secondary values (impedances × CT/VT, voltages
    / VT, currents / CT) and trips at the same samples as the primary relay on the primary stream."""
    doc = yaml.safe_load(FEEDER_RELAYS.read_text())
    vt, ct = 4160 / 120, 600 / 5
    for body in doc.values():
        body["ros__parameters"].update(vt_ratio=vt, ct_ratio=ct)
    path = tmp_path / "secondary.yaml"
    path.write_text(yaml.safe_dump(doc))
    primary = {r.relay_id: r.params for r in load_relays(FEEDER_RELAYS)}
    secondary = {r.relay_id: r.params for r in load_relays(path)}
    k = ct / vt
    assert secondary["quad"]["r1_ohm"] == pytest.approx(primary["quad"]["r1_ohm"] * k)
    assert secondary["quad"]["zone1.r_lg_ohm"] == pytest.approx(1.5 * k)
    assert secondary["quad"]["i_min_a"] == pytest.approx(primary["quad"]["i_min_a"] / ct)
    assert secondary["td21_time"]["dv_pickup_v"] == pytest.approx(primary["td21_time"]["dv_pickup_v"] / vt)
    assert secondary["td21_time"]["e_threshold_vs"] == pytest.approx(primary["td21_time"]["e_threshold_vs"] / vt)
    assert secondary["quad"]["zone1.reach"] == 0.8 and secondary["quad"]["f_hz"] == 60.0
    cmap = parse_channel_map(ATP_MAP)
    batches = list(comtrade_batches(ATP_CFG, cmap, 4800.0, batch_size=4))
    for relay_id, kind in (("td21_time", "td21"), ("quad", "quad")):
        decided = []
        for params, v_scale, i_scale in ((primary[relay_id], 1.0, 1.0), (secondary[relay_id], 1 / vt, 1 / ct)):
            channel = RelayChannel(kind, params, fs_hz=4800.0)
            out = [(d.event.element, d.sample, d.event.loops, d.event.operate)
                   for b in batches for d in channel.feed(replace(b, v=b.v * v_scale, i=b.i * i_scale)).decisions]
            decided.append(out)
        assert decided[0] and decided[0] == decided[1], relay_id


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["quad"]["ros__parameters"]["zone1"].update(reach=2.0),
     "relay 'quad': zone1.reach = 2.0 is out of range; allowed: (0, 1.5) of the line"),
    (lambda d: d["td21_time"]["ros__parameters"].update(k_restraint=0.5),
     "relay 'td21_time': k_restraint = 0.5 is out of range; allowed: >= 1"),
    (lambda d: d["td21_time"]["ros__parameters"].update(f_hz=55.0),
     "relay 'td21_time': f_hz = 55.0 is out of range; allowed: 50 or 60"),
    (lambda d: d["td21_time"]["ros__parameters"].update(cutoff_hz=3000.0),
     "relay 'td21_time': cutoff_hz = 3000.0 is out of range; allowed: (50.0, 2500.0) Hz"),
    (lambda d: d["quad"]["ros__parameters"].update(ct_ratio=0.0),
     "relay 'quad': ct_ratio = 0.0 is out of range; allowed: [1, 100000]"),
    (lambda d: d["quad"]["ros__parameters"].update(kind="mho"), "relay 'quad': kind = 'mho'; choose one of td21, quad"),
    (lambda d: d["quad"]["ros__parameters"].update(reach_km=80), "relay 'quad': unknown setting 'reach_km' for a quad"),
    (lambda d: d["td21_time"]["ros__parameters"].update(p_cycles="two"), "relay 'td21_time': p_cycles = 'two' must be a number"),
    (lambda d: d.update({"2nd": d.pop("quad")}), "relay '2nd': a relay's name is its ROS node name"),
])
def test_a_setting_out_of_range_is_refused_in_one_line_naming_it(tmp_path: Path, edit, message: str) -> None:
    doc = yaml.safe_load(DEFAULT_RELAYS_FILE.read_text())
    edit(doc)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SettingsFileError) as exc:
        load_relays(path)
    assert message in str(exc.value) and "\n" not in str(exc.value)
    assert str(exc.value).startswith(str(path))


def test_a_file_that_is_not_a_relays_file_is_refused_in_one_line(tmp_path: Path) -> None:
    for text, message in (("td21: [1, 2", "not YAML"), ("", "one top-level key per relay"),
                          ("q: {kind: quad}", "expected `q: {ros__parameters:")):
        (tmp_path / "x.yaml").write_text(text)
        with pytest.raises(SettingsFileError, match=message):
            load_relays(tmp_path / "x.yaml")
    with pytest.raises(SettingsFileError, match="cannot read the relays file"):
        load_relays(tmp_path / "missing.yaml")


@pytest.mark.parametrize("argv, message", [
    (["--line-z1", "1+j5", "--line-z0", "3+j15", "--length", "10", "--f", "55"], "--f 55 is out of range; allowed: 50 or 60"),
    (["--line-z1", "1+j5", "--line-z0", "3+j15", "--length", "-1", "--f", "50"], "--length -1 is out of range"),
    (["--line-z1", "1-j5", "--line-z0", "3+j15", "--length", "10", "--f", "50"], "R and X must both be positive"),
    (["--line-z1", "1+j5", "--line-z0", "3+j15", "--length", "10", "--f", "50", "--vt", "0.5"],
     "--vt '0.5' = 0.5 is out of range; allowed: [1, 100000]"),
    (["--line-z1", "1+j5", "--line-z0", "3+j15", "--length", "10", "--f", "50", "--set", "zone1.reach=1.7"],
     "zone1.reach = 1.7 is out of range; allowed: (0, 1.5) of the line"),
    (["--line-z1", "1+j5", "--line-z0", "3+j15", "--length", "10", "--f", "50", "--set", "reach_km=1"],
     "--set reach_km: no relay has such a setting"),
    (["--line-z1", "1+j5", "--length", "10", "--f", "50"], "missing --line-z0"),
])
def test_scripts_settings_refuses_bad_input_in_one_line(tmp_path: Path, capsys, argv: list[str], message: str) -> None:
    assert _settings(argv, tmp_path / "r.yaml") == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and err.startswith("settings: error: ")
    assert not (tmp_path / "r.yaml").exists()


# --- --relays in the tools ------------------------------------------------------------------------------------

def _one_relay_file(tmp_path: Path) -> Path:
    """Only a TD21 with K = 1.1 under its own id: a relays file other than the lab's."""
    doc = yaml.safe_load(DEFAULT_RELAYS_FILE.read_text())
    params = doc["td21_time"]["ros__parameters"]
    params["k_restraint"] = 1.1
    path = tmp_path / "k11.yaml"
    path.write_text(yaml.safe_dump({"td21_k11": {"ros__parameters": params}}))
    return path


@pytest.mark.ros
@pytest.mark.slow
def test_scripts_run_runs_the_relays_of_the_file(tmp_path: Path) -> None:
    done = run_on_own_domain([sys.executable, "-m", "iq_lab.graph", "--open-loop", "--no-record", "--source", "SG",
                              "--mf", "0.5", "--rf", "0", "--duration", "0.35", "--relays", str(_one_relay_file(tmp_path)),
                              "--out", str(tmp_path / "run")])
    assert done.returncode == 0, done.stderr[-3000:]
    rows = list(csv.DictReader((tmp_path / "run" / "comparison.csv").open()))
    assert [(r["relay"], r["element"], r["verdict"]) for r in rows] == [("td21_k11", "td21.zone1", "correct trip")]


def _reach_file(tmp_path: Path, reach: float) -> Path:
    """A TD21 and a quadrilateral whose zone 1 reaches `reach` of the line (the lab's: 0.8)."""
    doc = yaml.safe_load(DEFAULT_RELAYS_FILE.read_text())
    td21, quad = doc["td21_time"]["ros__parameters"], doc["quad"]["ros__parameters"]
    td21["reach"] = quad["zone1"]["reach"] = reach
    path = tmp_path / f"reach{reach:g}.yaml"
    path.write_text(yaml.safe_dump({"td21_far": {"ros__parameters": td21}, "quad_far": {"ros__parameters": quad}}))
    return path


@pytest.mark.ros
@pytest.mark.slow
def test_each_element_is_judged_against_its_own_reach_live_and_in_the_sweep(tmp_path: Path) -> None:
    """Zone 1 set to 0.9 of the line: a fault at 0.85 is internal for it (it was judged against 0.8, external).
    The relays state their zones (RelayState.reach_m / delay_s) and the logger judges by them; the sweep by the
    settings it ran; both give the same rows."""
    from iq_lab.sweep import SweepCase, run_case

    relays_file = _reach_file(tmp_path, 0.9)
    done = run_on_own_domain([sys.executable, "-m", "iq_lab.graph", "--open-loop", "--no-record", "--source", "SG",
                              "--mf", "0.85", "--rf", "0", "--duration", "0.35", "--relays", str(relays_file),
                              "--out", str(tmp_path / "run")])
    assert done.returncode == 0, done.stderr[-3000:]
    live = {(r["relay"], r["element"]): (r["expected"], r["verdict"])
            for r in csv.DictReader((tmp_path / "run" / "comparison.csv").open())}
    assert live[("td21_far", "td21.zone1")][0] == "internal"
    assert live[("quad_far", "quad.zone1")][0] == "internal"
    assert live[("quad_far", "quad.zone2")][0] == "not required"  # zone 2's 300 ms outlast this run's fault
    swept = {(r.relay, r.element): (r.expected, r.verdict)
             for r in run_case(SweepCase("SG", "ABCG", 0.85, 0.0, 0.0), relays=load_relays(relays_file)).rows}
    assert swept == live
    # A solid SG fault 5 % inside the reach: every zone-1 element trips (not a knife-edge).
    assert {live[k][1] for k in [("td21_far", "td21.zone1"), ("quad_far", "quad.zone1")]} == {"correct trip"}


@pytest.mark.parametrize("module", ["iq_lab.graph", "iq_relay.replay", "iq_lab.sweep"])
def test_every_tool_refuses_a_bad_relays_file_in_one_line_before_anything_starts(tmp_path: Path, module: str) -> None:
    doc = yaml.safe_load(DEFAULT_RELAYS_FILE.read_text())
    doc["quad"]["ros__parameters"]["zone1"]["r_lg_ohm"] = -3.0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    args = {"iq_lab.graph": [], "iq_relay.replay": [str(ATP_CFG), "--channel-map", ATP_MAP],
            "iq_lab.sweep": ["--out", str(tmp_path / "sweep")]}[module]
    done = subprocess.run([sys.executable, "-m", module, *args, "--relays", str(bad)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"{module.split('.')[1].replace('graph', 'run')}: error: {bad}: relay 'quad': zone1.r_lg_ohm = -3.0 is out "
        "of range; allowed: > 0"]


def test_the_sweep_runs_the_relays_of_the_file_and_the_default_file_gives_todays_rows(tmp_path: Path) -> None:
    from iq_lab.sweep import SweepCase, SweepSpec, read_results, run_case, run_sweep

    case = SweepCase("SG", "ABCG", 0.5, 0.0, 0.0)
    assert run_case(case).rows == run_case(case, relays=load_relays(DEFAULT_RELAYS_FILE)).rows
    spec = SweepSpec(sources=("SG",), m_f=(0.5,), r_f_ohm=(0.0,))
    path = run_sweep(spec, tmp_path / "s", workers=1, progress=False, relays_file=_one_relay_file(tmp_path))
    assert [(r.relay, r.element, r.verdict) for r in read_results(path)] == [("td21_k11", "td21.zone1", "correct trip")]
    # Resumed with the same file: the case is complete, nothing runs again.
    again = run_sweep(spec, tmp_path / "s", workers=1, progress=False, relays_file=_one_relay_file(tmp_path))
    assert len(read_results(again)) == 1


# --- the judgement without truth ------------------------------------------------------------------------------

def test_without_truth_nothing_is_judged_but_a_known_inception_gives_trip_times() -> None:
    case = CaseInfo("rec", "COMTRADE", "unknown", 0.0, 0.0, 0.0, 4800.0, None)
    row = judge(case, "quad", "quad.zone1", "", 900)
    assert (row.expected, row.verdict, row.trip_time_ms) == ("unknown", "not judged", None)
    row = judge(replace(case, inception_sample=800), "quad", "quad.zone1", "", 900)
    assert (row.expected, row.verdict, row.trip_time_ms) == ("unknown", "not judged", pytest.approx(100 / 4.8))


# --- the third-party record judged against its own truth ---------------------------------------------------------

def _replay(tmp_path: Path, name: str, *extra: str) -> tuple[subprocess.CompletedProcess[str], list[dict[str, str]]]:
    out = tmp_path / name
    done = run_on_own_domain([sys.executable, "-m", "iq_relay.replay", str(ATP_CFG), "--channel-map", ATP_MAP,
                              "--out", str(out), *extra])
    assert done.returncode == 0, done.stderr[-3000:]
    return done, list(csv.DictReader((out / "comparison.csv").open()))


def _verdicts(rows: list[dict[str, str]]) -> dict[str, tuple[str, str, str]]:
    return {f"{r['relay']}/{r['element']}": (r["expected"], r["verdict"], r["trip_time_ms"]) for r in rows}


@pytest.mark.ros
@pytest.mark.slow
def test_the_third_party_record_with_its_feeder_settings_is_judged_against_fault_at(tmp_path: Path) -> None:
    done, rows = _replay(tmp_path, "truth", "--relays", str(FEEDER_RELAYS), "--fault-at", str(ATP_FAULT_AT_S),
                         "--expect", "internal")
    got = _verdicts(rows)
    assert {k: v[:2] for k, v in got.items()} == {
        "quad/quad.zone1": ("internal", "correct trip"), "quad/quad.zone2": ("not required", "not judged"),
        "td21_threshold/td21.zone1": ("internal", "correct trip"), "td21_time/td21.zone1": ("internal", "correct trip")}
    # Trip times from the inception: every zone-1 element within 30 ms of it (tests/test_comtrade.py asks the same
    # of the cores), none before it; the time criterion needs at least its T_trip of 10 ms.
    times = {k: float(v[2]) for k, v in got.items() if v[2]}
    assert set(times) == {"quad/quad.zone1", "td21_threshold/td21.zone1", "td21_time/td21.zone1"}
    assert all(0.0 < t < 30.0 for t in times.values()) and times["td21_time/td21.zone1"] >= 10.0
    # The settings' 60 Hz wins over the .cfg's 50 Hz, and a warning says so, with what the waveform measures.
    assert "replay: warning: the relays are set for 60 Hz" in done.stderr
    assert "the record's .cfg says lf = 50 Hz: the relays' 60 Hz is used" in done.stderr

    _, rows = _replay(tmp_path, "no_truth", "--relays", str(FEEDER_RELAYS))
    assert {v[1] for v in _verdicts(rows).values()} == {"not judged"}
    assert {v[0] for v in _verdicts(rows).values()} == {"unknown"}


def test_the_frequency_warnings(tmp_path: Path) -> None:
    """The relays' frequency against the .cfg's lf and against the waveform's zero crossings."""
    from iq_relay.replay import _comtrade_truth, build_parser, measured_frequency_hz

    fs = 1e5
    t = np.arange(round(0.2 * fs)) / fs
    assert measured_frequency_hz(np.sin(2 * np.pi * 59.3 * t + 0.4), fs) == pytest.approx(59.3, abs=1e-3)
    assert measured_frequency_hz(np.ones(100), fs) is None

    def warnings(relays: Path, *extra: str) -> list[str]:
        args = build_parser().parse_args([str(ATP_CFG), "--channel-map", ATP_MAP, "--relays", str(relays), *extra])
        f_hz = load_relays(relays)[0].params["f_hz"]
        return _comtrade_truth(args, f_hz)[1]

    # 60 Hz relays, a .cfg saying 50 Hz, a waveform of 60 Hz: one warning, the settings win.
    (w,) = warnings(FEEDER_RELAYS, "--fault-at", str(ATP_FAULT_AT_S))
    assert w.startswith("the relays are set for 60 Hz") and "lf = 50 Hz" in w
    assert "(before --fault-at, 0.15724 s) measure 59.9" in w or "(before --fault-at, 0.15724 s) measure 60.0" in w
    # The lab's 50 Hz relays on it: they agree with the .cfg, but the waveform disagrees with both.
    (w,) = warnings(DEFAULT_RELAYS_FILE)
    assert w.startswith("the waveform's frequency, ") and w.endswith("is not the 50 Hz of both the relays and the "
                                                                       ".cfg's lf")
    # Truth that cannot be: one line each.
    for extra, message in ((["--fault-at", "0.5"], "--fault-at 0.5 is out of range; allowed: [0, 0.40001) s"),
                           (["--expect", "internal"], "--expect internal needs the inception: --fault-at"),
                           (["--expect", "none", "--fault-at", "0.1"], "--expect none says there is no fault")):
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            warnings(FEEDER_RELAYS, *extra)
