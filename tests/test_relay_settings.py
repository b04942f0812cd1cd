"""Settings are validated objects: a value out of range names the setting and its range."""

from __future__ import annotations

import math

import pytest

from grid_sim.system import DEFAULT_SYSTEM
from iq_relay.core import (FrontEndSettings, QuadSettings, RelayError, SettingError, TD21Settings,
                           ZoneSettings)

LINE = DEFAULT_SYSTEM.line


def td21(fs_hz=5000.0, **overrides):
    return TD21Settings.from_line(LINE, fs_hz, **overrides)


def test_td21_defaults_follow_spec():
    s = td21()
    assert (s.reach, s.k_restraint, s.p_cycles, s.t_trip_s, s.criterion) == (0.8, 1.0, 2, 0.010, "time")
    assert s.r1_ohm == pytest.approx(7.14) and s.l1_h == pytest.approx(0.1384)
    assert s.r0_ohm == pytest.approx(30.0) and s.l0_h == pytest.approx(0.4138)
    assert s.frontend.samples_per_cycle == 100 and s.frontend.memory_samples == 200
    assert s.trip_samples == 50 and s.frontend.cutoff_hz == 450.0 and s.frontend.freeze_memory


@pytest.mark.parametrize("name, value, allowed", [
    ("reach", 0.0, "(0, 1.5)"),
    ("reach", 1.5, "(0, 1.5)"),
    ("p_cycles", 0, ">= 1"),
    ("k_restraint", 0.99, ">= 1"),
    ("t_trip_s", 0.0, "> 0"),
    ("t_trip_s", -0.01, "> 0"),
    ("fs_hz", 4990.0, "integer multiple"),
    ("criterion", "slope", "one of"),
    ("e_threshold_vs", 0.0, "> 0"),
    ("hold_time_s", 0.0, "> 0"),
    ("cutoff_hz", 2600.0, "fs_hz / 2"),
    ("r1_ohm", -1.0, "> 0"),
    ("guard_s", 0.0, "at least 2 samples"),
])
def test_td21_out_of_range_names_setting_and_range(name, value, allowed):
    with pytest.raises(SettingError) as info:
        td21(**{name: value})
    assert name in str(info.value) and allowed in str(info.value)
    assert isinstance(info.value, RelayError) and isinstance(info.value, ValueError)


def test_frontend_rejects_non_integer_samples_per_cycle():
    with pytest.raises(SettingError, match="fs_hz"):
        FrontEndSettings(fs_hz=4096.0, dv_pickup_v=1.0, di_pickup_a=1.0)
    assert FrontEndSettings(fs_hz=4000.0, dv_pickup_v=1.0, di_pickup_a=1.0).samples_per_cycle == 80


def test_quad_defaults_and_k0():
    q = QuadSettings.from_line(LINE, 5000.0)
    z1, z0 = LINE.z1_ohm(50.0), LINE.z0_ohm(50.0)
    assert q.k0 == pytest.approx((z0 - z1) / (3 * z1))
    assert (q.zone1.reach, q.zone1.delay_s, q.zone2.reach, q.zone2.delay_s) == (0.8, 0.010, 1.2, 0.300)
    assert (q.zone1.dir_min_deg, q.zone1.dir_max_deg) == (-15.0, 115.0)
    assert q.i_min_a == pytest.approx(0.1 * DEFAULT_SYSTEM.i_base_a)


@pytest.mark.parametrize("name, value", [("reach", 1.6), ("tilt_deg", 50.0), ("r_lg_ohm", 0.0),
                                         ("r_ll_ohm", math.inf), ("r_left_ohm", -1.0), ("delay_s", -0.1)])
def test_zone_out_of_range(name, value):
    good = dict(reach=0.8, tilt_deg=0.0, r_lg_ohm=10.0, r_ll_ohm=10.0, r_left_ohm=1.0, delay_s=0.0)
    with pytest.raises(SettingError, match=name):
        ZoneSettings(**{**good, name: value})


def test_quad_out_of_range():
    with pytest.raises(SettingError, match="i_min_a"):
        QuadSettings.from_line(LINE, 5000.0, i_min_a=0.0)
    with pytest.raises(SettingError, match="fs_hz"):
        QuadSettings.from_line(LINE, 5001.0)
