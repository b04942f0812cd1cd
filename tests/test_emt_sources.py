"""Sources: GFM current limiting in a solid close-in fault, parameter tables, healthy operation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grid_sim.emt import Scenario, simulate
from grid_sim.emt._sources import GFM1_PARAMETERS, GFM2_PARAMETERS
from grid_sim.system import DEFAULT_SYSTEM

I_BASE = DEFAULT_SYSTEM.i_base_a


def _cycle_rms_pu(x: np.ndarray, fs: float) -> np.ndarray:
    n = int(fs / DEFAULT_SYSTEM.f_hz)
    m = len(x) // n * n
    return np.sqrt(np.mean(x[:m].reshape(-1, n, x.shape[1]) ** 2, axis=1)) / I_BASE


def _close_in_fault(source: str) -> np.ndarray:
    rec = simulate(Scenario(source=source, fault_type="ABCG", m_f=0.01, r_f_ohm=0.0, prefault_s=0.1,
                            duration_s=0.6))
    rms = _cycle_rms_pu(rec.i_source, rec.sample_rate_hz)
    assert np.all(np.abs(rms[:4] - 1.0) < 0.01)  # rated current before the fault
    return rms[-10:]  # the last 0.2 s of a 0.5 s fault


def test_gfm1_circular_limiter_settles_at_limit() -> None:
    settled = _close_in_fault("GFM1")
    print(f"GFM1 settled |i| {settled.min():.4f}..{settled.max():.4f} pu")
    assert np.all(np.abs(settled / DEFAULT_SYSTEM.i_limit_pu - 1.0) < 0.03)


def test_gfm2_virtual_impedance_settles_near_limit() -> None:
    settled = _close_in_fault("GFM2")
    print(f"GFM2 settled |i| {settled.min():.4f}..{settled.max():.4f} pu")
    # The adaptive impedance is a soft limit: near, not exactly at, 1.2 pu.
    assert np.all(np.abs(settled / DEFAULT_SYSTEM.i_limit_pu - 1.0) < 0.05)


def test_gfm2_virtual_impedance_sized_for_the_limit() -> None:
    # At |i| = i_limit the impedance plus Zs + Zt drops the whole reference voltage (bolted fault at bus 1).
    v_ref = 1.0
    k = GFM2_PARAMETERS.k_vi(DEFAULT_SYSTEM, v_ref)
    r_v = k * (DEFAULT_SYSTEM.i_limit_pu**2 - GFM2_PARAMETERS.i_threshold_pu**2)
    z_v = complex(r_v, r_v * math.tan(DEFAULT_SYSTEM.line_angle_rad))
    z_out = (DEFAULT_SYSTEM.z_source_ohm + DEFAULT_SYSTEM.z_transformer_ohm) / DEFAULT_SYSTEM.z_base_ohm
    assert abs(z_v + z_out) * DEFAULT_SYSTEM.i_limit_pu == pytest.approx(v_ref, rel=1e-9)
    assert math.degrees(math.atan2(z_v.imag, z_v.real)) == pytest.approx(80.7, abs=0.1)


def test_parameter_tables_follow_the_cited_models() -> None:
    for p in (GFM1_PARAMETERS, GFM2_PARAMETERS):
        assert (p.m_p, p.k_q) == (0.02, 0.05)
        assert (p.l_f_pu, p.r_f_pu, p.c_f_pu) == (0.15, 0.005, 0.066)
    assert GFM1_PARAMETERS.circular_limit and not GFM1_PARAMETERS.virtual_impedance
    assert GFM2_PARAMETERS.virtual_impedance and not GFM2_PARAMETERS.circular_limit


@pytest.mark.parametrize("source", ["GFM1", "GFM2"])
def test_unbalanced_faults_stay_bounded(source: str) -> None:
    rec = simulate(Scenario(source=source, fault_type="BC", m_f=0.3, r_f_ohm=2.0, prefault_s=0.05,
                            duration_s=0.3))
    assert np.all(np.isfinite(rec.v)) and np.all(np.isfinite(rec.i_source))
    assert _cycle_rms_pu(rec.i_source, rec.sample_rate_hz).max() < 2.0
