"""The sensitivity report of a study: which dimensions decide whether each relay element is dependable and
secure, where it starts to misoperate, and which inverter designs keep both IQ criteria right.

    python -m iq_lab.sensitivity DIR|results.csv|part.parquet [--out DIR]

Per relay element, over the cases its verdict counts in (expected "internal":
dependability, a correct trip; "external" or "no fault": security, a correct
restraint; the others, and cases the simulator refused, are counted apart):

- partial dependence: dependability and security against each varied
  dimension, the other dimensions averaged over as the study sampled them
  (equal-count bins of a numeric dimension, each value of a choice);
- a ranking of the dimensions by their first-order sensitivity index on
  misoperation (1 for a missed trip, an overreach or a spurious trip, else 0),
  estimated from the study's own cases by the given-data estimator
  S_i = Var(E[Y | X_i]) / Var(Y), the conditional means over equal-count bins
  of X_i (Plischke, Borgonovo and Smith, "Global sensitivity measures from
  given data", EJOR 226, 2013). It needs a space-filling design whose
  dimensions vary independently (Sobol or Latin hypercube); the estimate of a
  dimension with no effect is biased up by about (bins − 1)/N, which is
  subtracted;
- the boundary of misoperation over the two highest-ranked numeric
  dimensions: the misoperation rate on a grid of their bins;
- the designs (every non-fault dimension's value) over whose fault cases
  both TD21 criteria are dependable and secure.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from iq_lab.design import DIMENSIONS, GFM_DESIGN
from iq_lab.study import StudyError, read_study_rows

__all__ = ["write_report", "first_order_index", "bins_of", "main"]

DPI = 130
MAX_BINS = 8
WRONG = ("missed trip", "overreach", "spurious trip")
DEPENDABILITY, SECURITY = "internal", ("external", "no fault")
IQ_ELEMENTS = ("td21_time/td21.zone1", "td21_threshold/td21.zone1")
_DIM = {d.name: d for d in DIMENSIONS}


def _element(row: Mapping[str, Any]) -> str:
    return f"{row['relay']}/{row['element']}"


def bins_of(values: Sequence[Any], max_bins: int = MAX_BINS) -> tuple[np.ndarray, list[str]]:
    """Each value's bin (equal-count bins of a numeric dimension, one per value of a choice or of a numeric
    dimension with few values) and the bins' labels."""
    distinct = sorted(set(values), key=lambda v: (isinstance(v, str), v))
    if len(distinct) <= max_bins or not all(isinstance(v, (int, float)) for v in distinct):
        index = {v: k for k, v in enumerate(distinct)}
        return np.array([index[v] for v in values]), [f"{v:g}" if isinstance(v, float) else str(v) for v in distinct]
    x = np.asarray(values, dtype=float)
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, max_bins + 1)))
    k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    labels = [f"{edges[j]:.3g}–{edges[j + 1]:.3g}" for j in range(len(edges) - 1)]
    return k, labels


def first_order_index(x: Sequence[Any], y: np.ndarray, max_bins: int = MAX_BINS) -> float:
    """S = Var(E[y | bin of x]) / Var(y), less the bias of a dimension with no effect ((bins − 1)/N), at
    least 0; NaN when y does not vary."""
    y = np.asarray(y, dtype=float)
    n = y.size
    if n < 2 or float(np.var(y)) == 0.0:
        return math.nan
    k, labels = bins_of(list(x), max_bins)
    means = np.array([y[k == j].mean() for j in range(len(labels))])
    counts = np.array([(k == j).sum() for j in range(len(labels))])
    s = float((counts * (means - y.mean()) ** 2).sum() / ((y - y.mean()) ** 2).sum())
    bias = (len(labels) - 1) / (n - 1)
    return max(0.0, (s - bias) / (1.0 - bias)) if bias < 1.0 else math.nan


def _varied(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    return [d.name for d in DIMENSIONS if len({r[d.name] for r in rows}) > 1]


def _judged(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if r["status"] == "ok" and (r["expected"] == DEPENDABILITY or r["expected"] in SECURITY)]


def _rate(rows: Sequence[Mapping[str, Any]], good: str) -> float:
    return sum(r["verdict"] == good for r in rows) / len(rows) if rows else math.nan


def _pd_figure(element: str, rows: Sequence[Mapping[str, Any]], dims: Sequence[str], path: Path) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, NullFormatter

    n = len(dims)
    cols = min(4, n)
    rows_n = math.ceil(n / cols)
    height = 2.4 * rows_n + 0.7  # inches: a row of panels, and the title's and the last ticks' room
    fig, axes = plt.subplots(rows_n, cols, figsize=(3.2 * cols, height), squeeze=False, sharey=True)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.45 / height, top=1.0 - 0.65 / height, hspace=0.6,
                        wspace=0.12)
    for ax, name in zip(axes.ravel(), dims):
        # One set of bins for both curves (from all the element's cases), each curve over its own cases.
        values = [r[name] for r in rows]
        k, labels = bins_of(values)
        numeric = _DIM[name].is_float and len(labels) > 1 and all(isinstance(v, float) for v in values)
        x: Any = (np.array([np.median([v for v, j in zip(values, k) if j == b]) for b in range(len(labels))])
                  if numeric else np.arange(len(labels)))
        for expected, good, label, style in ((lambda e: e == DEPENDABILITY, "correct trip", "dependability", "o-"),
                                             (lambda e: e in SECURITY, "correct restraint", "security", "s--")):
            rates = np.array([_rate([r for r, j in zip(rows, k) if j == b and expected(r["expected"])], good)
                              for b in range(len(labels))])
            shown = np.isfinite(rates)
            if shown.any():
                ax.plot(x[shown], rates[shown], style, ms=4, lw=1.2, label=label)
        if numeric:
            if _DIM[name].log:
                ax.set_xscale("log")
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.tick_params(axis="x", labelsize=7)
        else:
            ax.set_xticks(x, labels, fontsize=7)
            ax.set_xlim(-0.5, len(labels) - 0.5)
        d = _DIM[name]
        ax.set_title(f"{name}" + (f" ({d.unit})" if d.unit else ""), fontsize=9)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    axes[0][0].set_ylabel("fraction of cases right")
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{element}: partial dependence of dependability and security", fontsize=11)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _boundary_figure(element: str, rows: Sequence[Mapping[str, Any]], a: str, b: str, path: Path) -> None:
    """Two maps over the bins of a and b: missed trips among the internal faults (dependability lost) and
    wrong trips among the external ones (security lost)."""
    import matplotlib.pyplot as plt

    ka, la = bins_of([r[a] for r in rows])
    kb, lb = bins_of([r[b] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.8), sharey=True)
    fig.subplots_adjust(left=0.12, right=0.9, bottom=0.24, top=0.88, wspace=0.08)
    for ax, wanted, title in ((axes[0], lambda e: e == DEPENDABILITY, "missed trips, internal faults"),
                              (axes[1], lambda e: e in SECURITY, "wrong trips, external faults")):
        grid = np.full((len(lb), len(la)), np.nan)
        for i in range(len(lb)):
            for j in range(len(la)):
                cell = [r["verdict"] in WRONG for r, x, y in zip(rows, ka, kb)
                        if x == j and y == i and wanted(r["expected"])]
                if cell:
                    grid[i, j] = float(np.mean(cell))
        im = ax.imshow(grid, origin="lower", cmap="RdYlGn_r", vmin=0.0, vmax=1.0, aspect="auto")
        ax.set_xticks(range(len(la)), la, rotation=35, ha="right", fontsize=7)
        ax.set_xlabel(f"{a} ({_DIM[a].unit})" if _DIM[a].unit else a)
        ax.set_title(title, fontsize=10)
    axes[0].set_yticks(range(len(lb)), lb, fontsize=7)
    axes[0].set_ylabel(f"{b} ({_DIM[b].unit})" if _DIM[b].unit else b)
    fig.colorbar(im, ax=axes, label="misoperation rate", fraction=0.03)
    fig.suptitle(f"{element}: where it misoperates (empty: no case in the bin)", fontsize=11)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _designs_section(rows: Sequence[Mapping[str, Any]], varied: Sequence[str]) -> list[str]:
    design_dims = [n for n in GFM_DESIGN if n in varied]
    by_design: dict[tuple[Any, ...], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        if _element(r) in IQ_ELEMENTS:
            by_design[tuple(r[n] for n in design_dims)].append(r)
    out = ["## Designs where both IQ criteria are dependable and secure", ""]
    if not design_dims:
        return out + ["The study varies no design dimension (only the fault): one design, judged in the table "
                      "above.", ""]

    def covered(judged: Sequence[Mapping[str, Any]]) -> bool:
        """Each IQ element judged on an internal and on an external fault at least: a design run against
        one fault only (a design that samples the fault too) says nothing of both properties."""
        seen = {(_element(r), r["expected"] == DEPENDABILITY) for r in judged}  # judged: internal or external
        return all((e, internal) in seen for e in IQ_ELEMENTS for internal in (True, False))

    good, judged_designs = [], 0
    for design, rs in by_design.items():
        judged = _judged(rs)
        if not covered(judged) or any(r["status"] != "ok" for r in rs):
            continue
        judged_designs += 1
        if all(r["verdict"] not in WRONG for r in judged):
            good.append((design, len({r["case_id"] for r in rs})))
    if not judged_designs:
        return out + [f"None of the {len(by_design)} designs was run against both an internal and an external "
                      "fault: a study that asks this crosses its design with a grid of faults (docs/studies.md).", ""]
    out += [f"{len(good)} of the {judged_designs} designs (values of {', '.join(design_dims)}) judged on internal and "
            "external faults have every fault case right for both TD21 criteria" + (":" if good else "."), ""]
    if good:
        out += ["| " + " | ".join(design_dims) + " | fault cases |", "|" + "---|" * (len(design_dims) + 1)]
        for design, faults in sorted(good)[:40]:
            out.append("| " + " | ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in design)
                       + f" | {faults} |")
        if len(good) > 40:
            out.append(f"| … {len(good) - 40} more | |")
        out.append("")
    return out


def write_report(source: Path, out_dir: Path) -> Path:
    """Write out_dir/sensitivity.md and its PNGs for the study at `source`; returns the report's path."""
    import matplotlib
    matplotlib.use("Agg")

    rows = read_study_rows(source)
    if not rows:
        raise StudyError(f"{source} holds no study results")
    out_dir.mkdir(parents=True, exist_ok=True)
    varied = _varied(rows)
    cases = {r["case_id"] for r in rows}
    refused = {r["case_id"]: r["status"] for r in rows if r["status"] != "ok"}
    lines = ["# Study sensitivity report", "",
             f"{len(cases)} cases, {len(rows)} rows, from `{source}`; varied: {', '.join(varied) or 'nothing'}.", ""]
    if refused:
        # Grouped by the reason's words (its figures differ from case to case), each with one example.
        reasons: Counter[str] = Counter()
        example: dict[str, str] = {}
        for status in refused.values():
            why = status.split(":", 1)[1].strip() if ":" in status else status
            kind = re.sub(r"[-+]?\d[\d.e+-]*", "…", why.split(":")[0])[:90]
            reasons[kind] += 1
            example.setdefault(kind, why[:160])
        lines += [f"{len(refused)} cases were not simulated and are left out below (the design space includes "
                  "points the simulator refuses):", ""]
        lines += [f"- {n} × {why} (e.g. {example[why]})" for why, n in reasons.most_common(8)] + [""]
    by_element: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for r in _judged(rows):
        by_element[_element(r)].append(r)
    elements = sorted(by_element)
    lines += ["## Dependability and security", "", "| element | dependability | internal cases | security | "
              "external cases |", "|---|---|---|---|---|"]
    for e in elements:
        rs = by_element[e]
        internal = [r for r in rs if r["expected"] == DEPENDABILITY]
        external = [r for r in rs if r["expected"] in SECURITY]
        lines.append(f"| {e} | {_rate(internal, 'correct trip'):.3f} | {len(internal)} | "
                     f"{_rate(external, 'correct restraint'):.3f} | {len(external)} |")
    lines += [""]
    numeric = [n for n in varied if _DIM[n].is_float]
    lines += ["## Ranking of the dimensions (first-order index on misoperation)", "",
              "Given-data estimate over the study's cases (module docstring); 0: no measurable first-order "
              "effect. Meaningful on a Sobol or Latin-hypercube design, where the dimensions vary independently.",
              "", "| element | " + " | ".join(varied) + " |", "|---|" + "---|" * len(varied)]
    ranking: dict[str, list[tuple[float, str]]] = {}
    for e in elements:
        rs = by_element[e]
        y = np.array([r["verdict"] in WRONG for r in rs], dtype=float)
        s = {n: first_order_index([r[n] for r in rs], y) for n in varied}
        ranking[e] = sorted(((v, n) for n, v in s.items() if math.isfinite(v)), reverse=True)
        lines.append(f"| {e} | " + " | ".join("–" if not math.isfinite(s[n]) else f"{s[n]:.2f}" for n in varied)
                     + " |")
    lines += [""]
    for e in elements:
        rs = by_element[e]
        stem = e.replace("/", "_").replace(".", "_")
        if varied:
            _pd_figure(e, rs, varied, out_dir / f"pd_{stem}.png")
            lines += [f"### {e}", "", f"![Partial dependence, {e}](pd_{stem}.png)", ""]
        # The boundary over the two highest-ranked design dimensions (the fault's where fewer are varied).
        ranked = [n for _, n in ranking[e] if n in numeric]
        top = ([n for n in ranked if n in GFM_DESIGN] + [n for n in ranked if n not in GFM_DESIGN])[:2]
        if len(top) == 2 and any(r["verdict"] in WRONG for r in rs):
            _boundary_figure(e, rs, top[0], top[1], out_dir / f"boundary_{stem}.png")
            lines += [f"![Misoperation over {top[0]} and {top[1]}, {e}](boundary_{stem}.png)", ""]
    lines += _designs_section(rows, varied)
    path = out_dir / "sensitivity.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sensitivity", description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, metavar="DIR|FILE",
                        help="a study's directory (its Parquet parts), a part, or its results.csv")
    parser.add_argument("--out", type=Path, default=None, help="report directory (default: the study's)")
    args = parser.parse_args(argv)
    if not args.source.exists():
        parser.error(f"{args.source} does not exist")
    out = args.out if args.out is not None else (args.source if args.source.is_dir() else args.source.parent)
    try:
        print(write_report(args.source, out))
    except StudyError as exc:
        print(f"sensitivity: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"sensitivity: error: cannot read or write {exc.filename or out}: {exc.strerror}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
