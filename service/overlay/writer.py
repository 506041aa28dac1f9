"""The monitor's rerun sink: predictions, estimates, raw signals and alarms in one recording.

One explicit :class:`rerun.RecordingStream` (never the global one), to a ``.rrd`` file (default:
test and CI machines have no display) or streamed to a running viewer over gRPC; the blueprint is
sent once, when the sink opens. Two timelines:

``airspeed``
    Equivalent airspeed, a sequence timeline in whole m/s (rerun would print a duration timeline
    as minutes and seconds; 0.5 m/s is well below what a plot over 100-400 m/s resolves). Predicted loci,
    measured estimates, alarm states, and (stamped with the EAS of the latest flight state) the
    spectrum, stabilisation diagram and alarm log. The blueprint's first tab, *Overlay vs EAS*,
    reads on it.
``time``
    Seconds since the session start (the first time stamp the sink sees, or ``time_origin_ns``).
    Raw accelerations, flight state, ingest health, alarm states and log, spectrum and
    stabilisation. The second tab, *Signals vs time*, reads on it.

rerun 0.41 shows one timeline at a time (the time panel's choice), so each tab names its timeline.

Entity paths::

    predicted/{frequency_hz,damping_pct}/mode{k}         lines (see rerun_loci)
    predicted/damping_pct/threshold, .../flutter          alarm threshold line, predicted flutter
    measured/{frequency_hz,damping_pct}/mode{k}           points (or .../unmatched)
    measured/{frequency_hz,damping_pct}/mode{k}/band      +-2 sigma bars: rows (v, lo), (v, hi), (v, NaN)
    measured/{frequency_hz,damping_pct}/sliding/mode{k}   sliding-window estimates (small, faded;
                                                          windows not at a steady EAS left out)
    trend/damping_pct/mode{k}/{tp}[/band], plan/damping_pct/{points,check}, notes/out_of_band
                                                          decision aids (see rerun_aids)
    alarms/latest                                         the latest alarm and go / no-go, wrapped
    accel[/layout{n}]                                     (n_samples, n_channels) scalars per block
    inputs                                                (n_samples, n_inputs) exciter inputs per block
    flight/{eas_m_s,tas_m_s,mach}
    spectrum/{axes,psd}, stabilisation/{axes,poles,predicted}   2-D plots with drawn axes
    alarms/log, alarms/state/mode{k} (or alarms/state/all)
    status/{counters...}, status/summary

The sink is thread-safe (one lock); each ``log_*`` call sets its own times, so nothing leaks
between calls.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flutterwatch.service import wire
from flutterwatch.service.errors import ConfigError, DataError
from flutterwatch.service.overlay.loci import airspeed_index, log_loci, mode_color

if TYPE_CHECKING:
    from flutterwatch.predictor.locifile import LociFile
from flutterwatch.service.overlay import aids as rerun_aids
from flutterwatch.service.sinks.decision_aids import TrendCurve, steady

AIRSPEED = "airspeed"
TIME = "time"
SIGMA_BAND = 2.0  # error bars are +-2 sigma
ACCEL_WINDOW_S = 10.0  # the signals tab shows this much raw acceleration before the cursor
VIEWER_SCHEMES = ("rerun+http://", "rerun+https://", "rerun://")
# a viewer that is unreachable or hung must never hold up the monitor: the connection is made on
# a background thread (rerun waits up to 5 s for it), and closing waits at most this long [s]
VIEWER_CLOSE_TIMEOUT_S = 0.5

LEGEND = rrb.PlotLegend(corner="LeftBottom", visible=True)  # ties each colour to its mode number
ALARM_STATES = ("ok", *wire.ALARM_LEVELS)
ALARM_COLORS = ((60, 170, 80), (70, 130, 220), (240, 170, 30), (220, 40, 40))
UNMATCHED_COLOR = (150, 150, 150)
STABLE_COLOR, UNSTABLE_COLOR = (30, 150, 60), (200, 80, 80)

# 2-D plot frames (spectrum, stabilisation): drawing units, x to the right, y down (rerun 2-D)
_W, _H = 300.0, 160.0
_BOUNDS = rrb.VisualBounds2D(x_range=[-34.0, _W + 10.0], y_range=[-_H - 26.0, 33.0])


class RerunWriter:
    """The monitor's overlay in rerun: predicted loci, measured modes with +-2 sigma, signals, alarms.

    Parameters
    ----------
    rrd_path : str, optional
        Write the recording to this ``.rrd`` file (its directory must exist).
    viewer_url : str, optional
        Stream to a running viewer, e.g. ``rerun+http://127.0.0.1:9876/proxy``.
        Exactly one of ``rrd_path`` and ``viewer_url`` must be given.
    app_id : str
        rerun application id (the blueprint is stored per application id).
    recording_id : str, optional
        rerun recording id; a random one if None.
    time_origin_ns : int, optional
        Session start [ns] for the ``time`` timeline; if None, the first time stamp logged.
    damping_ylim_pct : (float, float)
        Initial damping axis range [%] of the overlay (zoomable in the viewer).
    frequency_ylim_hz : (float, float), optional
        Initial frequency axis range [Hz] (e.g. the identification band); automatic if None.
    sliding_windows : {"steady", "all", "off"}
        Which sliding-window estimates to draw: those whose window stayed at one EAS (within the
        test-point tolerance, :func:`flutterwatch.service.sinks.decision_aids.steady`; the default), all, or none.
    compact : bool
        Rewrite the ``.rrd`` with ``rerun rrd optimize`` at :meth:`close` (far fewer chunks, a
        smaller file, the same content); ``compaction`` then holds (bytes before, after) or why not.

    Raises
    ------
    ConfigError
        Neither or both destinations, an rrd path without the ``.rrd`` suffix or in a missing
        directory, an unknown viewer URL scheme, an empty ``app_id``.
    """

    def __init__(
        self,
        rrd_path: str | None = None,
        viewer_url: str | None = None,
        app_id: str = "flutterwatch",
        recording_id: str | None = None,
        *,
        time_origin_ns: int | None = None,
        damping_ylim_pct: tuple[float, float] = (-2.0, 12.0),
        frequency_ylim_hz: tuple[float, float] | None = None,
        sliding_windows: str = "steady",
        compact: bool = True,
    ) -> None:
        if (rrd_path is None) == (viewer_url is None):
            raise ConfigError(
                "give exactly one of rrd_path and viewer_url, got "
                f"rrd_path={rrd_path!r}, viewer_url={viewer_url!r}"
            )
        if not isinstance(app_id, str) or not app_id:
            raise ConfigError(f"app_id must be a non-empty string, got {app_id!r}")
        if recording_id is not None and (not isinstance(recording_id, str) or not recording_id):
            raise ConfigError(
                f"recording_id must be a non-empty string or None, got {recording_id!r}"
            )
        if rrd_path is not None:
            p = Path(rrd_path)
            if p.suffix != ".rrd":
                raise ConfigError(f"rrd_path = {str(rrd_path)!r} must end in '.rrd'")
            if not p.parent.is_dir():
                raise ConfigError(
                    f"rrd_path = {str(rrd_path)!r}: directory {str(p.parent)!r} does not exist"
                )
        if viewer_url is not None and not (
            isinstance(viewer_url, str) and viewer_url.startswith(VIEWER_SCHEMES)
        ):
            raise ConfigError(
                f"viewer_url = {viewer_url!r} must start with one of {VIEWER_SCHEMES}, "
                "e.g. rerun+http://127.0.0.1:9876/proxy"
            )
        for name, lim in (
            ("damping_ylim_pct", damping_ylim_pct),
            ("frequency_ylim_hz", frequency_ylim_hz),
        ):
            if lim is not None and not (
                len(lim) == 2 and all(math.isfinite(x) for x in lim) and lim[0] < lim[1]
            ):
                raise ConfigError(f"{name} = {lim!r} must be two finite numbers lo < hi")

        if sliding_windows not in ("steady", "all", "off"):
            raise ConfigError(
                f"sliding_windows = {sliding_windows!r} must be 'steady', 'all' or 'off'"
            )
        self.rrd_path, self.viewer_url, self.app_id = rrd_path, viewer_url, app_id
        self.sliding_windows, self.compact = sliding_windows, bool(compact)
        self.compaction: tuple[int, int] | str | None = None
        self.sliding_left_out = 0  # sliding estimates not drawn (window not at a steady EAS)
        self._flight_eas: list[tuple[int, float]] = []  # (time, EAS) of every flight state
        self._trend_paths: dict[int, str] = {}
        self._latest_text: dict[str, str] = {}
        self._lock = threading.Lock()
        self._origin_ns = None if time_origin_ns is None else int(time_origin_ns)
        self._eas_m_s: float | None = None  # latest flight state's EAS, stamps the "latest" plots
        self._loci: LociFile | None = None
        self._loci_range: tuple[float, float] | None = None
        self._layouts: dict[tuple[str, ...], str] = {}
        self._styled: set[str] = set()
        self._closed = False
        self._connecting: threading.Thread | None = None
        self.viewer_error = ""  # why the viewer connection failed or did not close in time

        self.rec = rr.RecordingStream(app_id, recording_id=recording_id)
        self.rec.set_log_time_enabled(False)  # only our two timelines in the time panel
        self.rec.set_log_tick_enabled(False)
        bp = blueprint(damping_ylim_pct, frequency_ylim_hz)
        if rrd_path is not None:
            self.rec.save(rrd_path, default_blueprint=bp)
        else:  # rerun buffers what is logged until the connection is up
            self._connecting = threading.Thread(
                target=self._background,
                args=(lambda: self.rec.connect_grpc(viewer_url, default_blueprint=bp),),
                name="rerun-connect",
                daemon=True,
            )
            self._connecting.start()

    # --- time -----------------------------------------------------------------------------

    def _t(self, time_ns: int) -> np.timedelta64:
        """Session time of ``time_ns`` as a duration (exact ns)."""
        if self._origin_ns is None:
            self._origin_ns = int(time_ns)
        return np.timedelta64(int(time_ns) - self._origin_ns, "ns")

    def _stamp(self, time_ns: int | None, eas_m_s: float | None) -> None:
        self.rec.reset_time()
        if time_ns is not None:
            self.rec.set_time(TIME, duration=self._t(time_ns))
        if eas_m_s is not None:
            self.rec.set_time(AIRSPEED, sequence=airspeed_index(eas_m_s))

    # --- predictions ----------------------------------------------------------------------

    def log_predictions(self, loci: LociFile, modes: Sequence[int] | None = None) -> None:
        """Predicted frequency [Hz] and damping [%] vs airspeed [m/s] (``speeds * loci.speed_m_s``).

        Also marks the predicted flutter points (damping 0 at the flutter speed) and starts each
        mode's alarm lane in the ``ok`` state. ``loci`` is a :class:`flutterwatch.predictor.locifile.LociFile`;
        ``modes`` restricts the overlay to these mode numbers (e.g. those inside the
        identification band); all if None.
        """
        if modes is not None:
            known = {m.mode for m in loci.modes}
            unknown = sorted(set(modes) - known)
            if unknown:
                raise DataError(f"modes {unknown} are not in the loci (modes {sorted(known)})")
            loci = replace(loci, modes=tuple(m for m in loci.modes if m.mode in set(modes)))
        with self._lock:
            log_loci(self.rec, loci, speed_scale=loci.speed_m_s, timeline=AIRSPEED)
            v = np.asarray(loci.speeds, float) * loci.speed_m_s
            self._loci, self._loci_range = loci, (float(v[0]), float(v[-1]))
            shown = {m.mode for m in loci.modes}
            flutter = [
                f for f in loci.flutter if f.get("speed") is not None and f.get("mode") in shown
            ]
            if flutter:
                speeds = np.array([f["speed"] * loci.speed_m_s for f in flutter])
                order = np.argsort(speeds)
                rr.send_columns(
                    "predicted/damping_pct/flutter",
                    indexes=[rr.TimeColumn(AIRSPEED, sequence=airspeed_index(speeds[order]))],
                    columns=rr.Scalars.columns(scalars=np.zeros(len(flutter))),
                    recording=self.rec,
                )
                which = ", ".join(str(flutter[i]["mode"]) for i in order)
                rr.log(
                    "predicted/damping_pct/flutter",
                    rr.SeriesPoints(
                        names=f"predicted flutter (mode {which})",
                        colors=[(255, 255, 255)],
                        markers="cross",
                        marker_sizes=10.0,
                    ),
                    static=True,
                    recording=self.rec,
                )
            for (
                m
            ) in loci.modes:  # every predicted mode starts "ok", at session start and lowest speed
                self._set_state(
                    f"mode{m.mode}", "ok", time_ns=None, eas_m_s=float(v[0]), at_start=True
                )

    def log_damping_threshold(self, damping_ratio: float) -> None:
        """A horizontal line at the alarm threshold ``damping_ratio`` [-] over the loci's speed range."""
        if self._loci_range is None:
            raise DataError(
                "log_damping_threshold needs the speed range: call log_predictions first"
            )
        if not (math.isfinite(damping_ratio) and -1 < damping_ratio < 1):
            raise DataError(f"damping_ratio = {damping_ratio!r} must be finite in (-1, 1)")
        with self._lock:
            v = np.array(self._loci_range)
            rr.send_columns(
                "predicted/damping_pct/threshold",
                indexes=[rr.TimeColumn(AIRSPEED, sequence=airspeed_index(v))],
                columns=rr.Scalars.columns(scalars=np.full(2, 100.0 * damping_ratio)),
                recording=self.rec,
            )
            rr.log(
                "predicted/damping_pct/threshold",
                rr.SeriesLines(
                    names=f"threshold {100 * damping_ratio:g} %", colors=[(230, 30, 30)], widths=3.0
                ),
                static=True,
                recording=self.rec,
            )

    # --- measurements ---------------------------------------------------------------------

    def log_estimate(self, est: Any) -> None:
        """Measured modes of a :class:`flutterwatch.service.wire.EstimateMsg` at its EAS, with +-2 sigma bars.

        Points go to ``measured/frequency_hz/<mode>`` [Hz] and ``measured/damping_pct/<mode>`` [%]
        on the ``airspeed`` timeline (``<mode>`` = ``mode{k}`` of the matched predicted mode, or
        ``unmatched``); the bars to ``<...>/band`` as rows lo, hi, NaN at the same EAS (the NaN
        breaks the line between estimates).
        """
        groups: dict[str, list[Any]] = {}
        for m in est.modes:
            key = "unmatched" if m.predicted_mode is None else f"mode{m.predicted_mode}"
            groups.setdefault(key, []).append(m)
        v = float(est.airspeed_eas_m_s)
        sliding = est.window == "sliding"
        with self._lock:
            if sliding and not self._draw_window(est):
                self.sliding_left_out += 1
                return
            for key, modes in groups.items():
                color = (
                    UNMATCHED_COLOR if key == "unmatched" else mode_color(modes[0].predicted_mode)
                )
                label = "unmatched" if key == "unmatched" else f"mode {modes[0].predicted_mode}"
                # the same name for the mode's points, bars, sliding marks, lines: one legend entry
                for quantity, scale, value, std in (
                    ("frequency_hz", 1.0, "frequency_hz", "frequency_hz_std"),
                    ("damping_pct", 100.0, "damping_ratio", "damping_ratio_std"),
                ):
                    y = np.array([scale * getattr(m, value) for m in modes])
                    s = np.array([scale * SIGMA_BAND * getattr(m, std) for m in modes])
                    if sliding:  # small faded marks, no bars: the test points carry the decision
                        self._points(
                            f"measured/{quantity}/sliding/{key}",
                            v,
                            y,
                            label=label,
                            color=rerun_aids._faded(color),
                            marker="plus",
                            size=2.5,
                        )
                        continue
                    path = f"measured/{quantity}/{key}"
                    self._points(path, v, y, label=label, color=color)
                    band = np.column_stack([y - s, y + s, np.full_like(y, np.nan)]).ravel()
                    self._points(f"{path}/band", v, band, label=label, color=color, line=True)
            self._log_sizing_flags(est)

    def _log_sizing_flags(self, est: Any) -> None:
        """A WARN line in ``measured/flags`` for each mode with an identification sizing flag."""
        from flutterwatch.identify.result import SIZING_FLAGS

        for m in est.modes:
            flags = [q for q in m.quality if q in SIZING_FLAGS]
            if not flags:
                continue
            who = "unmatched" if m.predicted_mode is None else f"mode {m.predicted_mode}"
            text = (
                f"{who} {m.frequency_hz:.2f} Hz ζ {100 * m.damping_ratio:.2f} % at "
                f"{est.airspeed_eas_m_s:.1f} m/s EAS ({est.window}): {', '.join(flags)}"
            )
            self._stamp(est.time_ns, est.airspeed_eas_m_s)
            rr.log("measured/flags", rr.TextLog(text, level="WARN"), recording=self.rec)
            self.rec.reset_time()

    def _draw_window(self, est: Any) -> bool:
        """Whether a sliding estimate is drawn (``sliding_windows``; steady: one EAS over the window)."""
        if self.sliding_windows != "steady":
            return self.sliding_windows == "all"
        keep = est.window_start_ns - 600 * 10**9  # windows arrive in order: forget older air data
        self._flight_eas = [(t, v) for t, v in self._flight_eas if t >= keep]
        eas = [v for t, v in self._flight_eas if est.window_start_ns <= t <= est.window_end_ns]
        return steady(eas)

    def _points(
        self,
        path: str,
        v: float,
        y: np.ndarray,
        *,
        label: str,
        color: tuple[int, int, int],
        line: bool = False,
        marker: str = "circle",
        size: float = 5.0,
    ) -> None:
        rr.send_columns(
            path,
            indexes=[rr.TimeColumn(AIRSPEED, sequence=np.full(y.size, airspeed_index(v)))],
            columns=rr.Scalars.columns(scalars=y),
            recording=self.rec,
        )
        if path not in self._styled:  # style once per entity (static)
            style = (
                rr.SeriesLines(names=label, colors=[color], widths=1.5, aggregation_policy="off")
                if line
                else rr.SeriesPoints(names=label, colors=[color], markers=marker, marker_sizes=size)
            )
            rr.log(path, style, static=True, recording=self.rec)
            self._styled.add(path)

    def log_accel(self, block: Any) -> None:
        """Samples of a :class:`flutterwatch.service.wire.AccelBlock` vs session time, one series per channel.

        One ``send_columns`` call per block; entity ``accel`` for the first channel set, and
        ``accel/layout{n}`` for each further distinct one (a publisher restart with other channels).
        """
        t = np.asarray(block.times_ns(), np.int64)
        with self._lock:
            path = self._layouts.get(block.channels)
            if path is None:
                n = len(self._layouts)
                path = "accel" if n == 0 else f"accel/layout{n + 1}"
                self._layouts[block.channels] = path
                names = [f"{c} [{u}]" for c, u in zip(block.channels, block.units)]
                colors = [_channel_color(j) for j in range(len(names))]
                rr.log(
                    path,
                    rr.SeriesLines(names=names, colors=colors, widths=1.0),
                    static=True,
                    recording=self.rec,
                )
            if self._origin_ns is None:
                self._origin_ns = int(t[0])
            rr.send_columns(
                path,
                indexes=[
                    rr.TimeColumn(TIME, duration=(t - self._origin_ns).astype("timedelta64[ns]"))
                ],
                columns=rr.Scalars.columns(scalars=block.samples),
                recording=self.rec,
            )
            if getattr(block, "has_inputs", False):  # exciter forces / commands (issue 19)
                key = "inputs:" + ",".join(block.input_channels)
                if key not in self._styled:
                    names = [
                        f"{c} [{u}] at {q}"
                        for c, u, q in zip(
                            block.input_channels, block.input_units, block.input_points
                        )
                    ]
                    rr.log(
                        "inputs",
                        rr.SeriesLines(
                            names=names,
                            colors=[_channel_color(j) for j in range(len(names))],
                            widths=1.0,
                        ),
                        static=True,
                        recording=self.rec,
                    )
                    self._styled.add(key)
                rr.send_columns(
                    "inputs",
                    indexes=[
                        rr.TimeColumn(
                            TIME, duration=(t - self._origin_ns).astype("timedelta64[ns]")
                        )
                    ],
                    columns=rr.Scalars.columns(scalars=block.inputs),
                    recording=self.rec,
                )

    def log_flight(self, state: Any) -> None:
        """EAS, TAS [m/s] and Mach of a :class:`flutterwatch.service.wire.FlightState` vs session time."""
        with self._lock:
            self._eas_m_s = float(state.airspeed_eas_m_s)
            self._flight_eas.append((int(state.time_ns), self._eas_m_s))
            self._stamp(state.time_ns, None)
            rr.log("flight/eas_m_s", rr.Scalars(state.airspeed_eas_m_s), recording=self.rec)
            rr.log("flight/tas_m_s", rr.Scalars(state.airspeed_true_m_s), recording=self.rec)
            rr.log("flight/mach", rr.Scalars(state.mach), recording=self.rec)
            if "flight" not in self._styled:
                self._styled.add("flight")
                for name, label, color in (
                    ("eas_m_s", "EAS [m/s]", (31, 119, 180)),
                    ("tas_m_s", "TAS [m/s]", (255, 127, 14)),
                    ("mach", "Mach [-]", (44, 160, 44)),
                ):
                    rr.log(
                        f"flight/{name}",
                        rr.SeriesLines(names=label, colors=[color]),
                        static=True,
                        recording=self.rec,
                    )
            self.rec.reset_time()

    # --- latest identification ------------------------------------------------------------

    def log_spectrum(
        self, time_ns: int, freqs_hz: np.ndarray, psd: np.ndarray, channels: tuple[str, ...]
    ) -> None:
        """PSD of the current window, drawn as log10 lines on a frequency axis.

        Parameters
        ----------
        time_ns : int
            Time of the window [ns] (stamped also at the latest EAS, if a flight state was seen).
        freqs_hz : shape (n_f,), ascending, >= 0 [Hz]
        psd : shape (n_f, n_ch), >= 0 [unit^2/Hz]; zeros are floored 12 decades below the peak
        channels : n_ch channel names
        """
        f = np.asarray(freqs_hz, float)
        p = np.asarray(psd, float)
        if p.ndim == 1:
            p = p[:, None]
        if f.ndim != 1 or f.size < 2 or p.shape != (f.size, len(channels)):
            raise DataError(
                f"spectrum: freqs_hz shape {f.shape} and psd shape {np.shape(psd)} must be "
                f"(n_f,) and (n_f, {len(channels)}) with n_f >= 2"
            )
        if not (
            np.all(np.isfinite(f))
            and np.all(np.diff(f) > 0)
            and np.all(np.isfinite(p))
            and np.all(p >= 0)
        ):
            raise DataError("spectrum: freqs_hz must be finite and ascending, psd finite and >= 0")
        peak = float(p.max()) if p.max() > 0 else 1.0
        logp = np.log10(np.maximum(p, peak * 1e-12))
        lo, hi = math.floor(float(logp.min())), math.ceil(float(logp.max()))
        hi = hi if hi > lo else lo + 1
        fmax = float(f[-1])
        x = f / fmax * _W
        strips = [
            np.column_stack([x, -(logp[:, j] - lo) / (hi - lo) * _H]) for j in range(p.shape[1])
        ]
        colors = [_channel_color(j) for j in range(p.shape[1])]
        with self._lock:
            self._stamp(time_ns, self._eas_m_s)
            step = 1 if hi - lo <= 6 else 2
            _log_frame(
                self.rec,
                "spectrum/axes",
                fmax,
                [(float(k), f"1e{k}") for k in range(lo, hi + 1) if (k - lo) % step == 0],
                lo,
                hi,
                "PSD",
            )
            rr.log(
                "spectrum/psd",
                rr.LineStrips2D(
                    strips,
                    colors=colors,
                    radii=rr.Radius.ui_points(1.0),
                    labels=list(channels),
                    show_labels=False,
                ),
                recording=self.rec,
            )
            self.rec.reset_time()

    def log_stabilisation(
        self, time_ns: int, orders: np.ndarray, freqs_hz: np.ndarray, stable: np.ndarray
    ) -> None:
        """Stabilisation diagram of the latest identification: poles at (frequency, model order).

        Parameters
        ----------
        time_ns : int
            Time of the identification [ns] (stamped also at the latest EAS).
        orders : shape (n_poles,), model order of each pole [-]
        freqs_hz : shape (n_poles,), pole frequency [Hz], >= 0
        stable : shape (n_poles,), bool; stable poles in green, others small and red

        The predicted frequencies at the latest EAS (when loci were logged) are drawn as dashed
        vertical lines in the modes' colours.
        """
        o = np.asarray(orders, float).ravel()
        f = np.asarray(freqs_hz, float).ravel()
        s = np.asarray(stable, bool).ravel()
        if not (o.shape == f.shape == s.shape) or o.size == 0:
            raise DataError(
                f"stabilisation: orders, freqs_hz and stable must have one non-zero length, "
                f"got {np.shape(orders)}, {np.shape(freqs_hz)}, {np.shape(stable)}"
            )
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(f)) and np.all(f >= 0)):
            raise DataError("stabilisation: orders and freqs_hz must be finite, freqs_hz >= 0")
        fmax = _nice_ceil(float(f.max()) * 1.02)
        pred = [(m, fp) for m, fp in self._predicted_at(self._eas_m_s) if fp <= fmax]
        omax = _nice_ceil(float(o.max()))
        xy = np.column_stack([f / fmax * _W, -o / omax * _H])
        ticks = [(float(k), f"{k:g}") for k in _nice_ticks(omax)]
        with self._lock:
            self._stamp(time_ns, self._eas_m_s)
            _log_frame(self.rec, "stabilisation/axes", fmax, ticks, 0.0, omax, "order")
            rr.log(
                "stabilisation/poles",
                rr.Points2D(
                    xy,
                    colors=np.where(s[:, None], STABLE_COLOR, UNSTABLE_COLOR),
                    radii=np.where(s, rr.Radius.ui_points(3.0), rr.Radius.ui_points(1.5)),
                ),
                recording=self.rec,
            )
            if pred:
                strips = [_dashed(fp / fmax * _W) for _, fp in pred]
                rr.log(
                    "stabilisation/predicted",
                    rr.LineStrips2D(
                        [seg for st in strips for seg in st],
                        colors=[mode_color(m) for (m, _), st in zip(pred, strips) for _ in st],
                        radii=rr.Radius.ui_points(0.75),
                    ),
                    recording=self.rec,
                )
                rr.log(
                    "stabilisation/predicted/labels",
                    rr.Points2D(
                        [(fp / fmax * _W, -_H - 6.0) for _, fp in pred],
                        radii=0.0,
                        labels=[str(m) for m, _ in pred],
                        colors=[mode_color(m) for m, _ in pred],
                        show_labels=True,
                    ),
                    recording=self.rec,
                )
            else:
                rr.log("stabilisation/predicted", rr.Clear(recursive=True), recording=self.rec)
            self.rec.reset_time()

    def _predicted_at(self, eas_m_s: float | None) -> list[tuple[int, float]]:
        loci = self._loci
        if loci is None or eas_m_s is None or self._loci_range is None:
            return []
        if not self._loci_range[0] <= eas_m_s <= self._loci_range[1]:
            return []
        out = []
        for mode, w, _z, _shape in loci.at_speed(eas_m_s / loci.speed_m_s):
            if math.isfinite(w) and w > 0:
                out.append((mode, w / (2 * np.pi)))
        return out

    # --- alarms and health ----------------------------------------------------------------

    def log_alarm(self, alarm: Any) -> None:
        """A :class:`flutterwatch.service.wire.AlarmMsg`: a text-log line with its level and the mode's state lane.

        The state of ``alarms/state/mode{k}`` (``alarms/state/all`` without a mode) becomes the
        alarm's level at its time and EAS, and stays until the next alarm or :meth:`clear_alarm`.
        """
        mode = "all" if alarm.mode is None else f"mode{alarm.mode}"
        flags = f" [quality: {', '.join(alarm.quality)}]" if alarm.quality else ""
        who = "all modes" if alarm.mode is None else f"mode {alarm.mode}"
        text = (
            f"{who}, {alarm.kind} at {alarm.airspeed_eas_m_s:.1f} m/s EAS: {alarm.message}{flags}"
        )
        color = (
            ALARM_COLORS[ALARM_STATES.index(alarm.level)] if alarm.level in ALARM_STATES else None
        )
        with self._lock:
            self._stamp(alarm.time_ns, alarm.airspeed_eas_m_s)
            rr.log(
                "alarms/log",
                rr.TextLog(text, level=alarm.level.upper(), color=color),
                recording=self.rec,
            )
            self._latest("alarm", f"**{alarm.level.upper()}** {text}")
            self._set_state(mode, alarm.level, alarm.time_ns, alarm.airspeed_eas_m_s)
            self.rec.reset_time()

    def log_decision(self, time_ns: int, eas_m_s: float, text: str, decision: str) -> None:
        """The go / no-go after a test point (or a note): a line in the alarm log."""
        level = {"go": "INFO", "hold": "WARN", "no-go": "ERROR"}.get(decision, "DEBUG")
        with self._lock:
            self._stamp(time_ns, eas_m_s)
            rr.log(
                "alarms/log",
                rr.TextLog(f"{decision.upper()}: {text}", level=level),
                recording=self.rec,
            )
            if decision in ("go", "hold", "no-go"):
                self._latest("decision", f"**{decision.upper()}** {text}")
            self.rec.reset_time()

    def log_model_update(self, update: Any) -> None:
        """The model updated after a test point: its loci, flutter marker and band
        (:mod:`flutterwatch.service.overlay.update`), and a line in the alarm log."""
        from flutterwatch.service.overlay.update import log_model_update
        from flutterwatch.service.sinks.adapters import model_update_line

        with self._lock:
            self._updated = log_model_update(
                self.rec, update, getattr(self, "_updated", []), AIRSPEED
            )
            self._stamp(update.time_ns, update.airspeed_eas_m_s)
            rr.log(
                "alarms/log",
                rr.TextLog(model_update_line(update), level="INFO"),
                recording=self.rec,
            )
            self.rec.reset_time()

    def _latest(self, what: str, text: str) -> None:
        """``alarms/latest``: the latest alarm and decision as wrapped markdown (times already set)."""
        self._latest_text[what] = text
        body = "\n\n".join(
            self._latest_text[k] for k in ("decision", "alarm") if k in self._latest_text
        )
        rr.log(
            "alarms/latest", rr.TextDocument(body, media_type="text/markdown"), recording=self.rec
        )

    def log_trend(
        self, curve: TrendCurve, label: str, next_eas_m_s: float | None, check_eas_m_s: float
    ) -> None:
        """A mode's damping trend after test point ``label``, with its band up to the check speed.

        The previous trend of the mode is hidden (still in the legend); the next planned point
        and the check speed are marked at the trend's value.
        """
        with self._lock:
            self._trend_paths[curve.mode] = rerun_aids.log_trend(
                self.rec,
                curve,
                label,
                self._trend_paths.get(curve.mode),
                next_eas_m_s,
                check_eas_m_s,
            )

    def log_plan(self, planned_eas_m_s: Sequence[float]) -> None:
        """The planned test points [m/s EAS], marked on the damping plot's 0 % line."""
        with self._lock:
            rerun_aids.log_plan(self.rec, planned_eas_m_s)

    def log_out_of_band(
        self, modes: Sequence[tuple[int, float, float]], band_hz: tuple[float, float]
    ) -> None:
        """Note the predicted modes (mode, f_min, f_max [Hz]) left out: outside the band."""
        with self._lock:
            rerun_aids.log_out_of_band(self.rec, modes, band_hz)

    def clear_alarm(self, time_ns: int, mode: int | None, eas_m_s: float | None = None) -> None:
        """Set the alarm state of ``mode`` (None: the all-modes lane) back to ``ok``."""
        with self._lock:
            self._set_state(
                "all" if mode is None else f"mode{mode}",
                "ok",
                time_ns,
                self._eas_m_s if eas_m_s is None else eas_m_s,
            )

    def _set_state(
        self,
        lane: str,
        state: str,
        time_ns: int | None,
        eas_m_s: float | None,
        at_start: bool = False,
    ) -> None:
        path = f"alarms/state/{lane}"
        if path not in self._styled:
            self._styled.add(path)
            rr.log(path, _state_config(), static=True, recording=self.rec)
        self._stamp(time_ns, eas_m_s)
        if at_start:
            self.rec.set_time(TIME, duration=np.timedelta64(0, "ns"))
        rr.log(path, rr.StateChange(state=state), recording=self.rec)
        self.rec.reset_time()

    def log_status(self, time_ns: int, counters: Mapping[str, Any]) -> None:
        """Ingest health counters (e.g. blocks, gaps, drops, malformed) vs session time.

        Each counter is a series ``status/<name>``; ``status/summary`` is a table of the latest values.

        Raises
        ------
        DataError
            A counter that is not a finite real number.
        """
        values: dict[str, float] = {}
        for name, value in counters.items():
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float, np.integer, np.floating))
                or not math.isfinite(float(value))
            ):
                raise DataError(f"status counter {name!r} = {value!r} must be a finite number")
            values[str(name)] = float(value)
        with self._lock:
            self._stamp(time_ns, None)
            for name, value in values.items():
                rr.log(
                    f"status/{rr.escape_entity_path_part(name)}",
                    rr.Scalars(value),
                    recording=self.rec,
                )
            rows = "\n".join(f"| {n} | {v:g} |" for n, v in values.items())
            rr.log(
                "status/summary",
                rr.TextDocument(
                    f"| counter | value |\n|---|---:|\n{rows}", media_type="text/markdown"
                ),
                recording=self.rec,
            )
            self.rec.reset_time()

    def close(self) -> None:
        """Flush everything and close the file (or the viewer connection). Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self.viewer_url is None:
                self.rec.flush()
                self.rec.disconnect()
                if self.compact:
                    self.compaction = rerun_aids.compact_rrd(self.rrd_path)
                return
        # a viewer: bounded, whatever state the connection is in (never blocks shutdown)
        closing = threading.Thread(
            target=self._background, args=(self._close_viewer,), name="rerun-close", daemon=True
        )
        closing.start()
        closing.join(VIEWER_CLOSE_TIMEOUT_S)
        if closing.is_alive():
            self.viewer_error = (
                f"viewer {self.viewer_url} did not take the data within "
                f"{VIEWER_CLOSE_TIMEOUT_S:g} s; not waiting for it"
            )
            rr.unregister_shutdown()  # rerun's exit handler would wait for it again

    def _close_viewer(self) -> None:
        if self._connecting is not None:
            self._connecting.join()
        try:
            self.rec.flush(timeout_sec=VIEWER_CLOSE_TIMEOUT_S)
        finally:
            self.rec.disconnect()

    def _background(self, fn: Any, *args: Any) -> None:
        """Run ``fn`` on a helper thread: a failure is recorded, never raised on the thread."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - rerun raises RuntimeError, gRPC errors ...
            self.viewer_error = f"viewer {self.viewer_url}: {' '.join(str(exc).split())}"[:200]

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# blueprint


def blueprint(
    damping_ylim_pct: tuple[float, float] = (-2.0, 12.0),
    frequency_ylim_hz: tuple[float, float] | None = None,
    active_tab: int = 0,
) -> rrb.Blueprint:
    """The monitor's layout: *Overlay vs EAS* (airspeed timeline) and *Signals vs time* tabs.

    ``active_tab`` 0 selects the overlay and the ``airspeed`` timeline, 1 the signals and ``time``.
    """

    def alarms_log() -> rrb.TextLogView:
        cols = rrb.TextLogColumns(
            text_log_columns=[
                rrb.components.TextLogColumn("LogLevel"),
                rrb.components.TextLogColumn("Body"),
                rrb.components.TextLogColumn("EntityPath", visible=False),
            ]
        )
        return rrb.TextLogView(origin="/alarms/log", name="alarms", columns=cols)

    def plot2d(origin: str, name: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=origin, name=name, visual_bounds=_BOUNDS)

    overlay = rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(
                name="frequency [Hz] vs EAS [m/s]",
                contents=["/predicted/frequency_hz/**", "/measured/frequency_hz/**"],
                axis_y=None
                if frequency_ylim_hz is None
                else rrb.ScalarAxis(range=frequency_ylim_hz),
                plot_legend=LEGEND,
            ),
            rrb.TimeSeriesView(
                name="damping ratio [% of critical] vs EAS [m/s]: predicted lines, "
                "test points ±2σ, trend ±2σ to the check speed",
                contents=[
                    "/predicted/damping_pct/**",
                    "/measured/damping_pct/**",
                    "/trend/damping_pct/**",
                    "/plan/damping_pct/**",
                ],
                axis_y=rrb.ScalarAxis(range=damping_ylim_pct),
                plot_legend=LEGEND,
            ),
            row_shares=[1, 1.25],
        ),
        rrb.Vertical(
            plot2d(
                "/stabilisation",
                "stabilisation diagram at the cursor's EAS: model order vs frequency [Hz]",
            ),
            rrb.StateTimelineView(origin="/alarms/state", name="alarm state per mode vs EAS"),
            rrb.TextDocumentView(origin="/alarms/latest", name="latest go / no-go and alarm"),
            alarms_log(),
            row_shares=[1.3, 0.9, 0.8, 0.7],
        ),
        column_shares=[1.45, 1],
        name="Overlay vs EAS (timeline: airspeed)",
    )

    def last(
        seconds: float | None,
    ) -> rrb.VisibleTimeRange:  # the last ``seconds`` up to the cursor
        start = (
            rrb.TimeRangeBoundary.infinite()
            if seconds is None
            else rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds)
        )
        return rrb.VisibleTimeRange(TIME, start=start, end=rrb.TimeRangeBoundary.cursor_relative())

    whole = rrb.TimeAxis(
        view_range=rrb.TimeRange(
            start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
        )
    )
    signals = rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(
                origin="/accel",
                name=f"accelerations, last {ACCEL_WINDOW_S:g} s",
                time_ranges=last(ACCEL_WINDOW_S),
            ),
            rrb.TimeSeriesView(
                origin="/inputs",
                name=f"exciter inputs, last {ACCEL_WINDOW_S:g} s",
                time_ranges=last(ACCEL_WINDOW_S),
            ),
            rrb.TimeSeriesView(
                name="flight: EAS, TAS [m/s]",
                contents=["/flight/eas_m_s", "/flight/tas_m_s"],
                time_ranges=last(None),
                axis_x=whole,
            ),
            rrb.TimeSeriesView(
                name="flight: Mach", contents=["/flight/mach"], time_ranges=last(None), axis_x=whole
            ),
            rrb.StateTimelineView(
                origin="/alarms/state",
                name="alarm state per mode vs time",
                time_ranges=last(None),
                time_view=whole,
            ),
            row_shares=[3, 1.2, 1.4, 0.8, 1.4],
        ),
        rrb.Vertical(
            plot2d("/spectrum", "PSD of the current window vs frequency [Hz]"),
            plot2d("/stabilisation", "stabilisation diagram (latest): order vs frequency [Hz]"),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    origin="/status",
                    name="ingest health (counts)",
                    contents=["/status/**", "- /status/summary"],
                    time_ranges=last(None),
                    axis_x=whole,
                ),
                rrb.TextDocumentView(origin="/status/summary", name="ingest health"),
                column_shares=[1.6, 1],
            ),
            alarms_log(),
            row_shares=[1.3, 1.3, 0.9, 0.7],
        ),
        column_shares=[1.3, 1],
        name="Signals vs time (timeline: time)",
    )
    return rrb.Blueprint(
        rrb.Tabs(overlay, signals, active_tab=active_tab),
        rrb.TimePanel(timeline=AIRSPEED if active_tab == 0 else TIME, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def _state_config() -> Any:
    return rr.StateConfiguration(
        values=list(ALARM_STATES), labels=list(ALARM_STATES), colors=list(ALARM_COLORS)
    )


# ---------------------------------------------------------------------------------------------
# 2-D plot helpers (rerun 0.41 has no x-y plot with numeric axes; these draw a frame)


def _log_frame(
    rec: Any,
    path: str,
    xmax: float,
    yticks: Sequence[tuple[float, str]],
    ylo: float,
    yhi: float,
    ylabel: str,
) -> None:
    """Box, grid and tick labels of a plot spanning x in [0, xmax] and y in [ylo, yhi]."""

    def y(v: float) -> float:
        return -(v - ylo) / (yhi - ylo) * _H

    xt = _nice_ticks(xmax)
    grid = [[(x / xmax * _W, 0.0), (x / xmax * _W, -_H)] for x in xt if 0 < x < xmax]
    grid += [[(0.0, y(v)), (_W, y(v))] for v, _ in yticks if ylo < v < yhi]
    box = [[(0.0, 0.0), (_W, 0.0), (_W, -_H), (0.0, -_H), (0.0, 0.0)]]
    rr.log(
        f"{path}/grid",
        rr.LineStrips2D(grid, colors=[(90, 90, 90)], radii=rr.Radius.ui_points(0.5)),
        recording=rec,
    )
    rr.log(
        f"{path}/box",
        rr.LineStrips2D(box, colors=[(170, 170, 170)], radii=rr.Radius.ui_points(1.0)),
        recording=rec,
    )
    labels = [(x / xmax * _W, 7.0, f"{x:g}") for x in xt] + [(-14.0, y(v), t) for v, t in yticks]
    labels += [(-14.0, -_H - 17.0, ylabel)]  # the x unit is in the view's name
    rr.log(
        f"{path}/labels",
        rr.Points2D(
            [(a, b) for a, b, _ in labels],
            labels=[t for *_, t in labels],
            radii=0.0,
            colors=[(200, 200, 200)],
            show_labels=True,
        ),
        recording=rec,
    )


def _nice_ceil(x: float) -> float:
    """Smallest of 1, 2, 2.5, 5 x 10^k that is >= x (x > 0)."""
    if not x > 0:
        return 1.0
    e = 10.0 ** math.floor(math.log10(x))
    return next(m * e for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * e >= x * (1 - 1e-12))


def _nice_ticks(xmax: float) -> list[float]:
    """About 5 round ticks from 0 to ``xmax``."""
    step = _nice_ceil(xmax / 5)
    return [float(k * step) for k in range(int(xmax / step + 1e-9) + 1)]


def _dashed(x: float, n: int = 12) -> list[list[tuple[float, float]]]:
    edges = np.linspace(0.0, -_H, 2 * n + 1)
    return [[(x, float(edges[2 * i])), (x, float(edges[2 * i + 1]))] for i in range(n)]


_CHANNEL_COLORS = (
    (0, 180, 255),
    (255, 90, 90),
    (120, 220, 90),
    (255, 200, 40),
    (200, 120, 255),
    (255, 140, 200),
    (80, 220, 210),
    (230, 230, 230),
)


def _channel_color(j: int) -> tuple[int, int, int]:
    """Distinct colours for up to 8 channels, then repeating."""
    return _CHANNEL_COLORS[j % len(_CHANNEL_COLORS)]
