"""Decision aids on the report figure (:func:`flutterwatch.replay.report_plot.plot_report`).

On the damping axis, from the report alone (and the loci when given):

* the latest damping trend of each watched mode with its ±2σ band, from its fitted test points
  to the check speed (the next planned point + 15 %), shared with the rerun overlay
  (:mod:`flutterwatch.service.sinks.decision_aids`);
* the next planned point and the check speed (vertical dotted lines, labelled);
* the predicted flutter speed of every mode the loci predict to flutter (a cross at 0 % and a
  dashed vertical line), and the latest flutter speed extrapolated from the data per method
  (a diamond at 0 % with its ±2σ bar);
* the go / no-go after each test point, as a coloured tag along the top;
* labels placed in rows so that none overlaps another (:func:`stack_labels`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flutterwatch.service.sinks.decision_aids import latest_trends

DECISION_COLORS = {"go": "#2ca02c", "hold": "#e6a800", "no-go": "#d62728"}
METHOD_MARKERS = {"damping_trend": "D", "flutter_margin": "s", "discrete_margin": "P"}


def stack_labels(xs: Sequence[float], widths: Sequence[float]) -> list[int]:
    """A row for each label centred at ``xs[i]`` of width ``widths[i]`` (data units) so that no two
    labels in a row overlap: greedy, in x order, lowest free row first."""
    order = np.argsort(np.asarray(xs, float), kind="stable")
    ends: list[float] = []  # right edge of the last label in each row
    rows = [0] * len(xs)
    for i in order:
        left, right = xs[i] - widths[i] / 2, xs[i] + widths[i] / 2
        row = next((r for r, e in enumerate(ends) if left > e), len(ends))
        if row == len(ends):
            ends.append(right)
        else:
            ends[row] = right
        rows[i] = row
    return rows


def label_width(
    text: str, xlim: tuple[float, float], axes_width_in: float, fontsize: float
) -> float:
    """Approximate width of ``text`` in data units (0.6 em per character, plus a small gap)."""
    chars_in = (len(text) + 3.0) * 0.6 * fontsize / 72.0
    return chars_in / axes_width_in * (xlim[1] - xlim[0])


def extent(report: dict[str, Any], loci: Any | None) -> list[float]:
    """Airspeeds [m/s EAS] the aids draw at (check speed, predicted and estimated flutter)."""
    out = [
        float(d["check_eas_m_s"])
        for d in report.get("decisions", [])[-1:]
        if isinstance(d.get("check_eas_m_s"), (int, float))
    ]
    if loci is not None:
        out += [f["speed"] * loci.speed_m_s for f in loci.flutter if f.get("speed") is not None]
    return out


def draw(ax_z: Any, report: dict[str, Any], loci: Any | None, color: Any, z: float = 2.0) -> None:
    """Draw the aids on the damping axis ``ax_z`` (ylim and xlim already set)."""
    xlim = ax_z.get_xlim()
    y0, y1 = ax_z.get_ylim()
    width_in = ax_z.get_window_extent().width / ax_z.figure.dpi
    labels: list[tuple[float, str, str]] = []  # (x, text, colour) along the top of the axis

    for c in latest_trends(report.get("decisions", []), z):
        col = color(c.mode)
        ax_z.plot(
            c.airspeed_eas_m_s,
            100 * c.mean,
            "-",
            color=col,
            lw=1.6,
            alpha=0.9,
            zorder=3,
            label=f"mode {c.mode} damping trend ±{z:g}σ",
        )
        ax_z.fill_between(
            c.airspeed_eas_m_s, 100 * c.lower, 100 * c.upper, color=col, alpha=0.15, lw=0, zorder=1
        )

    decisions = report.get("decisions", [])
    if decisions:
        last = decisions[-1]
        nxt, chk = last.get("next_eas_m_s"), last.get("check_eas_m_s")
        for v, text in ((nxt, "next point"), (chk, "check (+15 %)" if nxt else "check")):
            if isinstance(v, (int, float)):
                ax_z.axvline(v, color="#555555", ls=":", lw=1.1, zorder=1)
                labels.append((float(v), f"{text} {v:.0f}", "#333333"))

    if loci is not None:
        for f in loci.flutter:
            if f.get("speed") is None:
                continue
            v = f["speed"] * loci.speed_m_s
            ax_z.axvline(v, color=color(f["mode"]), ls="--", lw=1.0, alpha=0.8, zorder=1)
            ax_z.plot(
                [v],
                [0.0],
                "X",
                ms=11,
                color=color(f["mode"]),
                mec="black",
                zorder=6,
                label=f"mode {f['mode']} predicted flutter {v:.1f} m/s",
            )

    latest: dict[tuple[int, str], dict[str, Any]] = {}
    for e in report.get("flutter_estimates", []):
        latest[(int(e["mode"]), str(e["method"]))] = e
    for (mode, method), e in sorted(latest.items()):
        v, s = e["flutter_speed_eas_m_s"], e.get("flutter_speed_std_eas_m_s")
        ax_z.errorbar(
            [v],
            [0.0],
            xerr=None if s is None else [2 * s],
            fmt=METHOD_MARKERS.get(method, "o"),
            ms=7,
            color=color(mode),
            mec="black",
            capsize=3,
            zorder=6,
            ls="none",
            label=f"mode {mode} flutter from {method.replace('_', ' ')} "
            f"{v:.1f}" + ("" if s is None else f" ± {2 * s:.1f}") + " m/s (2σ)",
        )

    for d in decisions:
        tag = str(d.get("decision", "")).upper()
        labels.append(
            (
                float(d["airspeed_eas_m_s"]),
                tag,
                DECISION_COLORS.get(str(d.get("decision")), "#333333"),
            )
        )

    if labels:
        fs = 7.0
        rows = stack_labels(
            [x for x, _, _ in labels], [label_width(t, xlim, width_in, fs) for _, t, _ in labels]
        )
        step = 0.055 * (y1 - y0)
        top = y1 - 0.04 * (y1 - y0)
        for (x, text, col), r in zip(labels, rows):
            ax_z.text(
                x,
                top - r * step,
                text,
                ha="center",
                va="top",
                fontsize=fs,
                color=col,
                fontweight="bold",
                zorder=7,
                bbox={
                    "boxstyle": "round,pad=0.15",
                    "fc": "white",
                    "ec": col,
                    "lw": 0.6,
                    "alpha": 0.9,
                },
            )
