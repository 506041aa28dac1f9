"""The one-command demo: predict, fly a simulated flight flutter test, monitor it live, report.

``main(config)`` is everything ``flutterwatch demo`` does after parsing its arguments
(``flutterwatch/commands/demo.py``); see ``docs/demo.md``. In order:

1. **predict** the BAH wing's loci in process (transient strip method, over the speed range
   ``flutterwatch predict`` takes without ``--speeds``: ``predictor/speeds.py``, 10..1450 ft/s
   every 10 ft/s, past the flutter and the divergence) into ``DIR/loci.json``;
2. write the test-point schedule (``DIR/schedule.json``, :func:`demo_schedule`) and the monitor's
   configuration (``DIR/monitor-config.json``, :func:`monitor_config`);
3. start ``flutterwatch monitor`` as a child process, listening on ``tcp/127.0.0.1:PORT`` (zenoh
   peer mode, no router, scouting off), writing ``DIR/session.mcap``, ``DIR/session.rrd`` and
   ``DIR/report.json``; wait for its "listening" line. Its ingest queue *blocks* when full
   (``--on-full block``): on a loaded machine the source then falls behind its pacing instead of
   the monitor dropping samples, so the demo's result does not depend on the machine's load;
4. start ``flutterwatch simulate`` as a second child process connecting to it, paced at
   ``speedup`` x real time; it ends with an end-of-stream notice naming the last sequence number
   of each stream, and the monitor stops by itself once it has received those values (the
   notice may overtake them: :mod:`flutterwatch.service.steps.end_of_stream`): it identifies what is
   pending, finishes its files and exits (SIGTERM if it has not within ``EXIT_TIMEOUT_S``);
5. read the report and the loci back and print the final table (also ``DIR/summary.txt``).

Each child has its own process group (so a terminal's Ctrl-C reaches only the demo, which then
stops the children in order: the source first, then the monitor, each with SIGTERM so that they
finish their files, then SIGKILL to the group after a grace period) and, on Linux, a parent-death
signal (SIGTERM if the demo itself is killed). A child's stdout and stderr go, merged, line by
line to ``DIR/source.log`` / ``DIR/monitor.log``; selected lines are echoed with a fixed prefix
under one lock, so the two streams never interleave within a line.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from flutterwatch import models
from flutterwatch.service.errors import ConfigError, FlutterWatchError

DEFAULT_MODEL = models.path(models.BAH_WING)  # shipped as package data: works from a wheel too
DEFAULT_OUT = Path("out") / "demo"
#: what a run writes into its folder
OUTPUT_NAMES = (
    "loci.json",
    "schedule.json",
    "monitor-config.json",
    "session.mcap",
    "session.rrd",
    "report.json",
    "truth.json",
    "monitor.log",
    "source.log",
    "summary.txt",
)


def fresh_out_dir(base: Path) -> Path:
    """``base`` if it holds no earlier run's outputs, else the first of ``base-2``, ``base-3``,
    ... that holds none: the default output folder never overwrites a recorded session."""

    def used(d: Path) -> bool:
        return any((d / n).exists() or (d / n).is_symlink() for n in OUTPUT_NAMES)

    if not used(base):
        return base
    k = 2
    while used(base.with_name(f"{base.name}-{k}")):
        k += 1
    return base.with_name(f"{base.name}-{k}")


DEFAULT_SPEEDUP = 25.0
AIRCRAFT = "demo"

# The flight: seven test points toward the predicted first flutter (mode 2, 1154.8 ft/s), each
# 90 s of steady flight (turbulence throughout, a modest 30 s log sweep at the start) with 10 s
# accelerations between them: 690 s of flight, 28 s of wall clock at 25x.
SPEEDS_FT_S = (600.0, 750.0, 870.0, 960.0, 1020.0, 1060.0, 1100.0)
DWELL_S = 90.0
ACCELERATION_S = 10.0
TURBULENCE = {"kind": "dryden", "sigma_w": 3.0, "scale_length": 1750.0}  # ft/s, ft: light
EXCITER = {
    "kind": "sweep",
    "at": ["s5_h3"],
    "f0_hz": 1.0,
    "f1_hz": 15.0,
    "duration_s": 30.0,
    "amplitude": 50.0,
    "spacing": "log",
}  # lbf at the tip's 3/4-chord point
WINDOW_HOP_S = 30.0  # the monitor's sliding windows: 30 s long, every 30 s
NOISE_PERCENT = 5.0
SAMPLE_RATE_HZ = 512.0

READY_TIMEOUT_S = 90.0  # monitor start-up (imports rerun, opens zenoh) on a loaded machine
EXIT_TIMEOUT_S = 120.0  # monitor: last identification and file finishing after the flight
GRACE_S = 10.0  # SIGTERM -> SIGKILL
MONITOR_READY = r"flutterwatch monitor: \w+: listening on "  # its subscribers are declared


class DemoError(FlutterWatchError, RuntimeError):
    """A step of the demo failed (a child process exited with an error, or did not start)."""


@dataclass(frozen=True, slots=True)
class DemoConfig:
    """What ``flutterwatch demo`` does.

    Attributes
    ----------
    out_dir : where every output goes (created)
    speedup : pacing of the simulated flight, x real time
    port : zenoh TCP port on 127.0.0.1 for the monitor's listener; None: a free one
    seed : turbulence and sensor-noise seed of the simulated flight
    model_path : the model file (default: the repository's BAH wing)
    python : the interpreter that runs the child processes
    overwrite : replace the outputs of an earlier run in ``out_dir`` (default: refuse)
    """

    out_dir: Path = DEFAULT_OUT
    speedup: float = DEFAULT_SPEEDUP
    port: int | None = None
    seed: int = 1
    model_path: Path = DEFAULT_MODEL
    python: str = field(default_factory=lambda: sys.executable)
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and 0 < self.speedup <= 1000):
            raise ConfigError(f"--speedup {self.speedup!r} must be in (0, 1000]")
        if self.port is not None and not 1 <= self.port <= 65535:
            raise ConfigError(f"--port {self.port!r} must be in 1..65535")
        if not Path(self.model_path).is_file():
            raise ConfigError(
                f"model file {self.model_path} not found (the demo flies the BAH "
                "wing of the repository's models/ folder; give --model PATH)"
            )


@dataclass(frozen=True, slots=True)
class DemoResult:
    """What the demo produced.

    Attributes
    ----------
    complete : the whole schedule was flown and the monitor finished (False: interrupted)
    paths : output name -> path (loci, schedule, config, mcap, rrd, report, logs, summary)
    flutter_eas_m_s : the predicted first flutter speed [m/s EAS] (None: no flutter predicted)
    first_trend_alarm_eas_m_s : EAS [m/s] of the first trend alarm (None: none raised)
    table : the final table as printed
    wall_s : wall-clock duration [s]
    """

    complete: bool
    paths: dict[str, Path]
    flutter_eas_m_s: float | None
    first_trend_alarm_eas_m_s: float | None
    table: str
    wall_s: float


# ----------------------------------------------------------------------------- inputs


def demo_schedule() -> dict[str, Any]:
    """The test-point schedule flown (``docs/simulate.md`` 'Schedule', model units: ft/s, lbf)."""
    return {
        "acceleration_s": ACCELERATION_S,
        "transition_steps": 5,
        "turbulence": TURBULENCE,
        "points": [
            {"airspeed": v, "dwell_s": DWELL_S, "name": f"TP{k + 1}", "excitation": dict(EXCITER)}
            for k, v in enumerate(SPEEDS_FT_S)
        ],
    }


def eas_m_s(speed: float, speed_m_s: float, density_kg_m3: float) -> float:
    """Equivalent airspeed [m/s] of a true airspeed ``speed`` (model units) at a density [kg/m^3]."""
    from flutterwatch.predictor import atmosphere

    return float(atmosphere.eas_from_tas(speed * speed_m_s, density_kg_m3, atmosphere.RHO0_KG_M3))


def monitor_config(plan_eas_m_s: list[float]) -> dict[str, Any]:
    """The monitor's configuration (``docs/alarms.md`` 'Configuration file').

    No band: the identification follows the loci, a sub-band around each of the predicted modes
    2-5 at the current EAS (``identify.modes``: the modes of interest; mode 1 is too heavily
    damped above ~300 ft/s to be identified, modes 6+ are not watched); whole-test-point
    identification plus 30 s sliding windows;
    the plan lets the trend alarm look 15 % beyond the *next* test point. (The
    Zimmerman-Weissenburger margin is on, as by default: mode 2's predicted flutter partner is
    mode 1, too damped to identify, so the monitor reports it not applicable, once.)
    """
    return {
        "identify": {"modes": [2, 3, 4, 5]},
        "segment": {"window_length_s": 30.0, "window_hop_s": WINDOW_HOP_S},
        "plan": {"airspeeds_eas_m_s": [round(v, 3) for v in plan_eas_m_s]},
    }


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ----------------------------------------------------------------------------- child processes


def _parent_death_signal() -> Callable[[], None] | None:
    """A pre-exec hook asking Linux to SIGTERM the child when the demo dies (PR_SET_PDEATHSIG),
    resolved here in the parent so that the forked child only makes one foreign call."""
    if sys.platform != "linux":
        return None
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None  # the explicit clean-up still applies
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong]

    def hook() -> None:
        prctl(1, int(signal.SIGTERM))  # 1 = PR_SET_PDEATHSIG

    return hook


_PRE_EXEC = _parent_death_signal()


class Child:
    """A ``flutterwatch`` subcommand in its own process group; output to a log file and echoed.

    Parameters
    ----------
    name : short label ("source", "monitor"): the log file's name and the echo prefix
    argv : the subcommand and its arguments (after ``python -m flutterwatch.cli``)
    log_path : where the merged stdout/stderr goes
    echo : called with each line worth showing (already prefixed), or never
    keep : predicate on a raw line: echo it or not
    """

    def __init__(
        self,
        name: str,
        python: str,
        argv: list[str],
        log_path: Path,
        echo: Callable[[str], None],
        keep: Callable[[str], bool],
        env: dict[str, str],
    ) -> None:
        self.name = name
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed by reader
        self._log.write("$ " + " ".join([python, "-m", "flutterwatch.cli", *argv]) + "\n")
        self._log.flush()
        self.proc = subprocess.Popen(
            [python, "-m", "flutterwatch.cli", *argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            errors="replace",
            env=env,
            process_group=0,
            # the hook only calls prctl (no locks, no allocation), so forking while the
            # reader threads run is safe
            preexec_fn=_PRE_EXEC,
        )  # noqa: PLW1509
        self._echo = echo
        self._keep = keep
        self._reader = threading.Thread(target=self._read, name=f"demo-{name}", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return int(self.proc.pid)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        try:
            for raw in self.proc.stdout:
                line = raw.rstrip("\n")
                self._log.write(line + "\n")
                self._log.flush()
                with self._cond:
                    self.lines.append(line)
                    self._cond.notify_all()
                if self._keep(line):
                    self._echo(f"  {self.name:<7} | {line}")
        finally:
            self._log.close()
            with self._cond:
                self._cond.notify_all()

    def wait_line(self, pattern: str, timeout_s: float, stop: threading.Event) -> bool:
        """Wait until a line matches the regular expression ``pattern`` from its start (True),
        or the child exits, ``stop`` is set or ``timeout_s`` passes (False)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                if any(rx.match(x) for x in self.lines[seen:]):
                    return True
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if (
                    left <= 0
                    or stop.is_set()
                    or (self.proc.poll() is not None and not self._reader.is_alive())
                ):
                    return False
                self._cond.wait(min(left, 0.2))

    def last_error(self) -> str:
        """The child's last line that reads like an error (else its last line)."""
        self._reader.join(timeout=2.0)
        text = [x.strip() for x in self.lines if x.strip()]
        for x in reversed(text):
            if "error" in x.lower() or x.startswith(("Traceback", "Exception")):
                return x
        return text[-1] if text else "(no output)"

    def stop(self, grace_s: float = GRACE_S) -> int | None:
        """SIGTERM (the child finishes its files), then SIGKILL to its process group."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                pass
        # the group too: anything the child started, even if the child itself has exited
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            rc = self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            rc = None
        self._reader.join(timeout=2.0)
        return rc


def _child_env(out_dir: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1"}
    # rerun's first run writes its analytics settings under XDG_CONFIG_HOME: keep them in DIR
    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME"):
        env.setdefault(var, str(out_dir / ".xdg"))
    return env


def _keep_monitor(line: str) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith("health:")


def _keep_source(line: str) -> bool:
    return bool(line.strip())


# ----------------------------------------------------------------------------- the final table


def _pm(x: float | None, s: float | None, fmt: str, scale: float = 1.0) -> str:
    if x is None:
        return "-"
    return f"{scale * x:{fmt}}" + (f" ± {scale * s:{fmt}}" if s is not None else " ± ?")


def final_table(report: dict[str, Any], flutter: tuple[int, float, float] | None) -> str:
    """The test points and alarms (the one table, :func:`flutterwatch.replay.table.format_table`,
    as ``replay --table`` prints it: measured f and ζ ± σ against the predictions, the estimator,
    the model update's flutter speed), then the predicted flutter, the first trend alarm and the
    last updated flutter speed.

    ``report`` is a report of :mod:`flutterwatch.service.sinks.report`; ``flutter`` the predicted first
    flutter as (mode, EAS [m/s], speed [model units]), or None.
    """
    from flutterwatch.replay.table import format_table
    from flutterwatch.service import display

    updated = {
        (f["test_point"], f["mode"]): f
        for f in report.get("flutter_estimates", [])
        if f.get("method") == "model_update"
    }
    alarms = report.get("alarms", [])
    lines = [format_table(report)]
    lines.append("")
    if flutter is None:
        lines.append("predicted flutter: none in the loci's speed range")
    else:
        f_mode, v_eas, _ = flutter
        lines.append(f"predicted flutter: mode {f_mode} at {display.speed(v_eas)}")
        trend = [a for a in alarms if a["kind"] == "trend"]
        if trend:
            first = trend[0]
            lines.append(
                f"first trend alarm: {first['level']} on mode {first['mode']} at "
                f"{display.speed(first['airspeed_eas_m_s'])} = "
                f"{first['airspeed_eas_m_s'] / v_eas:.2f} x the predicted flutter speed"
            )
        else:
            lines.append("first trend alarm: none")
    last = {}
    for (tp_id, mode), f in updated.items():  # in report order: the last update per mode
        last[mode] = (tp_id, f)
    for mode, (tp_id, f) in sorted(last.items()):
        v = _pm(
            display.to_display(f["flutter_speed_eas_m_s"]),
            display.to_display(f["flutter_speed_std_eas_m_s"]),
            ".1f",
        )
        lines.append(
            f"updated flutter (model update after {tp_id}): mode {mode} at {v} "
            f"{display.speed_label()} EAS"
        )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- main


def _predict(model_path: Path, loci_path: Path) -> tuple[Any, Any, str]:
    """The loci over the model's own speed range (as ``predict`` without ``--speeds``), and the
    range said as ``predict`` says it."""
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import write_loci
    from flutterwatch.predictor.model import load_model
    from flutterwatch.predictor.speeds import default_speeds

    model = load_model(model_path)
    rng = default_speeds(model, lambda v: compute_loci(model, v))
    loci = compute_loci(model, rng.speeds)
    from flutterwatch.service.model_source import model_extra

    write_loci(loci_path, loci, model.units, model_extra(model_path))  # model embedded: updated
    return model, loci, rng.describe(model.units.as_dict()["speed"])


def main(
    config: DemoConfig, stop: threading.Event | None = None, out: TextIO | None = None
) -> DemoResult:
    """Run the demo (see the module docstring); ``stop`` interrupts it cleanly."""
    stop = stop if stop is not None else threading.Event()
    out = out if out is not None else sys.stdout
    lock = threading.Lock()
    t_start = time.monotonic()

    def say(line: str) -> None:
        with lock:
            print(line, file=out, flush=True)

    d = Path(config.out_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create output folder {d}: {exc.strerror}") from None
    paths = {
        "loci": d / "loci.json",
        "schedule": d / "schedule.json",
        "config": d / "monitor-config.json",
        "mcap": d / "session.mcap",
        "rrd": d / "session.rrd",
        "report": d / "report.json",
        "truth": d / "truth.json",
        "monitor_log": d / "monitor.log",
        "source_log": d / "source.log",
        "summary": d / "summary.txt",
    }
    earlier = [p.name for p in paths.values() if p.exists() or p.is_symlink()]
    if earlier and not config.overwrite:
        raise ConfigError(
            f"--out {str(d)!r}: {', '.join(earlier)} already exist(s), the "
            "outputs of an earlier run; give --overwrite to replace them"
        )
    for p in paths.values():  # --overwrite: no stale outputs of an earlier run
        if p.is_dir():
            raise ConfigError(f"--out {str(d)!r}: {p.name} is a directory")
        p.unlink(missing_ok=True)

    # 1. prediction
    say(f"flutterwatch demo: predicting the loci of {config.model_path}")
    model, loci, speeds_said = _predict(Path(config.model_path), paths["loci"])
    say(f"flutterwatch demo: {speeds_said}")
    units = model.units
    rho = loci.density * units.density_kg_m3
    flutter = None
    if loci.flutter:
        f0 = min(loci.flutter, key=lambda f: f.speed)
        flutter = (f0.mode, eas_m_s(f0.speed, units.speed_m_s, rho), f0.speed)
        say(
            f"  predicted first flutter: mode {f0.mode} at {f0.speed:.1f} "
            f"{units.as_dict()['speed']} = {flutter[1]:.1f} m/s EAS; wrote {paths['loci']}"
        )

    # 2. inputs of the flight and the monitor
    schedule = demo_schedule()
    plan = [eas_m_s(v, units.speed_m_s, rho) for v in SPEEDS_FT_S]
    paths["schedule"].write_text(json.dumps(schedule, indent=1) + "\n")
    paths["config"].write_text(json.dumps(monitor_config(plan), indent=1) + "\n")
    flight_s = len(SPEEDS_FT_S) * DWELL_S + (len(SPEEDS_FT_S) - 1) * ACCELERATION_S
    say(
        f"flutterwatch demo: {len(SPEEDS_FT_S)} test points "
        f"{', '.join(f'{v:g}' for v in SPEEDS_FT_S)} ft/s, {DWELL_S:g} s each: {flight_s:g} s "
        f"of flight at {config.speedup:g}x real time (~{flight_s / config.speedup:.0f} s)"
    )

    env = _child_env(d)
    children: list[Child] = []
    complete = False
    try:
        # 3. the monitor, listening (a few tries on an automatically chosen port)
        monitor: Child | None = None
        for attempt in range(3):
            port = config.port if config.port is not None else free_port()
            endpoint = f"tcp/127.0.0.1:{port}"
            monitor = Child(
                "monitor",
                config.python,
                [
                    "monitor",
                    "--loci",
                    str(paths["loci"]),
                    "--aircraft",
                    AIRCRAFT,
                    "--listen",
                    endpoint,
                    "--config",
                    str(paths["config"]),
                    "--log-time",
                    "data",
                    "--mcap",
                    str(paths["mcap"]),
                    "--rrd",
                    str(paths["rrd"]),
                    "--report",
                    str(paths["report"]),
                    "--on-full",
                    "block",
                ],
                paths["monitor_log"],
                say,
                _keep_monitor,
                env,
            )
            children.append(monitor)
            say(f"flutterwatch demo: monitor started (pid {monitor.pid}) to listen on {endpoint}")
            if monitor.wait_line(MONITOR_READY, READY_TIMEOUT_S, stop):
                break
            if stop.is_set():
                return _interrupted(children, paths, flutter, t_start, say)
            if monitor.proc.poll() is None:
                raise DemoError(
                    f"the monitor did not start listening within "
                    f"{READY_TIMEOUT_S:g} s; see {paths['monitor_log']}"
                )
            monitor.stop()
            if config.port is not None or attempt == 2:
                raise DemoError(
                    f"the monitor exited with code {monitor.proc.returncode} before "
                    f"listening: {monitor.last_error()} (log: "
                    f"{paths['monitor_log']})"
                )
        assert monitor is not None

        # 4. the simulated flight test, connecting to the monitor
        source = Child(
            "source",
            config.python,
            [
                "simulate",
                str(config.model_path),
                "--schedule",
                str(paths["schedule"]),
                "--rate",
                f"{SAMPLE_RATE_HZ:g}",
                "--noise",
                f"{NOISE_PERCENT:g}",
                "--seed",
                str(config.seed),
                "--speedup",
                f"{config.speedup:g}",
                "--connect",
                endpoint,
                "--aircraft",
                AIRCRAFT,
                "--wait",
                "30",
                "--start-ns",
                str(_start_ns()),
                "--truth",
                str(paths["truth"]),
            ],
            paths["source_log"],
            say,
            _keep_source,
            env,
        )
        children.append(source)
        say(f"flutterwatch demo: simulated flight test started (pid {source.pid})")

        # 5. wait for the source to end; the monitor stops at the end of its stream
        source_deadline = time.monotonic() + 3 * flight_s / config.speedup + 120.0
        mon_done: float | None = None
        while True:
            if stop.wait(0.2):
                return _interrupted(children, paths, flutter, t_start, say)
            rc_src = source.proc.poll()
            rc_mon = monitor.proc.poll()
            if rc_src is not None and rc_src != 0:
                raise DemoError(
                    f"the simulated flight test exited with code {rc_src}: "
                    f"{source.last_error()} (log: {paths['source_log']})"
                )
            if rc_src == 0:
                break
            if rc_mon == 0 and mon_done is None:
                mon_done = time.monotonic()  # the end of the stream: the source is closing
            if rc_mon is not None and (
                rc_mon != 0 or time.monotonic() - (mon_done or 0.0) > GRACE_S
            ):
                raise DemoError(
                    f"the monitor exited with code {rc_mon} before the flight "
                    f"ended: {monitor.last_error()} (log: {paths['monitor_log']})"
                )
            if time.monotonic() > source_deadline:
                raise DemoError(
                    f"the simulated flight test did not finish in time; see {paths['source_log']}"
                )
        sent = _blocks_sent(source)
        # the monitor stops by itself at the end of the stream (by sequence number)
        deadline = time.monotonic() + EXIT_TIMEOUT_S
        while monitor.proc.poll() is None and time.monotonic() < deadline:
            if stop.wait(0.1):
                return _interrupted(children, paths, flutter, t_start, say)
        rc_mon = monitor.stop(EXIT_TIMEOUT_S)  # joins its output; SIGTERM if still running
        if rc_mon != 0:
            raise DemoError(
                f"the monitor exited with code {rc_mon} at the end of the flight: "
                f"{monitor.last_error()} (log: {paths['monitor_log']})"
            )
        processed = _blocks_processed(paths["report"])
        if processed != sent:
            say(
                f"flutterwatch demo: warning: the monitor processed {processed} of the {sent} "
                "accelerometer blocks sent"
            )
        complete = True
    finally:
        for c in reversed(children):  # the source first, then the monitor
            c.stop()

    # 6. the report and the final table
    from flutterwatch.service.sinks.report import read_report

    for key in ("report", "mcap", "rrd"):
        if not paths[key].is_file():
            raise DemoError(
                f"the monitor exited without writing {paths[key]}; see {paths['monitor_log']}"
            )
    report = read_report(paths["report"])
    table = final_table(report, flutter)
    paths["summary"].write_text(table + "\n")
    wall = time.monotonic() - t_start
    say("")
    say(table)
    say("")
    say(
        f"flutterwatch demo: done in {wall:.0f} s; outputs in {d}: loci.json, session.mcap, "
        "session.rrd, report.json (logs: monitor.log, source.log)"
    )
    say(f"  view: rerun {paths['rrd']}")
    return DemoResult(
        complete, paths, None if flutter is None else flutter[1], _first_trend(report), table, wall
    )


def _blocks_sent(source: Child) -> int:
    """The accelerometer blocks the source says it sent (its last line), else -1."""
    source.stop()  # already exited: joins its output reader
    for line in reversed(source.lines):
        m = re.search(r": done: (\d+) accel blocks", line)
        if m:
            return int(m.group(1))
    return -1


def _blocks_processed(report_path: Path) -> int:
    """The accelerometer blocks the monitor processed (its report), else -1."""
    try:
        return int(json.loads(report_path.read_text())["ingest"]["accel_blocks"])
    except (OSError, ValueError, KeyError, TypeError):
        return -1


def _start_ns() -> int:
    """The flight's first sample time [ns]: now, rounded down to a whole sliding-window hop.

    The monitor cuts its sliding windows at multiples of the hop in absolute data time; starting
    the flight on such a multiple puts them at the same place in every run, so a run is
    reproducible from its seed (same estimates and alarms), not only its test points.
    """
    hop_ns = int(WINDOW_HOP_S * 1e9)
    return time.time_ns() // hop_ns * hop_ns


def _first_trend(report: dict[str, Any]) -> float | None:
    trend = [a["airspeed_eas_m_s"] for a in report.get("alarms", []) if a["kind"] == "trend"]
    return trend[0] if trend else None


def _interrupted(
    children: list[Child],
    paths: dict[str, Path],
    flutter: tuple[int, float, float] | None,
    t_start: float,
    say: Callable[[str], None],
) -> DemoResult:
    say("flutterwatch demo: interrupted; stopping the simulated flight test and the monitor")
    for c in reversed(children):
        c.stop()
    table = ""
    if paths["report"].is_file():
        from flutterwatch.service.sinks.report import read_report

        report = read_report(paths["report"])
        table = final_table(report, flutter)
        say(table)
        first = _first_trend(report)
    else:
        first = None
    say(f"flutterwatch demo: partial outputs in {paths['loci'].parent}")
    return DemoResult(
        False,
        paths,
        None if flutter is None else flutter[1],
        first,
        table,
        time.monotonic() - t_start,
    )
