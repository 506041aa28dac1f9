"""``campaign.png``: measured frequency and damping of every flight against EAS.

Top: damped frequency [Hz]; bottom: damping ratio [%]; one colour per predicted mode (the rerun
overlay's and the replay figure's colours), one marker shape per flight, ±2σ bars; the predicted
loci as faint lines when given; the damping threshold dashed; alarms as markers along the bottom.
Matplotlib with the Agg backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flutterwatch.replay.report_plot import GREY, _color

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile

MARKERS = "osD^v<>pP*XhH"
LEVEL_COLORS = {"caution": "#f0aa1e", "warning": "#dc2828", "advisory": "#4682dc"}


def plot_campaign(
    doc: dict[str, Any],
    path: str | Path,
    *,
    loci: LociFile | None = None,
    damping_threshold: float | None = 0.015,
    dpi: int = 110,
) -> Path:
    """Write the figure of the campaign document ``doc`` to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flights = [s["flight"] for s in doc["sessions"] if s["status"] == "ok"]
    marker = {f: MARKERS[i % len(MARKERS)] for i, f in enumerate(flights)}
    fig, (ax_f, ax_z) = plt.subplots(
        2, 1, figsize=(10, 8), sharex=True, gridspec_kw={"hspace": 0.08}
    )
    measured = {m["mode"] for m in doc["modes"]}
    if loci is not None:
        v = np.asarray(loci.speeds, float) * loci.speed_m_s
        for m in loci.modes:
            strong = m.mode in measured
            kw = {
                "color": _color(m.mode),
                "lw": 1.4 if strong else 0.7,
                "alpha": 0.8 if strong else 0.25,
            }
            ax_f.plot(v, np.asarray(m.frequency_rad_s, float) / (2 * np.pi), **kw)
            ax_z.plot(v, 100 * np.asarray(m.damping_ratio, float), **kw)
    groups = [(m["mode"], m["points"]) for m in doc["modes"]] + [(None, doc["unmatched"])]
    eas = [p["airspeed_eas_m_s"] for _, pts in groups for p in pts]
    # flights at the same test point drawn side by side (a dodge of 0.5 % of the EAS span)
    span = (max(eas) - min(eas)) if len(eas) > 1 and max(eas) > min(eas) else 100.0
    dodge = {f: (i - (len(flights) - 1) / 2) * 0.005 * span for i, f in enumerate(flights)}
    z_lo, z_hi = -2.0, 10.0
    for mode, pts in groups:
        for p in pts:
            c = GREY if mode is None else _color(mode)
            mk = marker.get(p["flight"], "o")
            x = p["airspeed_eas_m_s"] + dodge.get(p["flight"], 0.0)
            for ax, y, s, scale in (
                (ax_f, p["frequency_hz"], p["frequency_hz_std"], 1.0),
                (ax_z, p["damping_ratio"], p["damping_ratio_std"], 100.0),
            ):
                err = None if s is None else 2 * scale * s
                ax.errorbar(x, scale * y, yerr=err, fmt=mk, color=c, ms=5, capsize=2, lw=1)
            e = 2 * 100 * (p["damping_ratio_std"] or 0.0)
            z_lo = min(z_lo, 100 * p["damping_ratio"] - e - 1)
            z_hi = max(z_hi, 100 * p["damping_ratio"] + e + 2)
    # the measured range (a heavily damped predicted mode would flatten the measurements)
    ax_z.set_ylim(z_lo, z_hi)
    if damping_threshold is not None:
        ax_z.axhline(100 * damping_threshold, color="#c00000", ls="--", lw=1)
    lo = ax_z.get_ylim()[0]
    for a in doc["alarms"]:
        ax_z.plot(
            a["airspeed_eas_m_s"],
            lo,
            marker="^" if a["level"] != "warning" else "v",
            color=LEVEL_COLORS.get(a["level"], GREY),
            ms=8 if a["window"] == "test_point" else 4,
            clip_on=False,
        )
    handles = [plt.Line2D([], [], color="k", marker=marker[f], ls="", label=f) for f in flights]
    handles += [
        plt.Line2D([], [], color=_color(m), lw=2, label=f"mode {m}") for m in sorted(measured)
    ]
    ax_f.legend(handles=handles, fontsize=7, ncol=4, loc="best")
    ax_f.set_ylabel("frequency [Hz]")
    ax_z.set_ylabel("damping ratio [%]")
    ax_z.set_xlabel("EAS [m/s]")
    s = doc["summary"]
    ax_f.set_title(
        f"campaign: {s['ok']} of {s['sessions']} sessions, {s['test_points']} test "
        f"points, {s['alarms']} alarms (±2σ bars)"
    )
    for ax in (ax_f, ax_z):
        ax.grid(alpha=0.3)
    out = Path(path)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return out
