"""SG source, balanced faults: the EMT fault current against ngspice, an EMT reference nobody here wrote.

For a balanced fault on a transposed line only the positive sequence is excited, so one phase of
the network with the positive-sequence data is exact: EMF, Zs + Zt, the line sections, the fault
switch and R_f, Zg, grid EMF. Each section is ngspice's own lossless transmission line (T) with
its series resistance lumped half at each end (the simulator lumps R/4, R/2, R/4 and interpolates
its history: different discretisations of the same distributed line). ngspice's lossy LTRA line
agreed to 0.04 % for the bolted case, but its convolution cost grows with the square of the
simulated time and it stalled after the resistive fault; chains of T pieces stall ngspice's step
control ("timestep too small"), so one piece per section it is.

ngspice starts from rest at a rising zero of the pre-fault relay current, which leaves almost no
DC offset to decay, and runs two cycles before our t = 0. Its switch closes through a 10 µs
control ramp (1 mΩ on, 1 MΩ off). The relay current is measured at the EMF (the same series
current): a 0 V sense source between the inductor and the line stalls the step control. Its waveform passes the simulator's own anti-alias FIR, so both
are the same band-limited quantity.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from grid_sim.emt import Scenario, Simulator
from grid_sim.system import DEFAULT_SYSTEM, operating_point

_SEGMENTS = 1
RUN_IN_CYCLES = 2  # ngspice runs this long (plus the phase shift below) before our t = 0
FAULT_S = 0.07  # simulated fault duration (the first cycle is not compared)


def _ngspice() -> str:
    exe = shutil.which("ngspice")
    if exe is None:
        pytest.fail("ngspice not found on PATH: install the Debian package `ngspice` (scripts/setup does)")
    return exe


def _run_in_s() -> float:
    """ngspice time of our t = 0: a rising zero of the relay current, ≥ RUN_IN_CYCLES before."""
    s = DEFAULT_SYSTEM
    i1 = operating_point(s).i_bus1
    # i(t) = √2|I| cos(ωt + φ) rises through zero at ωt + φ = −π/2 (mod 2π).
    t_zero = ((-0.5 * math.pi - np.angle(i1)) % (2.0 * math.pi)) / s.omega
    return RUN_IN_CYCLES / s.f_hz + (1.0 / s.f_hz - t_zero)


def _netlist(m_f: float, r_f_ohm: float, t_fault_s: float, t_end_s: float, out: Path) -> str:
    s = DEFAULT_SYSTEM
    op = operating_point(s)
    w = s.omega
    run_in = _run_in_s()
    ln = s.line
    zs = s.z_source_ohm + s.z_transformer_ohm
    zg = s.z_grid_ohm

    def sine(phasor: complex) -> str:
        # √2|X| cos(ωt + φ) = √2|X| sin(ω t_ng + φ − ω run_in + 90°), t = t_ng − run_in.
        phase = math.degrees(np.angle(phasor) - w * run_in) + 90.0
        return f"SIN(0 {math.sqrt(2.0) * abs(phasor):.9g} {s.f_hz} 0 0 {phase:.9g})"

    zc = math.sqrt(ln.l1_h_per_km / ln.c1_f_per_km)

    def section(name: str, a: str, b: str, length_km: float) -> str:
        seg = length_km / _SEGMENTS
        r_half = ln.r1_ohm_per_km * seg / 2.0
        td = seg * math.sqrt(ln.l1_h_per_km * ln.c1_f_per_km)
        lines, node = [], a
        for k in range(_SEGMENTS):
            x, y = f"{name}x{k}", (b if k == _SEGMENTS - 1 else f"{name}n{k}")
            yi = f"{name}y{k}"
            lines += [f"R{name}a{k} {node} {x} {r_half:.9g}",
                      f"T{name}{k} {x} 0 {yi} 0 Z0={zc:.9g} TD={td:.9g}",
                      f"R{name}b{k} {yi} {y} {r_half:.9g}"]
            node = y
        return "\n".join(lines)

    t_on = run_in + t_fault_s
    return f"""* per-phase positive-sequence network, SPEC §1
Ves es0 0 {sine(op.e_source)}
Vsense es0 es 0
Rs es n1 {zs.real:.9g}
Ls n1 bus1 {zs.imag / w:.9g}
{section("a", "bus1", "f", m_f * ln.length_km)}
{section("b", "f", "b2", (1.0 - m_f) * ln.length_km)}
Sf f nf ctl 0 swf
.model swf sw vt=0.5 ron=1e-3 roff=1e6
Vctl ctl 0 PWL(0 0 {t_on - 5e-6:.9g} 0 {t_on + 5e-6:.9g} 1)
Vfs nf nf2 0
Rf nf2 0 {max(r_f_ohm, 1e-6):.9g}
Rg b2 n2 {zg.real:.9g}
Lg n2 eg {zg.imag / w:.9g}
Veg eg 0 {sine(op.e_grid)}
.options reltol=1e-5 abstol=1e-6 vntol=1e-4
.control
set wr_singlescale
tran 10u {run_in + t_end_s:.9g} 0 10u
wrdata {out} i(vfs) i(vsense)
quit
.endc
.end
"""


@pytest.mark.parametrize("m_f, r_f_ohm", [(0.5, 0.0), (0.7, 5.0)])
def test_fault_current_matches_ngspice(tmp_path: Path, m_f: float, r_f_ohm: float) -> None:
    exe = _ngspice()
    sc = Scenario(source="SG", fault_type="ABCG", m_f=m_f, r_f_ohm=r_f_ohm, prefault_s=0.01,
                  inception_deg=30.0, duration_s=0.03 + FAULT_S)
    sim = Simulator(sc)
    rec = sim.advance(sc.n_samples)
    t_inc = sim.fault_inception_s
    out = tmp_path / "ng.txt"
    (tmp_path / "net.cir").write_text(_netlist(m_f, r_f_ohm, t_inc, sc.duration_s + 0.003, out))
    subprocess.run([exe, "-b", str(tmp_path / "net.cir")], check=True, capture_output=True, timeout=600)
    data = np.loadtxt(out)
    t_ng = data[:, 0] - _run_in_s()
    # Band-limit the reference exactly as the simulator does: onto its internal grid, same FIR.
    taps = sim.fir_taps
    half = (taps.size - 1) // 2
    t_int = np.arange(-half, sc.n_samples * sim.steps_per_sample + half + 1) * sim.dt_s
    for col, name, sim_wave in ((1, "fault", rec.i_fault[:, 0]), (2, "relay", rec.i[:, 0])):
        ref_int = np.interp(t_int, t_ng, data[:, col])
        ref = np.convolve(ref_int, taps, mode="valid")[::sim.steps_per_sample][:sc.n_samples]
        after = rec.t_s >= t_inc + 1.0 / DEFAULT_SYSTEM.f_hz
        err = np.sqrt(np.mean((sim_wave[after] - ref[after]) ** 2) / np.mean(ref[after] ** 2))
        print(f"m_f={m_f} R_f={r_f_ohm} {name} current: RMS error {100 * err:.3f} %")
        assert err < 0.02
