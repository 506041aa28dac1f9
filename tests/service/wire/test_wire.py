"""Round trips and validation of every wire value."""

import json
import math

import numpy as np
import pytest

from flutterwatch.service import errors, wire
from flutterwatch.service.wire import (
    AccelBlock,
    AlarmMsg,
    EstimateMsg,
    FlightState,
    ModeMsg,
    StatusMsg,
)


def accel(n=64, c=10, seed=0, **kw):
    rng = np.random.default_rng(seed)
    args = {
        "run_id": "run-a",
        "seq": 7,
        "t0_ns": 1_700_000_000_000_000_000,
        "fs_hz": 512.0,
        "channels": tuple(f"ch{i}" for i in range(c)),
        "units": ("m/s^2",) * c,
        "samples": rng.standard_normal((n, c)).astype(np.float32),
    }
    args.update(kw)
    return AccelBlock(**args)


def flight(**kw):
    rho = 0.9
    args = {
        "run_id": "run-a",
        "seq": 3,
        "time_ns": 123,
        "airspeed_true_m_s": 150.0,
        "airspeed_eas_m_s": 150.0 * math.sqrt(rho / 1.225),
        "density_kg_m3": rho,
        "mach": 0.45,
        "altitude_m": 3000.0,
        "test_point_id": "TP-03",
    }
    args.update(kw)
    return FlightState(**args)


def estimate(**kw):
    args = {
        "run_id": "mon",
        "seq": 0,
        "time_ns": 5_000_000_000,
        "test_point_id": "TP-03",
        "airspeed_eas_m_s": 128.5,
        "window": "test_point",
        "window_start_ns": 1_000_000_000,
        "window_end_ns": 4_000_000_000,
        "modes": (
            ModeMsg(2.31, 0.01, 0.031, 0.004, 1, 0.97),
            ModeMsg(7.5, 0.05, -0.002, 0.003, None, None, ("few_orders",)),
            ModeMsg(9.0, 0.05, 0.02, 0.003, 2, 0.0),
        ),
        "quality": ("short",),
    }
    args.update(kw)
    return EstimateMsg(**args)


def alarm(**kw):
    args = {
        "run_id": "mon",
        "seq": 1,
        "time_ns": 6,
        "level": "caution",
        "kind": "trend",
        "mode": 2,
        "airspeed_eas_m_s": 140.0,
        "message": "zeta of mode 2 extrapolates to 0 at 161 m/s EAS",
        "evidence_json": json.dumps({"v_zero_m_s": 161.2, "points": [1, 2]}),
        "quality": ("low_snr",),
    }
    args.update(kw)
    return AlarmMsg(**args)


VALUES = {
    "accel": (accel(), wire.decode_accel),
    "flight": (flight(), wire.decode_flight),
    "estimate": (estimate(), wire.decode_estimate),
    "alarm": (alarm(), wire.decode_alarm),
    "status": (StatusMsg("mon", 2, 9, '{"ok": true, "blocks": 12}'), wire.decode_status),
}


@pytest.mark.parametrize("name", VALUES)
def test_round_trip_is_exact(name):
    value, decoder = VALUES[name]
    back = decoder(wire.encode(value))
    assert back == value
    assert wire.decode(wire.schema_name(value), wire.encode(value)) == value


def test_accel_samples_are_bit_identical_and_read_only():
    # float32 survives the wire bit for bit, including denormals, -0.0 and extremes
    special = np.array(
        [[-0.0, 1e-45], [np.finfo(np.float32).max, np.finfo(np.float32).tiny]], np.float32
    )
    b = accel(n=2, c=2, samples=special)
    back = wire.decode_accel(wire.encode(b))
    assert back.samples.dtype == np.float32 and back.samples.shape == (2, 2)
    assert back.samples.tobytes() == special.tobytes()
    assert not back.samples.flags.writeable
    with pytest.raises(ValueError):
        back.samples[0, 0] = 1.0


def test_accel_constructor_copies_and_converts():
    src = np.ones((4, 1))  # float64, writeable
    b = accel(n=4, c=1, samples=src)
    src[0, 0] = 5.0  # the block holds its own float32 copy
    assert b.samples.dtype == np.float32 and b.samples[0, 0] == 1.0


def test_accel_times():
    b = accel(n=4, c=1, t0_ns=1000, fs_hz=3.0)
    # 1e9/3 ns per sample, rounded to the nearest ns
    assert b.times_ns().tolist() == [1000, 333_334_333, 666_667_667, 1_000_001_000]
    assert b.end_ns == 1000 + 1_333_333_333
    assert (b.n_samples, b.n_channels) == (4, 1)


def test_estimate_mode_optionals_survive():
    back = wire.decode_estimate(wire.encode(estimate()))
    assert back.modes[1].predicted_mode is None and back.modes[1].mac is None
    assert back.modes[2].mac == 0.0  # a zero MAC is not confused with "none"
    assert back.modes[1].damping_ratio == -0.002


def test_mode_from_modal_estimate():
    from flutterwatch.identify.estimate import ModalEstimate

    est = ModalEstimate(2.0, 0.1, 0.02, 0.001, np.ones(3), ("a", "b", "c"), 4, 0.9, ("q",))
    assert ModeMsg.from_estimate(est) == ModeMsg(2.0, 0.1, 0.02, 0.001, 4, 0.9, ("q",), "ssi-cov")


def test_alarm_evidence():
    assert alarm().evidence() == {"v_zero_m_s": 161.2, "points": [1, 2]}


# --- validation: each bad case gives its specific error --------------------------------------

BAD_VALUES = [
    (lambda: accel(samples=np.zeros((0, 10), np.float32)), errors.WireEmptyError, "at least one"),
    (lambda: accel(c=0), errors.WireEmptyError, "channel"),
    (lambda: accel(units=("m/s^2",) * 9), errors.WireChannelError, "10 channels but 9 units"),
    (lambda: accel(channels=("a",) * 10), errors.WireChannelError, "repeated: ['a']"),
    (lambda: accel(samples=np.zeros((64, 9), np.float32)), errors.WireChannelError, "9 columns"),
    (lambda: accel(samples=np.zeros(64, np.float32)), errors.WireSizeError, "shape"),
    (
        lambda: accel(samples=np.full((64, 10), np.nan, np.float32)),
        errors.WireValueError,
        "samples[0, 0] = nan",
    ),
    (
        lambda: accel(samples=np.full((64, 10), 1e39)),
        errors.WireValueError,
        "finite (as float32)",
    ),
    (lambda: accel(fs_hz=0.0), errors.WireValueError, "fs_hz = 0.0"),
    (lambda: accel(fs_hz=math.inf), errors.WireValueError, "fs_hz = inf must be finite"),
    (lambda: accel(fs_hz=0.001), errors.WireValueError, "fs_hz = 0.001"),  # 1 Hz .. 1 MHz
    (lambda: flight(time_ns=-5), errors.WireTimeError, "time_ns"),
    (lambda: accel(seq=-1), errors.WireValueError, "seq = -1"),
    (lambda: accel(seq=1.5), errors.WireValueError, "seq must be an integer"),
    (lambda: accel(run_id=""), errors.WireValueError, "run_id must not be empty"),
    (lambda: accel(run_id="a\nb"), errors.WireValueError, "non-printable"),
    (lambda: accel(t0_ns=2**63 - 10), errors.WireTimeError, "t0_ns"),
    # plausible clocks only (issue 13: -5 ns and 9e18 ns were accepted): ns since the epoch
    (lambda: accel(t0_ns=-5), errors.WireTimeError, "t0_ns"),
    (lambda: accel(t0_ns=9 * 10**18), errors.WireTimeError, "t0_ns"),
    (lambda: accel(t0_ns=2**63), errors.WireTimeError, "t0_ns"),
    (lambda: flight(density_kg_m3=0.0), errors.WireValueError, "density_kg_m3 = 0.0"),
    (lambda: flight(mach=math.nan), errors.WireValueError, "mach = nan"),
    (lambda: flight(airspeed_true_m_s=-1.0), errors.WireValueError, "airspeed_true_m_s"),
    # knots sent as m/s in one of the two speeds
    (lambda: flight(airspeed_eas_m_s=250.0), errors.WireValueError, "disagrees"),
    (lambda: estimate(window_end_ns=1_000_000_000), errors.WireTimeError, "must be before"),
    (lambda: estimate(window="bogus"), errors.WireValueError, "window = 'bogus'"),
    (lambda: estimate(modes=("x",)), errors.WireValueError, "ModeMsg"),
    (lambda: ModeMsg(0.0, 0.1, 0.02, 0.01), errors.WireValueError, "frequency_hz = 0.0"),
    (lambda: ModeMsg(1.0, -0.1, 0.02, 0.01), errors.WireValueError, "frequency_hz_std"),
    (lambda: ModeMsg(1.0, 0.1, 1.5, 0.01), errors.WireValueError, "damping_ratio = 1.5"),
    (lambda: ModeMsg(1.0, 0.1, 0.02, math.inf), errors.WireValueError, "damping_ratio_std"),
    (lambda: ModeMsg(1.0, 0.1, 0.02, 0.01, 0), errors.WireValueError, "predicted_mode = 0"),
    (lambda: ModeMsg(1.0, 0.1, 0.02, 0.01, 1, 1.2), errors.WireValueError, "mac = 1.2"),
    (lambda: alarm(level="red"), errors.WireValueError, "level = 'red'"),
    (lambda: alarm(evidence_json="[1]"), errors.WireValueError, "JSON object"),
    (lambda: alarm(evidence_json='{"x": NaN}'), errors.WireValueError, "NaN"),
    (lambda: alarm(evidence_json="{"), errors.WireValueError, "not valid JSON"),
    (lambda: alarm(kind=""), errors.WireValueError, "kind must not be empty"),
    (lambda: StatusMsg("r", 0, 0, "3"), errors.WireValueError, "JSON object"),
]


@pytest.mark.parametrize("make, error, text", BAD_VALUES)
def test_bad_values_raise_specific_errors(make, error, text):
    with pytest.raises(error) as info:
        make()
    assert text in str(info.value)
    assert isinstance(info.value, errors.WireError) and isinstance(info.value, ValueError)


def raw(name, **fields):
    """Bytes of a protobuf message set field by field, bypassing the dataclass checks."""
    from flutterwatch.service import schemas

    msg = schemas.message_class(name)(schema_version=1)
    for k, v in fields.items():
        if isinstance(v, list):
            getattr(msg, k).extend(v)
        else:
            setattr(msg, k, v)
    return msg.SerializeToString()


GOOD_ACCEL = {
    "run_id": "r",
    "seq": 0,
    "t0_ns": 0,
    "fs_hz": 100.0,
    "channels": ["a", "b"],
    "units": ["g", "g"],
    "n_samples": 2,
    "samples_f32le": np.zeros(4, "<f4").tobytes(),
}


@pytest.mark.parametrize(
    "change, error, text",
    [
        ({"samples_f32le": b"\0" * 12}, errors.WireSizeError, "12 sample bytes"),
        ({"n_samples": 3}, errors.WireSizeError, "= 24"),
        ({"n_samples": 0, "samples_f32le": b""}, errors.WireEmptyError, "n_samples = 0"),
        ({"channels": [], "units": []}, errors.WireEmptyError, "no channels"),
        ({"units": ["g"]}, errors.WireChannelError, "2 channels but 1 units"),
        ({"schema_version": 2}, errors.WireVersionError, "schema_version 2"),
        ({"schema_version": 0}, errors.WireVersionError, "absent"),
        (
            {"samples_f32le": np.array([0, np.inf, 0, 0], "<f4").tobytes()},
            errors.WireValueError,
            "samples[0, 1] = inf",
        ),
        ({"n_samples": 2**21, "samples_f32le": b""}, errors.WireSizeError, "exceeds the limits"),
    ],
)
def test_bad_accel_bytes(change, error, text):
    assert wire.decode_accel(raw("AccelBlock", **GOOD_ACCEL)).n_samples == 2  # the base is good
    with pytest.raises(error) as info:
        wire.decode_accel(raw("AccelBlock", **{**GOOD_ACCEL, **change}))
    assert text in str(info.value)


def test_bad_enum_and_wrong_schema_bytes():
    with pytest.raises(errors.WireValueError, match="window kind 7"):
        wire.decode_estimate(raw("Estimate", run_id="r", window=7, window_end_ns=1))
    with pytest.raises(errors.WireValueError, match="alarm level 0"):
        wire.decode_alarm(raw("Alarm", run_id="r", kind="k"))
    with pytest.raises(errors.WireVersionError, match="unknown schema 'x.Y'"):
        wire.decode("x.Y", b"")
    with pytest.raises(errors.WireDecodeError, match="must be bytes"):
        wire.decode_accel("text")  # type: ignore[arg-type]
    with pytest.raises(errors.WireValueError, match="not a wire value"):
        wire.encode(object())  # type: ignore[arg-type]


def test_error_kinds_are_distinct():
    kinds = [
        c.kind
        for c in (
            errors.WireDecodeError,
            errors.WireVersionError,
            errors.WireSizeError,
            errors.WireValueError,
            errors.WireTimeError,
            errors.WireChannelError,
            errors.WireEmptyError,
        )
    ]
    assert len(set(kinds)) == len(kinds)


# --- key expressions -------------------------------------------------------------------------


def test_keys():
    k = wire.Keys("lab/fw", "bah-wing")
    assert [k.accel, k.flight, k.estimate, k.alarm, k.status] == [
        f"lab/fw/bah-wing/{s}" for s in wire.STREAMS
    ]
    assert k.all == "lab/fw/bah-wing/*"
    assert k.stream_of("lab/fw/bah-wing/flight") == "flight"
    assert k.stream_of("lab/fw/other/flight") is None


@pytest.mark.parametrize(
    "prefix, aircraft", [("", "a"), ("fw/", "a"), ("fw/*", "a"), ("fw", "a/b"), ("fw", "$x")]
)
def test_bad_keys(prefix, aircraft):
    with pytest.raises(errors.ConfigError, match="letters, digits"):
        wire.Keys(prefix, aircraft)
