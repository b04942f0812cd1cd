"""Maps of the analytical IQ network (SPEC §5) over the GFM's added source impedance ΔZs.

For each fault case (m_f, R_f), over a grid of ΔR_s, ΔX_s (Ω on the 220 kV
side, with a second scale in pu of the 300 MVA, 220 kV base): ψ_op − ψ_rst of
the TD21 element (positive: it operates) and whether the steady-state
apparent impedance settles inside quadrilateral zone 1, with the contour
|I_s| = 1.2 pu (the GFM limiters' target) on top. The axes are sized from the
model so that this contour lies inside them in every case of the set (on the
220 kV side it lies at |ΔZs| ≈ 80–135 Ω for this system; the paper's 0–60 Ω
read on the 66 kV side, 0–670 Ω here). Writes one PNG and one .npz of the
arrays per case.

    python -m iq_lab.maps --out DIR        (or scripts/maps --out DIR)
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from grid_sim.system import DEFAULT_SYSTEM, ZONE1_REACH, TestSystem
from iq_relay.core import QuadSettings, TD21Settings, zone_contains
from iq_lab.analytical import IQSolution, iq_network, prefault

__all__ = ["INTERNAL", "EXTERNAL", "SteadyState", "Trajectory", "relay_settings", "steady_state", "unbalanced_state",
           "FAULTED_LOOPS", "MAP_FAULTS", "contour_extent_ohm",
           "map_ranges_ohm", "case_maps", "figure", "draw", "main"]

# SPEC §5: nine internal and six external cases.
INTERNAL = [(m_f, r_f) for m_f in (0.2, 0.5, 0.7) for r_f in (0.0, 5.0, 10.0)]
EXTERNAL = [(m_f, r_f) for m_f in (0.81, 0.9) for r_f in (0.0, 5.0, 10.0)]
# Axis ends fall on multiples of this (a round number of ohms reads well on both scales: 20 Ω = 0.124 pu),
# after a 10 % margin beyond the farthest point of the contour, so the contour never touches the frame.
AXIS_STEP_OHM = 20.0
AXIS_MARGIN = 0.10
# A trajectory that leaves the window by less than 5 % of it (an SG's ΔZs ≈ 0 dithering about the corner,
# a GFM's first cycle) does not widen it: its markers are drawn unclipped.
TRAJECTORY_SLACK = 0.05
# Limits of scripts/maps' options: two points make the coarsest grid that has cells at all, 2001 per axis
# (4 M cells) keeps one map within a few seconds and ~100 MB; 20–1200 dpi spans a thumbnail to print.
POINTS_RANGE = (2, 2001)
DPI_RANGE = (20, 1200)


class SteadyState(NamedTuple):
    """The analytical steady state of a balanced fault and what the relays make of it."""

    solution: IQSolution
    td21_operates: Any  # ψ_op > ψ_rst (SPEC §3: the running sum then grows on average)
    zone1_inside: Any  # the steady-state apparent impedance lies inside quadrilateral zone 1


class Trajectory(NamedTuple):
    """A source's estimated ΔZs(t) (Ω, 220 kV side), from one cycle after inception to the end of the run."""

    label: str
    delta_z_s_ohm: np.ndarray
    color: str = "k"
    linestyle: str = "-"


def relay_settings(system: TestSystem) -> tuple[TD21Settings, QuadSettings]:
    """The relays' default settings for the system's line (the sweep's relays use the same from_line defaults).

    The rate only sets the cores' sample counts; reach, K and the zone geometry do not depend on it.
    """
    fs_hz = 100.0 * system.f_hz
    td21 = TD21Settings.from_line(system.line, fs_hz, f_hz=system.f_hz, v_nominal_ll_v=system.v_base_ll_v)
    quad = QuadSettings.from_line(system.line, fs_hz, f_hz=system.f_hz, v_nominal_ll_v=system.v_base_ll_v,
                                  s_nominal_va=system.s_base_va)
    return td21, quad


def steady_state(system: TestSystem, m_f: Any, r_f_ohm: Any, dz_s_ohm: Any = 0.0, de_s_v: Any = 0.0) -> SteadyState:
    """SPEC §5 closed forms at ΔZs (and ΔE_s), judged with the relays' default settings; arrays broadcast.

    In a balanced fault I_0 = 0, so every loop sees V_1/I_1; zone 1 is tested on the phase-to-phase
    loops, the ones the phase selection lets take part (core/_settings.py), on both loop types without it.
    """
    td21, quad = relay_settings(system)
    sol = iq_network(system, m_f=m_f, r_f_ohm=r_f_ohm, dz_s_ohm=dz_s_ohm, de_s_v=de_s_v, reach=td21.reach,
                     k_restraint=td21.k_restraint)
    inside = zone_contains(quad.zone1, quad.z1_ohm, sol.apparent_impedance_ohm, False)
    if not quad.phase_selection:
        inside = inside | zone_contains(quad.zone1, quad.z1_ohm, sol.apparent_impedance_ohm, True)
    return SteadyState(sol, sol.psi_op > sol.psi_rst, inside)


# The loops a fault of each type involves (those that must see it), and whether each is a ground loop.
FAULTED_LOOPS = {"AG": ("AG",), "BC": ("BC",), "BCG": ("BG", "CG", "BC")}
MAP_FAULTS = ("ABCG", *FAULTED_LOOPS)


def unbalanced_state(system: TestSystem, fault_type: str, m_f: float, r_f_ohm: float, dz_s_ohm: Any = 0.0,
                     de_s_v: Any = 0.0) -> dict[str, Any]:
    """An unbalanced fault (iq_lab.unbalanced) at ΔZs in both the positive and the negative sequence (a
    limiter acting on the whole current, as GFM1's) and ΔE_s in the positive one, judged on the loops the
    fault involves: the largest ψ_op − ψ_rst of them (the element trips on any), whether any of their
    steady-state apparent impedances lies in zone 1, the source's largest phase current, and the first
    faulted loop's apparent impedance."""
    from iq_lab.unbalanced import LOOP_NAMES, SequenceSource, unbalanced_network

    td21, quad = relay_settings(system)
    sol = unbalanced_network(system, fault_type, m_f, r_f_ohm, SequenceSource((dz_s_ohm, dz_s_ohm), (de_s_v, 0j)),
                             reach=td21.reach, k_restraint=td21.k_restraint)
    loops = [LOOP_NAMES.index(n) for n in FAULTED_LOOPS[fault_type]]
    z = sol.apparent_impedance_ohm
    inside = np.any([zone_contains(quad.zone1, quad.z1_ohm, z[k], LOOP_NAMES[k].endswith("G")) for k in loops],
                    axis=0)
    return dict(psi_margin_v=np.max((sol.psi_op - sol.psi_rst)[loops], axis=0), zone1_inside=inside,
                i_s_a=_source_current_a(sol.i), apparent_impedance_ohm=z[loops[0]])


def _source_current_a(i_relay: np.ndarray) -> Any:
    """The source's largest phase current: the relay's without its zero sequence, which the Δ/Y0
    transformer's grounded star supplies and the inverter behind the Δ never carries."""
    return np.abs(i_relay - i_relay.sum(axis=0) / 3.0).max(axis=0)


def _current_a(system: TestSystem, fault_type: str, m_f: Any, r_f: Any, dz: Any, de: Any) -> Any:
    """The source's largest phase current (A RMS) in the fault steady state (_source_current_a)."""
    if fault_type == "ABCG":
        return np.abs(iq_network(system, m_f=m_f, r_f_ohm=r_f, dz_s_ohm=dz, de_s_v=de).i_s)
    from iq_lab.unbalanced import SequenceSource, unbalanced_network

    # m_f and R_f of shape (F, 1, ...), ΔZs of (1 or F, ...), as contour_extent_ohm lays them out: one call a
    # fault case (the model takes m_f and R_f as scalars, ΔZs as an array).
    faults = list(zip(np.ravel(m_f), np.ravel(r_f)))
    dz = np.broadcast_to(np.asarray(dz, dtype=complex), (len(faults), *np.shape(dz)[1:]))
    return np.stack([_source_current_a(unbalanced_network(system, fault_type, float(m), float(r),
                                                          SequenceSource((dz[k], dz[k]), (de, 0j))).i)
                     for k, (m, r) in enumerate(faults)])


def _emf_reduction_v(system: TestSystem, de_pu: float) -> complex:
    """ΔE_s of de_pu at the pre-fault EMF's angle, V RMS."""
    e_pre = prefault(system).e_source
    return de_pu * system.v_base_phase_v * e_pre / abs(e_pre)


def contour_extent_ohm(system: TestSystem, faults: Iterable[tuple[float, float]], i_limit_pu: float,
                       de_pu: float = 0.0, n_angles: int = 91, fault_type: str = "ABCG") -> float:
    """The largest |ΔZs| with ΔR_s, ΔX_s ≥ 0 on the contour |I_s| = i_limit_pu, over the faults (m_f, R_f).

    Along each direction of ΔZs the current falls from the fault current at ΔZs = 0 towards zero; the
    farthest crossing of the limit is found by a scan and refined by bisection. 0 when no fault crosses it.
    """
    faults = np.array(list(faults), dtype=float)
    if faults.size == 0:
        return 0.0
    m_f, r_f = faults[:, 0, None, None], faults[:, 1, None, None]
    direction = np.exp(1j * np.linspace(0.0, 0.5 * math.pi, n_angles))[None, :, None]
    de_s_v = _emf_reduction_v(system, de_pu)
    i_limit_a = i_limit_pu * system.i_base_a

    def excess(rho: np.ndarray) -> np.ndarray:
        return _current_a(system, fault_type, m_f, r_f, rho * direction, de_s_v) - i_limit_a

    # Out to 100 pu, where |I_s| is far below any limit (the source branch is nearly open).
    rho = np.concatenate([[0.0], system.z_base_ohm * np.geomspace(1e-3, 100.0, 300)])[None, None, :]
    above = excess(rho) > 0.0
    crossing = above[..., :-1] & ~above[..., 1:]
    if not crossing.any():
        return 0.0
    last = crossing.shape[-1] - 1 - np.argmax(crossing[..., ::-1], axis=-1)  # the farthest crossing per direction
    lo = np.where(crossing.any(axis=-1), np.take(rho[0, 0], last), 0.0)[..., None]
    hi = np.where(crossing.any(axis=-1), np.take(rho[0, 0], last + 1), 0.0)[..., None]
    for _ in range(50):  # the scan's bracket is below 5 % wide: 50 halvings leave ~1e-15 of it
        mid = 0.5 * (lo + hi)
        up = excess(mid) > 0.0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return float(hi.max())


def map_ranges_ohm(system: TestSystem, faults: Iterable[tuple[float, float]], de_pu: float = 0.0,
                   trajectories: Sequence[Trajectory] = (), fault_type: str = "ABCG",
                   ) -> tuple[tuple[float, float], tuple[float, float]]:
    """The ΔR_s and ΔX_s ranges of a set of maps read side by side.

    From 0 to the farthest point of the |I_s| = i_limit contour over the set, plus the margin (one z_base
    when no case reaches the limit: there is no contour to hold then), widened with the margin where a
    trajectory leaves that window by more than TRAJECTORY_SLACK of it; the ends on multiples of AXIS_STEP_OHM.
    """
    extent = contour_extent_ohm(system, faults, system.i_limit_pu, de_pu, fault_type=fault_type) or system.z_base_ohm
    lo, hi = np.zeros(2), np.full(2, (1.0 + AXIS_MARGIN) * extent)
    slack, pad = TRAJECTORY_SLACK * (hi - lo), AXIS_MARGIN * (hi - lo)
    for tr in trajectories:
        z = tr.delta_z_s_ohm[np.isfinite(tr.delta_z_s_ohm)]
        if z.size:
            points = np.array([z.real, z.imag])
            low, high = points.min(axis=1), points.max(axis=1)
            lo = np.where(low < lo - slack, np.minimum(lo, low - pad), lo)
            hi = np.where(high > hi + slack, np.maximum(hi, high + pad), hi)
    lo, hi = AXIS_STEP_OHM * np.floor(lo / AXIS_STEP_OHM), AXIS_STEP_OHM * np.ceil(hi / AXIS_STEP_OHM)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def case_maps(system: TestSystem, m_f: float, r_f_ohm: float, n_points: int, de_pu: float = 0.0,
              r_range_ohm: tuple[float, float] | None = None,
              x_range_ohm: tuple[float, float] | None = None, fault_type: str = "ABCG") -> dict[str, np.ndarray]:
    """The arrays of one case; de_pu reduces the source EMF magnitude by that many pu at its angle.

    The ranges default to map_ranges_ohm of this case alone; a set of maps meant to be read side by side
    passes the ranges of the whole set.
    """
    if r_range_ohm is None or x_range_ohm is None:
        r_default, x_default = map_ranges_ohm(system, [(m_f, r_f_ohm)], de_pu, fault_type=fault_type)
        r_range_ohm, x_range_ohm = r_range_ohm or r_default, x_range_ohm or x_default
    dr_axis = np.linspace(*r_range_ohm, n_points)
    dx_axis = np.linspace(*x_range_ohm, n_points)
    dr, dx = np.meshgrid(dr_axis, dx_axis)  # rows: ΔX_s, columns: ΔR_s
    if fault_type == "ABCG":
        state = steady_state(system, m_f, r_f_ohm, dr + 1j * dx, _emf_reduction_v(system, de_pu))
        sol = state.solution
        arrays = dict(psi_margin_v=sol.psi_op - sol.psi_rst, zone1_inside=state.zone1_inside,
                      i_s_a=np.abs(sol.i_s), apparent_impedance_ohm=sol.apparent_impedance_ohm)
    else:
        arrays = unbalanced_state(system, fault_type, m_f, r_f_ohm, dr + 1j * dx, _emf_reduction_v(system, de_pu))
    return dict(
        delta_r_ohm=dr_axis, delta_x_ohm=dx_axis,
        psi_margin_pu=arrays["psi_margin_v"] / system.v_base_phase_v,
        zone1_inside=arrays["zone1_inside"],
        i_s_pu=arrays["i_s_a"] / system.i_base_a,
        apparent_impedance_ohm=arrays["apparent_impedance_ohm"],
        m_f=np.array(m_f), r_f_ohm=np.array(r_f_ohm), de_pu=np.array(de_pu),
        z_base_ohm=np.array(system.z_base_ohm), i_limit_pu=np.array(system.i_limit_pu),
        fault_type=np.array(fault_type),
    )


def draw(maps: dict[str, np.ndarray], path: Path, dpi: int, trajectories: Sequence[Trajectory] = ()) -> None:
    """The two panels of one case as a PNG, with the sources' ΔZs(t) trajectories on both."""
    import matplotlib.pyplot as plt

    fig = figure(maps, trajectories)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def figure(maps: dict[str, np.ndarray], trajectories: Sequence[Trajectory] = ()) -> Any:
    """The matplotlib Figure of `draw` (the caller closes it)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, TwoSlopeNorm
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    r, x = maps["delta_r_ohm"], maps["delta_x_ohm"]
    m_f, r_f = float(maps["m_f"]), float(maps["r_f_ohm"])
    z_base, i_limit = float(maps["z_base_ohm"]), float(maps["i_limit_pu"])
    margin = maps["psi_margin_pu"]
    # Panels at equal aspect: the figure takes the shape of the ΔR_s × ΔX_s window; colour bars below.
    panel_in = 4.4
    aspect = (r[-1] - r[0]) / (x[-1] - x[0])
    if aspect >= 1.0:
        width_in, height_in = panel_in, panel_in / aspect
    else:  # a tall window (a slipping source's trajectory) grows in height, up to a page's
        height_in = min(panel_in / aspect, 7.5)
        width_in = height_in * aspect
    width_in = max(width_in, 3.2)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(2.0 * width_in + 2.4, height_in + 3.0),
                                   layout="compressed")  # compressed: the layout for fixed-aspect axes
    # The colour scale spans the quadrant ΔR_s, ΔX_s ≥ 0, where a limiter's added impedance lies. A window
    # widened for a slipping source's trajectory can hold the pole where the source branch cancels the
    # network (D = 0 in SPEC §5); it saturates rather than wash the quadrant out.
    passive = (r[None, :] >= 0.0) & (x[:, None] >= 0.0)
    bound = max(float(np.abs(margin[passive]).max()) if passive.any() else float(np.abs(margin).max()), 1e-6)
    mesh = ax1.pcolormesh(r, x, margin, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -bound, bound), shading="auto")
    bar1 = fig.colorbar(mesh, ax=ax1, location="bottom", shrink=0.9, pad=0.01,
                        label=r"$\psi_{op}-\psi_{rst}$ (pu of $V_{\phi,base}$, RMS)",
                        extend="both" if float(np.abs(margin).max()) > bound else "neither")
    bar1.locator = MaxNLocator(nbins=6 if width_in > 4.0 else 4, symmetric=True)
    bar1.update_ticks()
    if margin.min() < 0.0 < margin.max():
        ax1.contour(r, x, margin, levels=[0.0], colors="k", linestyles="--", linewidths=1.0)
    ax1.set_title(r"TD21: $\psi_{op}-\psi_{rst}$ (> 0 operates; dashed: 0)", fontsize=10)
    inside = maps["zone1_inside"].astype(float)
    mesh2 = ax2.pcolormesh(r, x, inside, cmap=ListedColormap(["#d9d9d9", "#9ecae1"]), vmin=0, vmax=1,
                           shading="auto")
    bar = fig.colorbar(mesh2, ax=ax2, location="bottom", shrink=0.9, pad=0.01, ticks=[0.25, 0.75],
                       label="steady-state apparent impedance in zone 1")
    bar.ax.set_xticklabels(["outside", "inside"])
    ax2.set_title("Quadrilateral: steady state in zone 1", fontsize=10)
    to_pu, to_ohm = (lambda z: z / z_base), (lambda z: z * z_base)
    i_s = maps["i_s_pu"]
    for ax in (ax1, ax2):
        if i_s.min() < i_limit < i_s.max():
            ax.contour(r, x, i_s, levels=[i_limit], colors="#e6550d", linewidths=1.8)
        else:
            # Say so rather than leave the reader looking for the contour.
            side = ">" if i_s.min() >= i_limit else "<"
            ax.text(0.98, 0.97, rf"$|I_s|$ {side} {i_limit:g} pu on the whole map", transform=ax.transAxes,
                    ha="right", va="top", fontsize=8, color="#e6550d",
                    bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
        for tr in trajectories:
            z = tr.delta_z_s_ohm[np.isfinite(tr.delta_z_s_ohm)]
            if not z.size:
                continue
            ax.plot(z.real, z.imag, color=tr.color, ls=tr.linestyle, lw=1.2, label=tr.label)
            ax.plot(z[0].real, z[0].imag, marker="o", ms=6, mfc="white", mec=tr.color, mew=1.5, ls="none",
                    clip_on=False)
            ax.plot(z[-1].real, z[-1].imag, marker="s", ms=6, color=tr.color, mec="k", ls="none", clip_on=False)
        ax.set_xlim(r[0], r[-1])
        ax.set_ylim(x[0], x[-1])
        ax.set_xlabel(r"$\Delta R_s$ (Ω, 220 kV side)")
        ax.set_ylabel(r"$\Delta X_s$ (Ω, 220 kV side)")
        ax.secondary_xaxis("top", functions=(to_pu, to_ohm)).set_xlabel(r"$\Delta R_s$ (pu)", fontsize=9)
        ax.secondary_yaxis("right", functions=(to_pu, to_ohm)).set_ylabel(r"$\Delta X_s$ (pu)", fontsize=9)
        ax.set_aspect("equal")
    handles = [Line2D([], [], color="#e6550d", lw=1.8)]
    labels = [rf"$|I_s|$ = {i_limit:g} pu (the limiters' target)" +
              ("" if str(maps.get("fault_type", "ABCG")) == "ABCG" else ", the source's largest phase")]
    if trajectories:
        h, lab = ax2.get_legend_handles_labels()
        handles += h + [Line2D([], [], marker="o", mfc="white", mec="k", ls="none"),
                        Line2D([], [], marker="s", color="k", ls="none")]
        labels += [f"EMT $\\Delta Z_s(t)$, {name}" for name in lab] + ["one cycle after inception", "end of the run"]
    fig.legend(handles, labels, fontsize=8, loc="outside lower center", ncol=min(len(labels), 4), frameon=False)
    kind = "internal" if m_f < ZONE1_REACH else "external"
    fault_type = str(maps.get("fault_type", "ABCG"))
    what = "Balanced fault" if fault_type == "ABCG" else \
        f"{fault_type} fault (loops {', '.join(FAULTED_LOOPS[fault_type])}; ΔZs in both sequences)"
    fig.suptitle(rf"{what} at $m_f$ = {m_f:g} ({kind}, reach {ZONE1_REACH:g}), $R_f$ = {r_f:g} Ω, "
                 rf"$\Delta E_s$ = {float(maps['de_pu']):g} pu" "\n"
                 rf"pu of $Z_{{base}}$ = {z_base:.1f} Ω (220 kV, 300 MVA)", fontsize=11)
    return fig


def _whole_number(text: str) -> int:
    """An int option that also takes 1e6 or 300.0, so that main's range check, not argparse's bare
    "invalid int value", answers a count written in float notation."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if not value.is_integer():  # also NaN and ±inf
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}")
    return int(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="maps", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="directory for the PNG and .npz files")
    parser.add_argument("--points", type=_whole_number, default=241,
                        help=f"grid points per axis, {POINTS_RANGE[0]}–{POINTS_RANGE[1]} (default 241)")
    parser.add_argument("--de-pu", type=float, default=0.0,
                        help="EMF reduction ΔE_s in pu, at the pre-fault EMF angle, in [0, 1) (default 0)")
    parser.add_argument("--dpi", type=_whole_number, default=150, help=f"{DPI_RANGE[0]}–{DPI_RANGE[1]} (default 150)")
    parser.add_argument("--fault", choices=MAP_FAULTS, default="ABCG",
                        help="fault type: ABCG (SPEC §5, default) or an unbalanced one (iq_lab.unbalanced; ΔZs in "
                             "the positive and negative sequence, the faulted loops judged)")
    args = parser.parse_args(argv)
    for name, value, (lo, hi) in (("--points", args.points, POINTS_RANGE), ("--dpi", args.dpi, DPI_RANGE)):
        if not lo <= value <= hi:
            parser.error(f"{name} must be in {lo}–{hi}, got {value}")
    # ΔE_s ≥ 1 pu would leave no EMF (or reverse it): not a limiter's response.
    if not 0.0 <= args.de_pu < 1.0:
        parser.error(f"--de-pu must be in [0, 1), got {args.de_pu:g}")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} exists and is not a directory")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        parser.error(f"cannot create --out {args.out}: {exc.strerror}")
    try:
        _write_maps(args.out, args.points, args.de_pu, args.dpi, args.fault)
    except OSError as exc:
        print(f"maps: error: cannot write {exc.filename or args.out}: {exc.strerror}", file=sys.stderr)
        return 1
    return 0


def _write_maps(out: Path, points: int, de_pu: float, dpi: int, fault_type: str = "ABCG") -> None:
    """The SPEC §5 cases' arrays and PNGs in out, each path printed as it is written."""
    system = DEFAULT_SYSTEM
    faults = INTERNAL + EXTERNAL
    ranges = map_ranges_ohm(system, faults, de_pu, fault_type=fault_type)  # one range: the maps side by side
    for m_f, r_f in faults:
        maps = case_maps(system, m_f, r_f, points, de_pu, *ranges, fault_type=fault_type)
        stem = f"map_mf{m_f:g}_rf{r_f:g}" if fault_type == "ABCG" else f"map_{fault_type}_mf{m_f:g}_rf{r_f:g}"
        np.savez_compressed(out / f"{stem}.npz", **maps)  # type: ignore[arg-type]  # numpy's stub: allow_pickle
        draw(maps, out / f"{stem}.png", dpi)
        print(out / f"{stem}.png")


if __name__ == "__main__":
    raise SystemExit(main())
