"""The in-process simulator source: a simulated flight test as a stream of wire values.

:class:`SimulatedFlight` flies a model through a test-point schedule with
:func:`flutterwatch.simulator.simulate.simulate_schedule` and turns every simulated block into wire values in
SI units (``docs/source.md``):

* one :class:`~flutterwatch.service.wire.FlightState` at the first sample of every block, and one more at
  every sample inside a block where the flight condition or the test point changes (so a test
  point starts and ends at the right sample, not at a block boundary); ``test_point_id`` is the
  point's name while steady and ``""`` during the accelerations between points;
* one :class:`~flutterwatch.service.wire.AccelBlock` per block (float32, ``seq`` consecutive from 0);
* after the last block, :meth:`SimulatedFlight.end_of_stream`: a
  :class:`~flutterwatch.service.wire.StatusMsg` ``{"event": "end_of_stream", "end_of_stream": true,
  "streams": {...}, ...}`` naming the last sequence number of each stream
  (:mod:`flutterwatch.service.steps.end_of_stream`).

Each value comes as an :class:`Outgoing` with its *due time*: the instant on the sample clock
when the value exists, i.e. when the block's last sample has been acquired
(``(start_index + n_samples) / fs``). A paced publisher sleeps until ``start + due / speedup``
(``flutterwatch/commands/simulate.py``); nothing here reads a clock or does I/O.

Units: the model's declared units (``flutterwatch.predictor.units``) are converted once, here: samples by
the SI factor of their quantity (BAH wing, ft: x 0.3048 for ft/s^2, ft/s and ft), airspeed by
length/time, density by mass/length^3. Mach number and altitude come from the 1976 US / ISO
2533 standard atmosphere [1]: the altitude whose standard density is the simulated density, and
the speed of sound at that altitude (sea level: 340.294 m/s).

:class:`SimulatorSource` gives the same stream as :class:`~flutterwatch.service.sources.zenoh_source.Received`
values, so the pipeline can run on the simulator in process, like on zenoh or on an MCAP file.

References
----------
[1] ISO 2533:1975, *Standard Atmosphere* (identical to the U.S. Standard Atmosphere 1976 below
    32 km): troposphere ``T = T0 - L h``, ``rho = rho0 (T / T0)^(g / (R L) - 1)``; isothermal
    layer 11-20 km ``rho = rho11 exp(-g (h - 11000) / (R T11))``; ``a = sqrt(gamma R T)``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flutterwatch.predictor import atmosphere
from flutterwatch.predictor.model import Model
from flutterwatch.service import wire
from flutterwatch.service.errors import ComputationError, ConfigError
from flutterwatch.service.sources.sequence import SequenceTracker
from flutterwatch.service.steps.end_of_stream import StreamEnd, end_of_stream_payload
from flutterwatch.service.stream import Received
from flutterwatch.simulator.schedule import Schedule, schedule_to_dict
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import (
    Channel,
    SimBlock,
    model_system_factory,
    schedule_truth,
    simulate_schedule,
    truth_to_dict,
)

# --------------------------------------------------------------------------- units
_SI_UNIT = {"acceleration": "m/s^2", "velocity": "m/s", "deflection": "m"}


@dataclass(frozen=True, slots=True)
class SiUnits:
    """SI factors of a model's units (model value x factor = SI value).

    Attributes
    ----------
    length_m : one model length [m] (BAH wing: ft, 0.3048)
    speed_m_s : one model speed [m/s]
    density_kg_m3 : one model density [kg/m^3] (slug/ft^3: 515.379)
    """

    length_m: float
    speed_m_s: float
    density_kg_m3: float

    @classmethod
    def of(cls, model: Model) -> SiUnits:
        u = model.units
        if u.time_s != 1.0:
            raise ConfigError(f"the simulator runs in seconds; the model's time unit is {u.time!r}")
        return cls(u.length_m, u.speed_m_s, u.density_kg_m3)

    def channel_factor(self, channel: Channel) -> float:
        """SI factor of a channel (acceleration, velocity, deflection: all length-based, time s)."""
        return self.length_m

    @staticmethod
    def channel_unit(channel: Channel) -> str:
        return _SI_UNIT[channel.quantity]


def exciter_inputs(b: SimBlock, force_unit: str) -> dict[str, Any]:
    """The exciter forces of a simulated block as AccelBlock input fields, in N (issue 19)."""
    if not b.input_channels or b.inputs is None:
        return {}
    from flutterwatch.predictor.units import FORCE_N

    forces = (b.inputs.astype(np.float64) * FORCE_N[force_unit]).astype(np.float32)
    points = tuple(c.rsplit(".", 1)[0] for c in b.input_channels)
    n = len(points)
    return {
        "input_channels": b.input_channels,
        "input_units": ("N",) * n,
        "input_points": points,
        "input_kinds": ("force",) * n,
        "inputs": forces,
    }


# --------------------------------------------------------------------------- the stream


@dataclass(frozen=True, slots=True)
class Outgoing:
    """A wire value to send, with when it is due.

    Attributes
    ----------
    stream : ``"accel"``, ``"flight"`` or ``"status"``
    value : the wire value
    due_ns : when it exists on the sample clock, from the first sample [ns]: the end of its block
    point : test-point index of the block's first sample (in an acceleration: the next point)
    steady : whether the block's first sample is at a test point (not accelerating)
    """

    stream: wire.Stream
    value: wire.WireValue
    due_ns: int
    point: int
    steady: bool


@dataclass(frozen=True, slots=True)
class FlightPlan:
    """What to fly and how to sample it (validated).

    Attributes
    ----------
    model : the predicted model (the simulated aircraft is it after ``schedule.truth``)
    schedule : test points, turbulence, truth deviation
    channels : output channels (control point and quantity)
    sensors : sample rate, oversampling, anti-alias filter, noise
    seed : seeds turbulence and sensor noise; same seed, same samples
    block_size : samples per accel block
    stationary_start : with turbulence, start from the stationary state distribution of the
        first test point (no start-up transient); False: start at rest
    """

    model: Model
    schedule: Schedule
    channels: tuple[Channel, ...]
    sensors: SensorConfig = field(default_factory=SensorConfig)
    seed: int = 0
    block_size: int = 64
    stationary_start: bool = True

    def __post_init__(self) -> None:
        chans = tuple(self.channels)
        if not chans:
            raise ConfigError("at least one sensor is needed")
        known = set(self.model.labels)
        bad = [c.label for c in chans if c.label not in known]
        if bad:
            raise ConfigError(
                f"sensor(s) {', '.join(bad)} not in the model; its control points are "
                f"{', '.join(self.model.labels)}"
            )
        names = [c.name for c in chans]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"sensor channels repeated: {', '.join(dup)}")
        for p in self.schedule.points:
            for e in p.exciters:
                bad = [a for a in e.at if a not in known]
                if bad:
                    raise ConfigError(
                        f"schedule: exciter at {', '.join(bad)} of test point "
                        f"{p.name or '?'} is not a control point of the model"
                    )
        bs = self.block_size
        if isinstance(bs, bool) or not isinstance(bs, int) or not 1 <= bs <= wire.MAX_BLOCK_SAMPLES:
            raise ConfigError(
                f"block size {bs!r} must be an integer in 1..{wire.MAX_BLOCK_SAMPLES} samples"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed {self.seed!r} must be an integer >= 0")
        object.__setattr__(self, "channels", chans)
        SiUnits.of(self.model)

    @property
    def duration_s(self) -> float:
        return self.schedule.duration_s

    def truth_document(self) -> dict[str, Any]:
        """Ground truth at every test point (``schedule_truth`` -> ``truth_to_dict``), with the
        schedule flown (``schedule_to_dict``), in model units as declared in ``units``."""
        system_at = model_system_factory(self.model, self.schedule.truth)
        return {
            "model": self.model.name,
            "units": self.model.units.as_dict(),
            "seed": self.seed,
            "schedule": schedule_to_dict(self.schedule),
            "truth": truth_to_dict(schedule_truth(system_at, self.schedule)),
        }


class SimulatedFlight:
    """Iterate the :class:`Outgoing` values of one simulated run (see the module docstring).

    Parameters
    ----------
    plan : what to fly
    run_id : the run identifier put in every value (a fresh :func:`wire.new_run_id` per start)
    t0_ns : time of the first sample [ns since the Unix epoch]; sample ``j`` is at
        ``t0_ns + j / fs`` (an attribute: may be set after :meth:`prime`, before iterating)

    One run per instance: a second iteration continues where the first stopped.

    After iteration, ``counts`` holds the values produced per stream and ``samples`` the sample
    rows; :meth:`end_of_stream` gives the final status value.
    """

    def __init__(self, plan: FlightPlan, run_id: str, t0_ns: int) -> None:
        self.plan = plan
        if not isinstance(run_id, str) or not run_id:
            raise ConfigError(f"run_id must be a non-empty string, got {run_id!r}")
        self.run_id = run_id
        self.t0_ns = int(t0_ns)
        self.si = SiUnits.of(plan.model)
        self.names = plan.schedule.point_names()
        self.units = tuple(self.si.channel_unit(c) for c in plan.channels)
        self.factors = np.array([self.si.channel_factor(c) for c in plan.channels])
        self.counts = {"accel": 0, "flight": 0, "status": 0}
        self.samples = 0
        self.fs_hz = float(plan.sensors.fs_hz)
        self._blocks: Iterator[SimBlock] | None = None
        self._first: SimBlock | None = None

    def _time_ns(self, index: int) -> int:
        return self.t0_ns + round(index * 1e9 / self.fs_hz)

    def flight_state(
        self, time_ns: int, airspeed: float, density: float, point: int, steady: bool
    ) -> wire.FlightState:
        """Air data in SI from model-unit airspeed and density (see the module docstring)."""
        tas = airspeed * self.si.speed_m_s
        rho = density * self.si.density_kg_m3
        altitude = float(atmosphere.altitude_from_density(rho))
        eas = float(atmosphere.eas_from_tas(tas, rho, atmosphere.RHO0_KG_M3))
        mach = tas / float(atmosphere.speed_of_sound_m_s(altitude))
        seq = self.counts["flight"]
        self.counts["flight"] += 1
        return wire.FlightState(
            self.run_id,
            seq,
            time_ns,
            tas,
            eas,
            rho,
            mach,
            altitude,
            self.names[point] if steady else "",
        )

    def _values(self, b: SimBlock) -> Iterator[Outgoing]:
        n = b.n_samples
        due = round((b.start_index + n) * 1e9 / self.fs_hz)
        point0, steady0 = int(b.test_point[0]), bool(b.steady[0])
        # flight condition changes within the block: sample offsets where anything differs
        change = (
            np.flatnonzero(
                (b.airspeed[1:] != b.airspeed[:-1])
                | (b.density[1:] != b.density[:-1])
                | (b.test_point[1:] != b.test_point[:-1])
                | (b.steady[1:] != b.steady[:-1])
            )
            + 1
        )
        for i in (0, *change.tolist()):
            fs = self.flight_state(
                self._time_ns(b.start_index + i),
                float(b.airspeed[i]),
                float(b.density[i]),
                int(b.test_point[i]),
                bool(b.steady[i]),
            )
            yield Outgoing("flight", fs, due, point0, steady0)
        with np.errstate(over="ignore", invalid="ignore"):
            samples = (b.samples.astype(np.float64) * self.factors).astype(np.float32)
        if not np.isfinite(samples).all():
            row = int(np.flatnonzero(~np.isfinite(samples).all(axis=1))[0])
            raise ComputationError(
                f"the simulated response overflowed at t = {(b.start_index + row) / self.fs_hz:.3f} "
                f"s (test point {self.names[int(b.test_point[row])]}, airspeed "
                f"{float(b.airspeed[row]):g}): the aircraft is unstable there"
            )
        block = wire.AccelBlock(
            self.run_id,
            self.counts["accel"],
            self._time_ns(b.start_index),
            self.fs_hz,
            b.channels,
            self.units,
            samples,
            **exciter_inputs(b, self.plan.model.units.force),
        )
        self.counts["accel"] += 1
        self.samples += n
        yield Outgoing("accel", block, due, point0, steady0)

    def prime(self) -> None:
        """Do the start-up work now (state spaces, discretisation, the first chunk), so that a
        paced publisher can start its clock afterwards; ``t0_ns`` may still be set after this."""
        if self._blocks is None:
            p = self.plan
            system_at = model_system_factory(p.model, p.schedule.truth)
            self._blocks = simulate_schedule(
                system_at,
                p.schedule,
                p.channels,
                p.sensors,
                seed=p.seed,
                block_size=p.block_size,
                stationary_start=p.stationary_start,
            )
            self._first = next(self._blocks)

    def __iter__(self) -> Iterator[Outgoing]:
        self.prime()
        first, self._first = self._first, None
        if first is not None:
            yield from self._values(first)
        for b in self._blocks or ():
            yield from self._values(b)

    def end_of_stream(
        self, time_ns: int, *, complete: bool = True, reason: str = "end of schedule"
    ) -> wire.StatusMsg:
        """The final status value: ``{"event": "end_of_stream", "end_of_stream": true, ...}``.

        ``time_ns`` is its time (the end of the last block on the sample clock, or the wall
        time when interrupted); ``complete`` is False when the schedule was cut short.
        """
        ends = {s: StreamEnd(self.run_id, self.counts[s] - 1) for s in ("accel", "flight")}
        payload = end_of_stream_payload(
            ends,
            event="end_of_stream",
            run_id=self.run_id,
            complete=bool(complete),
            reason=reason,
            accel_blocks=self.counts["accel"],
            flight_states=self.counts["flight"],
            samples=self.samples,
            end_ns=self._time_ns(self.samples),
        )
        seq = self.counts["status"]
        self.counts["status"] += 1
        return wire.StatusMsg(self.run_id, seq, int(time_ns), payload)


class SimulatorSource:
    """A simulated run as :class:`Received` values (the in-process source of the pipeline).

    Values come in the order a publisher sends them, each with ``log_time_ns`` its due time on
    the sample clock (``t0_ns + due_ns``), its encoded payload, and the sequence verdict of its
    stream; the last is the end-of-stream status.
    """

    def __init__(
        self,
        plan: FlightPlan,
        *,
        keys: wire.Keys | None = None,
        run_id: str | None = None,
        t0_ns: int = 0,
    ) -> None:
        self.keys = keys if keys is not None else wire.Keys()
        self.flight = SimulatedFlight(plan, run_id or wire.new_run_id(), t0_ns)
        self._trackers = {s: SequenceTracker() for s in ("accel", "flight", "status")}

    def _received(self, stream: wire.Stream, value: wire.WireValue, log_ns: int) -> Received:
        check = self._trackers[stream].check(value.run_id, value.seq)
        return Received(stream, self.keys.key(stream), value, log_ns, wire.encode(value), check)

    def __iter__(self) -> Iterator[Received]:
        t0 = self.flight.t0_ns
        last = t0
        for out in self.flight:
            last = t0 + out.due_ns
            yield self._received(out.stream, out.value, last)
        yield self._received("status", self.flight.end_of_stream(last), last)


def parse_sensors(
    text: str | Sequence[str], model: Model, quantity: str = "acceleration"
) -> tuple[Channel, ...]:
    """Channels from ``"s1_h1,s1_h3.vel,..."`` (or a list of such strings; ``"all"``: every
    control point); a label without suffix gets ``quantity``."""
    from flutterwatch.simulator.simulate import parse_channel

    items = [text] if isinstance(text, str) else list(text)
    parts = [s.strip() for item in items for s in item.split(",") if s.strip()]
    if not parts:
        raise ConfigError("--sensors is empty; give control-point labels such as s5_h3 or 'all'")
    out: list[Channel] = []
    for s in parts:
        if s == "all":
            out += [Channel(lab, quantity) for lab in model.labels]  # type: ignore[arg-type]
            continue
        ch = parse_channel(s)
        out.append(ch if "." in s else Channel(ch.label, quantity))  # type: ignore[arg-type]
    return tuple(out)
