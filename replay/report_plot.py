"""The flight-test report figure: measured vs predicted frequency and damping against airspeed.

``plot_report(report, "report.png", loci=...)`` draws, from a session report (the format of
``service/sinks/report.py``) and optionally the loci it was matched against:

* top: damped frequency [Hz], bottom: damping ratio [% of critical], both against equivalent
  airspeed [m/s];
* measured modes of every test point as points with ±2σ bars, coloured by the predicted mode they
  matched (grey: unmatched); the colours are the rerun overlay's (:data:`MODE_COLORS`);
* the predicted loci as lines (speeds converted to EAS with ``loci.speed_m_s``): solid for the
  modes that were measured, thin and faint for the others; without loci, the predicted values at
  the test points joined by dashed lines;
* the damping threshold (dashed red) and, on the damping axis, a marker at the airspeed of every
  alarm raised (triangle: caution, filled: warning), its labels in rows that do not overlap;
* the decision aids of :mod:`flutterwatch.replay.report_aids`: the latest damping trend with its ±2σ band to
  the check speed, the next point and the check speed, the predicted flutter speed and the
  flutter speeds extrapolated from the data, the go / no-go after each test point.

Matplotlib with the Agg backend (no display); nothing else is imported at module level.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flutterwatch.service.errors import RecordingError
from flutterwatch.service.overlay.loci import MODE_COLORS

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile
from flutterwatch.replay import report_aids

GREY = "#8c8c8c"


def _color(mode: int | None) -> str:
    if mode is None:
        return GREY
    r, g, b = MODE_COLORS[(int(mode) - 1) % len(MODE_COLORS)]
    return f"#{r:02x}{g:02x}{b:02x}"


def plot_report(
    report: dict[str, Any],
    path: str | Path,
    *,
    loci: LociFile | None = None,
    damping_threshold: float | None = 0.015,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Write the figure of ``report`` to ``path`` (PNG); return the path.

    Parameters
    ----------
    report : a session report (``test_points`` with ``modes``, ``alarms``)
    path : output file (.png)
    loci : a :class:`flutterwatch.predictor.locifile.LociFile` for the predicted lines, or None
    damping_threshold : the threshold alarm's minimum damping ratio [-] (None: no line)
    title : figure title (default: from the report's replay section or run id)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tps = report.get("test_points", [])
    pts = [(tp["airspeed_eas_m_s"], m) for tp in tps for m in tp["modes"]]
    fig, (ax_f, ax_z) = plt.subplots(
        2, 1, figsize=(10, 8), sharex=True, gridspec_kw={"hspace": 0.08}
    )
    measured_modes = sorted(
        {m["predicted_mode"] for _, m in pts if m["predicted_mode"] is not None}
    )
    v_meas = np.array([v for v, _ in pts], float)
    if v_meas.size:
        span = max(float(np.ptp(v_meas)), 0.1 * float(np.max(v_meas)), 1.0)
        reach = max([float(np.max(v_meas)), *report_aids.extent(report, loci)])
        xlim = (
            max(float(np.min(v_meas)) - 0.3 * span, 0.0),
            max(float(np.max(v_meas)) + 0.3 * span, reach + 0.05 * span),
        )
    elif loci is not None:
        s = np.asarray(loci.speeds, float) * loci.speed_m_s
        xlim = (float(s[0]), float(s[-1]))
    else:
        xlim = (0.0, 1.0)
    f_meas = [m["frequency_hz"] for _, m in pts]
    z_hi = [100 * (m["damping_ratio"] + 2 * (m["damping_ratio_std"] or 0)) for _, m in pts]
    z_lo = [100 * (m["damping_ratio"] - 2 * (m["damping_ratio_std"] or 0)) for _, m in pts]

    # predicted lines
    if loci is not None:
        v = np.asarray(loci.speeds, float) * float(loci.speed_m_s)
        inside = (v >= xlim[0]) & (v <= xlim[1])
        for pm in loci.modes:
            f = np.asarray(pm.frequency_rad_s, float) / (2 * np.pi)
            z = 100 * np.asarray(pm.damping_ratio, float)
            main = pm.mode in measured_modes or not measured_modes
            kw: dict[str, Any] = {
                "color": _color(pm.mode),
                "lw": 2.0 if main else 0.8,
                "alpha": 1.0 if main else 0.35,
                "zorder": 2,
            }
            ax_f.plot(
                v[inside], f[inside], label=f"mode {pm.mode} predicted" if main else None, **kw
            )
            ax_z.plot(v[inside], z[inside], **kw)
    else:
        for mode in measured_modes:
            sel = [
                (tp["airspeed_eas_m_s"], m)
                for tp in tps
                for m in tp["modes"]
                if m["predicted_mode"] == mode and m["predicted_frequency_hz"] is not None
            ]
            sel.sort(key=lambda x: x[0])
            if sel:
                ax_f.plot(
                    [x for x, _ in sel],
                    [m["predicted_frequency_hz"] for _, m in sel],
                    "--",
                    color=_color(mode),
                    lw=1.5,
                    label=f"mode {mode} predicted",
                )
                zz = [
                    (x, m["predicted_damping_ratio"])
                    for x, m in sel
                    if m["predicted_damping_ratio"] is not None
                ]
                ax_z.plot(
                    [x for x, _ in zz], [100 * z for _, z in zz], "--", color=_color(mode), lw=1.5
                )

    # measured points with +-2 sigma
    seen: set[object] = set()
    # modes measured at the same speed are drawn side by side (a small x offset per mode)
    order = {mode: i for i, mode in enumerate([*measured_modes, None])}
    dx = 0.006 * (xlim[1] - xlim[0])
    for v_tp, m in pts:
        mode = m["predicted_mode"]
        v_tp = v_tp + dx * (order[mode] - 0.5 * (len(order) - 1))
        c = _color(mode)
        label = None
        if mode not in seen:
            seen.add(mode)
            label = f"mode {mode} measured ±2σ" if mode is not None else "unmatched ±2σ"
        sf = 2 * (m["frequency_hz_std"] or 0.0)
        sz = 2 * 100 * (m["damping_ratio_std"] or 0.0)
        kw = {
            "fmt": "o",
            "ms": 6,
            "color": c,
            "mec": "black",
            "mew": 0.6,
            "ecolor": c,
            "elinewidth": 1.4,
            "capsize": 4,
            "zorder": 4,
        }
        ax_f.errorbar(v_tp, m["frequency_hz"], yerr=sf, label=label, **kw)
        ax_z.errorbar(v_tp, 100 * m["damping_ratio"], yerr=sz, **kw)

    # y ranges from the measurements (the predictions of far-off modes would flatten them)
    if f_meas:
        lo, hi = min(f_meas), max(f_meas)
        pad = max(0.15 * (hi - lo), 0.1 * hi, 0.5)
        ax_f.set_ylim(max(lo - pad, 0.0), hi + pad)
    top = max([*z_hi, 100 * (damping_threshold or 0.0)], default=10.0)
    bottom = min([*z_lo, 0.0])
    ax_z.set_ylim(bottom - 0.12 * (top - bottom) - 0.5, top + 0.45 * (top - bottom) + 0.5)  # room
    # for the go / no-go tags along the top
    if damping_threshold is not None:
        ax_z.axhline(
            100 * damping_threshold,
            color="#d62728",
            ls="--",
            lw=1.2,
            label=f"threshold ζ = {100 * damping_threshold:g} %",
        )
    ax_z.axhline(0.0, color="black", lw=0.8)

    # alarms, as markers along the bottom of the damping axis: test-point alarms large and
    # labelled with their kinds, sliding-window alarms small
    alarms: list[dict[str, Any]] = list(report.get("alarms", []))
    y0, y1 = ax_z.get_ylim()
    ya = y0 + 0.05 * (y1 - y0)
    for level, color in (("caution", "#e6a800"), ("warning", "#d62728")):
        for window, marker, ms in (("test_point", "^", 12), ("sliding", "v", 7)):
            hits = [a for a in alarms if a["level"] == level and a.get("window") == window]
            if not hits:
                continue
            what = "test point" if window == "test_point" else "sliding window"
            ax_z.plot(
                [a["airspeed_eas_m_s"] for a in hits],
                [ya] * len(hits),
                marker,
                ms=ms,
                mfc=color,
                mec="black",
                mew=0.8,
                ls="none",
                zorder=5,
                label=f"{level} alarm, {what} ({len(hits)})",
            )
    by_speed: dict[float, list[str]] = {}
    for a in alarms:
        if a.get("window") == "test_point":
            tag = a["kind"] + ("" if a["mode"] is None else f" m{a['mode']}")
            by_speed.setdefault(round(a["airspeed_eas_m_s"], 1), []).append(tag)
    ax_z.set_xlim(*xlim)
    texts = [", ".join(dict.fromkeys(tags)) for tags in by_speed.values()]
    width_in = ax_z.get_window_extent().width / fig.dpi
    rows = report_aids.stack_labels(
        list(by_speed), [report_aids.label_width(t, xlim, width_in, 7) for t in texts]
    )
    for (v_a, _), text, row in zip(by_speed.items(), texts, rows):  # rows: no two labels overlap
        ax_z.annotate(
            text,
            (v_a, ya),
            xytext=(0, 11 + 10 * row),
            textcoords="offset points",
            ha="center",
            fontsize=7,
            color="#7f0000",
        )
    report_aids.draw(ax_z, report, loci, _color)

    ax_f.set_ylabel("damped frequency [Hz]")
    ax_z.set_ylabel("damping ratio ζ [% of critical]")
    ax_z.set_xlabel("equivalent airspeed [m/s]")
    from flutterwatch.service import display

    if display.speed_unit() != "si":  # --units knots|ft/s: a second EAS scale under the first
        k = display.to_display(1.0)
        sec = ax_z.secondary_xaxis(-0.16, functions=(lambda v: v * k, lambda u: u / k))
        sec.set_xlabel(f"equivalent airspeed [{display.speed_label()}]")
    ax_z.set_xlim(*xlim)
    for ax in (ax_f, ax_z):
        ax.grid(True, alpha=0.3)
    ax_f.legend(loc="upper left", fontsize=8, ncol=2, framealpha=0.9)
    if ax_z.get_legend_handles_labels()[0]:
        # outside, right of the axis: the go / no-go tags run along its top
        ax_z.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    if title is None:
        rp = report.get("replay") or {}
        title = (
            f"{Path(rp['session']).name if rp.get('session') else 'session'}: "
            f"{len(tps)} test points, {len(alarms)} alarms (points: measured ±2σ; "
            "lines: predicted)"
        )
    ax_f.set_title(title, fontsize=10)
    out = Path(path)
    try:
        fig.savefig(out, dpi=dpi, bbox_inches="tight")
    except OSError as exc:
        raise RecordingError(f"cannot write plot {out}: {exc.strerror}") from None
    finally:
        plt.close(fig)
    return out
