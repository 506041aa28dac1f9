"""The simulator source's conversions: standard atmosphere, SI factors, sensor lists, plan checks."""

from __future__ import annotations

import json

import pytest

from flutterwatch.predictor import atmosphere
from flutterwatch.predictor.model import load_model
from flutterwatch.service.errors import ConfigError
from flutterwatch.service.sources.simulator import (
    FlightPlan,
    SimulatedFlight,
    SiUnits,
    parse_sensors,
)
from flutterwatch.simulator.schedule import schedule_from_dict
from flutterwatch.simulator.simulate import Channel
from tests.service.sources.conftest import BAH, FT_M, short_schedule

# ICAO Standard Atmosphere (Doc 7488/3, 1993; = U.S. Standard Atmosphere 1976 below 32 km),
# by geopotential altitude: (H [m], density [kg/m^3], temperature [K], speed of sound [m/s]).
# Densities are given to 5 significant digits: 1 in 73612 is 0.13 m of altitude at 5 km
# (d rho / rho = 4.256 L dH / T) and 0.1 m in the isothermal layer (scale height 6.3 km).
ICAO = [
    (0.0, 1.2250, 288.15, 340.294),
    (5000.0, 0.73612, 255.65, 320.529),
    (11000.0, 0.36392, 216.65, 295.070),
    (20000.0, 0.088035, 216.65, 295.070),
]


@pytest.mark.parametrize("h,rho,t,a", ICAO)
def test_isa_altitude_and_speed_of_sound_match_the_icao_table(h, rho, t, a):
    alt = float(atmosphere.altitude_from_density(rho))  # the one ISA, as the simulator uses it
    temp = float(atmosphere.temperature_k(alt))
    assert alt == pytest.approx(h, abs=1.0)  # 1 m: the 5-digit densities (see above)
    assert temp == pytest.approx(t, abs=0.01)
    assert float(atmosphere.speed_of_sound_m_s(alt)) == pytest.approx(a, abs=0.002)  # last digit


@pytest.mark.parametrize("rho", [0.05, 1.6, float("nan"), -1.0])
def test_isa_outside_its_range_is_a_config_error(rho):
    with pytest.raises(ConfigError, match="outside the standard atmosphere"):
        atmosphere.altitude_from_density(rho)


def test_si_factors_of_the_bah_wing_ft_slug():
    si = SiUnits.of(load_model(BAH))
    assert si.length_m == FT_M and si.speed_m_s == FT_M
    assert si.density_kg_m3 == pytest.approx(14.593902937206364 / FT_M**3, rel=1e-15)
    for q, unit in (("acceleration", "m/s^2"), ("velocity", "m/s"), ("deflection", "m")):
        ch = Channel("s1_h1", q)
        assert si.channel_factor(ch) == FT_M and si.channel_unit(ch) == unit


def test_parse_sensors_suffixes_quantity_and_all():
    model = load_model(BAH)
    got = parse_sensors("s1_h1, s5_h3.vel,s2_h1.disp", model, "acceleration")
    assert [c.name for c in got] == ["s1_h1.acc", "s5_h3.vel", "s2_h1.disp"]
    assert [c.name for c in parse_sensors(["s1_h1", "s1_h3"], model, "velocity")] == [
        "s1_h1.vel",
        "s1_h3.vel",
    ]
    assert len(parse_sensors("all", model)) == len(model.labels) == 10


def test_plan_rejects_unknown_and_repeated_sensors():
    model = load_model(BAH)
    sch = schedule_from_dict(short_schedule())
    with pytest.raises(ConfigError, match="s7_h1 not in the model"):
        FlightPlan(model, sch, (Channel("s7_h1"),))
    with pytest.raises(ConfigError, match="repeated: s1_h1.acc"):
        FlightPlan(model, sch, (Channel("s1_h1"), Channel("s1_h1")))
    with pytest.raises(ConfigError, match="at least one sensor"):
        FlightPlan(model, sch, ())


def test_velocity_channels_are_published_in_m_per_s(tmp_path):
    """Units follow the quantity; the end-of-stream status closes the stream."""
    model = load_model(BAH)
    spec = short_schedule(dwell_s=1.0, acceleration_s=0.0)
    plan = FlightPlan(
        model, schedule_from_dict(spec), parse_sensors("s5_h3.vel,s5_h3", model), block_size=128
    )
    flight = SimulatedFlight(plan, "run-x", 1_000_000_000)
    values = list(flight)
    accel = [o.value for o in values if o.stream == "accel"]
    assert accel[0].units == ("m/s", "m/s^2")
    assert sum(a.n_samples for a in accel) == 1024
    assert [o.due_ns for o in values] == sorted(o.due_ns for o in values)
    eos = flight.end_of_stream(accel[-1].end_ns)
    payload = json.loads(eos.payload_json)
    assert payload["end_of_stream"] is True and payload["end_ns"] == accel[-1].end_ns
