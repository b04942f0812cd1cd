"""scripts/maps: the fifteen cases of SPEC §5 drawn and saved, arrays consistent with the model, axes that
hold the |I_s| = 1.2 pu contour, the pu scale, the option checks."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.contour import ContourSet
from scipy.optimize import brentq

from grid_sim.system import DEFAULT_SYSTEM
from iq_lab import maps
from iq_lab.analytical import iq_network_nodal

S = DEFAULT_SYSTEM
CASES = maps.INTERNAL + maps.EXTERNAL


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("maps")
    assert maps.main(["--out", str(out), "--points", "5", "--dpi", "40"]) == 0
    return out


def test_maps_writes_every_case(written):
    assert len(CASES) == 15
    for m_f, r_f in CASES:
        stem = f"map_mf{m_f:g}_rf{r_f:g}"
        assert (written / f"{stem}.png").stat().st_size > 0
        data = np.load(written / f"{stem}.npz")
        assert data["psi_margin_pu"].shape == (5, 5)
        # Every point against the direct nodal solution of the circuit, not the closed forms that drew the
        # map (rows ΔX_s, columns ΔR_s). Catches (tried on a copy): ΔR_s and ΔX_s swapped (the axes span
        # the same range, so the corners agree: the old check of the ΔZs = 0 corner with the same
        # iq_network call passed it), ΔZs drawn as its conjugate.
        for row, dx in enumerate(data["delta_x_ohm"]):
            for col, dr in enumerate(data["delta_r_ohm"]):
                sol = iq_network_nodal(S, m_f=m_f, r_f_ohm=r_f, dz_s_ohm=complex(dr, dx))
                margin = (sol.psi_op - sol.psi_rst) / S.v_base_phase_v
                assert data["psi_margin_pu"][row, col] == pytest.approx(margin, rel=1e-9, abs=1e-12)
                assert data["i_s_pu"][row, col] == pytest.approx(abs(sol.i_s) / S.i_base_a, rel=1e-9)
        assert bool(data["zone1_inside"][0, 0]) == (m_f < 0.8)  # the SG settings hold at ΔZs = 0


def contour_radius_ohm(m_f: float, r_f: float, angle_rad: float) -> float:
    """|ΔZs| along one direction where |I_s| = 1.2 pu, from the nodal solution (not the closed forms)."""
    direction = complex(math.cos(angle_rad), math.sin(angle_rad))

    def excess(rho: float) -> float:
        sol = iq_network_nodal(S, m_f=m_f, r_f_ohm=r_f, dz_s_ohm=rho * direction)
        return abs(sol.i_s) / S.i_base_a - S.i_limit_pu

    return brentq(excess, 0.0, 10.0 * S.z_base_ohm, xtol=1e-9)


def test_the_contour_lies_inside_the_axes_in_every_case(written):
    farthest = 0.0
    for m_f, r_f in CASES:
        data = np.load(written / f"map_mf{m_f:g}_rf{r_f:g}.npz")
        r_axis, x_axis = data["delta_r_ohm"], data["delta_x_ohm"]
        assert r_axis[0] == x_axis[0] == 0.0
        for angle in np.radians(np.linspace(0.0, 90.0, 19)):
            rho = contour_radius_ohm(m_f, r_f, angle)
            farthest = max(farthest, rho)
            # Inside, and clear of the frame (the axes add a margin beyond the farthest point).
            assert rho * math.cos(angle) < 0.95 * r_axis[-1] and rho * math.sin(angle) < 0.95 * x_axis[-1]
        # The contour is on the map (the map's own |I_s| crosses the limit).
        assert data["i_s_pu"].min() < S.i_limit_pu < data["i_s_pu"].max()
    # SPEC §5: the contour lies at |ΔZs| ≈ 80–135 Ω on the 220 kV side, so the old 0–60 Ω grid missed it.
    assert 120.0 < farthest < 135.0
    assert maps.contour_extent_ohm(S, CASES, S.i_limit_pu) == pytest.approx(farthest, rel=1e-3)


def test_the_ranges_hold_the_trajectories_too():
    loop = maps.Trajectory("slipping GFM", np.array([120 + 1j, 90 - 150j, 30 - 175j]))
    (r_lo, r_hi), (x_lo, x_hi) = maps.map_ranges_ohm(S, CASES, trajectories=[loop])
    assert r_lo == 0.0 and x_lo <= -175.0 and r_hi >= 1.1 * maps.contour_extent_ohm(S, CASES, S.i_limit_pu)
    assert all(v % maps.AXIS_STEP_OHM == 0.0 for v in (r_lo, r_hi, x_lo, x_hi))


def test_axes_are_labelled_with_the_side_and_a_pu_scale_of_ohms_over_z_base():
    data = maps.case_maps(S, 0.5, 5.0, 9)
    trajectory = maps.Trajectory("GFM2", np.array([60 + 80j, 20 + 100j]), "C3")
    fig = maps.figure(data, [trajectory])
    fig.canvas.draw()
    z_base = 220e3**2 / 300e6
    assert float(data["z_base_ohm"]) == pytest.approx(z_base)
    panels = [ax for ax in fig.axes if ax.get_xlabel().startswith(r"$\Delta R_s$ (Ω")]
    assert len(panels) == 2
    for ax in panels:
        assert "220 kV side" in ax.get_xlabel() and "220 kV side" in ax.get_ylabel()
        top, right = ax.child_axes
        assert "(pu)" in top.get_xlabel() and "(pu)" in right.get_ylabel()
        assert np.allclose(top.get_xlim(), np.array(ax.get_xlim()) / z_base)
        assert np.allclose(right.get_ylim(), np.array(ax.get_ylim()) / z_base)
        # The 1.2 pu contour and the trajectory are drawn on both panels.
        assert any(isinstance(c, ContourSet) and list(c.levels) == [S.i_limit_pu] for c in ax.collections)
        assert any(np.allclose(line.get_xdata(), [60, 20]) for line in ax.get_lines())


@pytest.mark.parametrize("args, message", [
    (["--points", "1"], "--points must be in 2–2001, got 1"),
    (["--points", "5000"], "--points must be in 2–2001, got 5000"),
    (["--dpi", "5"], "--dpi must be in 20–1200, got 5"),
    (["--dpi", "9999"], "--dpi must be in 20–1200, got 9999"),
    (["--de-pu", "1.5"], "--de-pu must be in [0, 1), got 1.5"),
    (["--points", "ten"], "invalid int value: 'ten'"),
    (["--points", "1e6"], "--points must be in 2–2001, got 1000000"),  # was argparse's bare "invalid int value"
    (["--points", "2.5"], "argument --points: not a whole number: '2.5'"),
    (["--points", "inf"], "argument --points: not a whole number: 'inf'"),
    (["--dpi", "0"], "--dpi must be in 20–1200, got 0"),
    (["--dpi", "1.5e2"], None),  # 150: a whole number in float notation is taken
    (["--de-pu", "nan"], "--de-pu must be in [0, 1), got nan"),
    (["--de-pu", "-0.1"], "--de-pu must be in [0, 1), got -0.1"),
])
def test_options_out_of_range_are_refused(args, message, capsys, tmp_path, monkeypatch):
    written: list[tuple] = []
    monkeypatch.setattr(maps, "_write_maps", lambda *a: written.append(a))  # nothing drawn: options only
    if message is None:
        assert maps.main(["--out", str(tmp_path), *args]) == 0 and written[0][3] == 150
        return
    with pytest.raises(SystemExit) as exc:
        maps.main(["--out", str(tmp_path), *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not written  # refused before anything starts


def test_an_out_it_cannot_create_is_one_line(tmp_path, capsys):
    regular = tmp_path / "file"
    regular.write_text("x")
    with pytest.raises(SystemExit) as exc:
        maps.main(["--out", str(regular / "sub"), "--points", "3", "--dpi", "20"])
    assert exc.value.code == 2
    assert f"maps: error: cannot create --out {regular / 'sub'}: Not a directory" in capsys.readouterr().err
    # A file it cannot write (a directory in the way): one line, exit 1. Tests run as root, to whom a
    # read-only directory is writable.
    out = tmp_path / "maps"
    (out / "map_mf0.2_rf0.npz").mkdir(parents=True)
    assert maps.main(["--out", str(out), "--points", "3", "--dpi", "20"]) == 1
    err = capsys.readouterr().err
    assert err == f"maps: error: cannot write {out / 'map_mf0.2_rf0.npz'}: Is a directory\n"


def test_the_wrapper_gives_one_line_not_a_traceback(tmp_path):
    root = Path(__file__).resolve().parents[1]
    regular = tmp_path / "file"
    regular.write_text("x")
    for args, message in ((["--out", str(tmp_path), "--points", "1e6"], "--points must be in 2–2001"),
                          (["--out", str(regular / "sub")], "cannot create --out")):
        done = subprocess.run([str(root / "scripts" / "maps"), *args], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert [line for line in done.stderr.splitlines() if "error:" in line] == \
            [next(line for line in done.stderr.splitlines() if message in line)]


def test_maps_needs_out(capsys):
    with pytest.raises(SystemExit):
        maps.main([])
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize("fault_type", ["AG", "BC", "BCG"])
def test_an_unbalanced_map_is_the_unbalanced_model_point_by_point(fault_type):
    # scripts/maps --fault: each cell is iq_lab.unbalanced at that ΔZs (in both sequences), judged on the
    # loops the fault involves; the orange contour is the source's own current (no zero sequence: the
    # transformer's grounded star supplies it), and it lies inside the axes.
    from iq_lab.unbalanced import LOOP_NAMES, SequenceSource, unbalanced_network

    system = DEFAULT_SYSTEM
    arrays = maps.case_maps(system, 0.7, 5.0, 9, fault_type=fault_type)
    td21, _ = maps.relay_settings(system)
    loops = [LOOP_NAMES.index(n) for n in maps.FAULTED_LOOPS[fault_type]]
    for row, col in ((0, 0), (4, 7), (8, 3)):
        dz = arrays["delta_r_ohm"][col] + 1j * arrays["delta_x_ohm"][row]
        sol = unbalanced_network(system, fault_type, 0.7, 5.0, SequenceSource((dz, dz)), reach=td21.reach)
        margin = max(sol.psi_op[k] - sol.psi_rst[k] for k in loops) / system.v_base_phase_v
        assert arrays["psi_margin_pu"][row, col] == pytest.approx(margin, rel=1e-12)
        i_source = sol.i - sol.i.sum() / 3.0
        assert arrays["i_s_pu"][row, col] == pytest.approx(np.abs(i_source).max() / system.i_base_a, rel=1e-12)
    i_s = arrays["i_s_pu"]
    assert i_s.min() < system.i_limit_pu < i_s.max()  # the contour is on the map
    assert str(arrays["fault_type"]) == fault_type


def test_the_contour_extent_of_a_set_of_unbalanced_faults_is_the_farthest_of_each_alone():
    # The faults of a set are solved one call each over the whole ΔZs array: each with its own ΔZs.
    faults = [(0.9, 5.0), (0.7, 10.0), (0.2, 0.0)]  # the farthest last: each fault is solved with its own ΔZs
    each = [maps.contour_extent_ohm(DEFAULT_SYSTEM, [f], 1.2, fault_type="BCG") for f in faults]
    assert len(set(each)) == 3
    assert maps.contour_extent_ohm(DEFAULT_SYSTEM, faults, 1.2, fault_type="BCG") == max(each)


def test_maps_of_an_unbalanced_fault_type_are_named_by_it(tmp_path):
    assert maps.main(["--out", str(tmp_path), "--points", "5", "--dpi", "30", "--fault", "BC"]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(names) == len(maps.INTERNAL + maps.EXTERNAL) and all(n.startswith("map_BC_mf") for n in names)
