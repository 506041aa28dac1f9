"""The one test-point table, from a session report: ``flutterwatch replay --table`` prints it and
the demo's final table is it (with the demo's summary lines under it).

One row per identified mode of each test point (the test point's id, time and EAS on its first
row), then the alarms. Damping in percent of critical; every sigma is one standard deviation;
predicted values are the loci's at the test point's EAS (blank for an unmatched mode)::

    TP   t [s]  EAS [m/s]  mode  f [Hz]          f pred  zeta [%]      zeta pred  MAC   method   alarms
    TP1   10.0      80.0     1   15.012±0.021    15.000  3.95±0.41     4.00       0.99  ssi-cov  caution threshold m1
"""

from __future__ import annotations

from typing import Any

from flutterwatch.service import display

NS = 1e9


def _pm(x: float | None, s: float | None, fmt: str, scale: float = 1.0) -> str:
    if x is None:
        return "-"
    text = format(x * scale, fmt)
    return text + ("±?" if s is None else "±" + format(s * scale, fmt))


def _opt(x: float | None, fmt: str, scale: float = 1.0) -> str:
    return "" if x is None else format(x * scale, fmt)


def _alarm_tag(a: dict[str, Any]) -> str:
    mode = "" if a.get("mode") is None else f" m{a['mode']}"
    return f"{a['level']} {a['kind']}{mode}"


def format_table(report: dict[str, Any], *, origin_ns: int | None = None) -> str:
    """The table (a string of lines) of ``report`` (the format of service/sinks/report.py).

    ``origin_ns`` : data time shown as t = 0 (default: the first test point's start).
    """
    tps = report.get("test_points", [])
    alarms = report.get("alarms", [])
    if origin_ns is None:
        origin_ns = min((t["start_ns"] for t in tps if "start_ns" in t), default=0)
    unit = display.speed_label()
    # the model update's flutter speed after each point (issue 17), once per point and mode
    updated = {
        (f["test_point"], f["mode"]): f
        for f in report.get("flutter_estimates", [])
        if f.get("method") == "model_update"
    }
    header = (
        "test point",
        "t [s]",
        f"EAS [{unit}]",
        "mode",
        "f [Hz] ±1σ",
        "f pred",
        "ζ [%] ±1σ",
        "ζ pred",
        "MAC",
        "method",
        *((f"flutter updated [{unit}] ±1σ",) if updated else ()),
        "alarms at this test point",
    )
    rows: list[tuple[str, ...]] = []
    for tp in tps:
        mine = [
            a
            for a in alarms
            if a.get("window") == "test_point" and a.get("test_point_id") == tp["id"]
        ]
        tags = ", ".join(_alarm_tag(a) for a in mine)
        t = f"{(tp['end_ns'] - origin_ns) / NS:.1f}" if "end_ns" in tp else ""
        eas = f"{display.to_display(tp['airspeed_eas_m_s']):.1f}"
        modes = sorted(
            tp["modes"],
            key=lambda m: (
                m["predicted_mode"] is None,
                m["predicted_mode"] or 0,
                m["frequency_hz"],
            ),
        )
        if not modes:
            rows.append(
                (
                    tp["id"],
                    t,
                    eas,
                    "-",
                    "no modes identified",
                    "",
                    "",
                    "",
                    "",
                    "",
                    *(("",) if updated else ()),
                    tags,
                )
            )
        shown: set[tuple[str, int | None]] = set()
        for i, m in enumerate(modes):
            first = i == 0
            key = (tp["id"], m["predicted_mode"])
            u = updated.get(key) if key not in shown else None
            shown.add(key)
            flutter = (
                _pm(
                    display.to_display(u["flutter_speed_eas_m_s"]),
                    display.to_display(u["flutter_speed_std_eas_m_s"]),
                    ".1f",
                )
                if u is not None
                else ""
            )
            rows.append(
                (
                    tp["id"] if first else "",
                    t if first else "",
                    eas if first else "",
                    "?" if m["predicted_mode"] is None else str(m["predicted_mode"]),
                    _pm(m["frequency_hz"], m["frequency_hz_std"], ".3f"),
                    _opt(m["predicted_frequency_hz"], ".3f"),
                    _pm(m["damping_ratio"], m["damping_ratio_std"], ".2f", 100.0),
                    _opt(m["predicted_damping_ratio"], ".2f", 100.0),
                    _opt(m.get("mac"), ".2f"),
                    m.get("method") or "ssi-cov",
                    *((flutter,) if updated else ()),
                    tags if first else "",
                )
            )
    lines = [
        (
            f"Test points ({len(tps)}): EAS = equivalent airspeed, t = end of the test point "
            "(data time from the first block); mode '?' = not matched to a prediction"
        )
    ]
    lines += _grid(header, rows)
    lines.append("")
    lines.append(f"Alarms raised ({len(alarms)})" + ("" if alarms else ": none"))
    if alarms:
        aheader = (
            "level",
            "kind",
            "mode",
            f"EAS [{unit}]",
            "t [s]",
            "window",
            "test point",
            "message",
        )
        arows: list[tuple[str, ...]] = [
            (
                a["level"],
                a["kind"],
                "" if a["mode"] is None else str(a["mode"]),
                f"{display.to_display(a['airspeed_eas_m_s']):.1f}",
                f"{(a['time_ns'] - origin_ns) / NS:.1f}" if "time_ns" in a else "",
                a.get("window", ""),
                a.get("test_point_id", ""),
                a.get("message", ""),
            )
            for a in alarms
        ]
        lines += _grid(aheader, arows)
    return "\n".join(lines)


def _grid(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    right = {1, 2, 3}  # numeric columns right-aligned: t, EAS, mode

    def fmt(cells: tuple[str, ...]) -> str:
        out = []
        for i, (c, w) in enumerate(zip(cells, widths)):
            last = i == len(cells) - 1
            out.append(
                c if last else (c.rjust(w) if i in right and header[0] != "level" else c.ljust(w))
            )
        return "  ".join(out).rstrip()

    return [fmt(header), "  ".join("-" * w for w in widths)] + [fmt(r) for r in rows]
