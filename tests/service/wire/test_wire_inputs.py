"""Exciter input channels in accelerometer blocks (issue 19): round trip, validation, and the
decoding of older sessions' blocks (no input fields) exactly as before."""

import numpy as np
import pytest

from flutterwatch.service import errors, schemas, wire
from flutterwatch.service.wire import AccelBlock, ModeMsg


def block(n=32, c=3, r=1, **kw):
    rng = np.random.default_rng(0)
    args = {
        "run_id": "run-a",
        "seq": 1,
        "t0_ns": 1_700_000_000_000_000_000,
        "fs_hz": 512.0,
        "channels": tuple(f"s{i}.acc" for i in range(c)),
        "units": ("m/s^2",) * c,
        "samples": rng.standard_normal((n, c)).astype(np.float32),
    }
    if r:
        args.update(
            input_channels=tuple(f"p{i}.force" for i in range(r)),
            input_units=("N",) * r,
            input_points=tuple(f"p{i}" for i in range(r)),
            input_kinds=("force",) * r,
            inputs=rng.standard_normal((n, r)).astype(np.float32),
        )
    args.update(kw)
    return AccelBlock(**args)


def test_inputs_round_trip_bit_for_bit():
    b = block(r=2)
    back = wire.decode_accel(wire.encode(b))
    assert back == b
    assert back.input_points == ("p0", "p1") and back.input_kinds == ("force", "force")
    assert back.inputs.tobytes() == b.inputs.tobytes()
    assert back.inputs.shape == (32, 2) and not back.inputs.flags.writeable


def test_a_block_without_inputs_encodes_as_an_older_block_and_decodes_as_before():
    # an older session's block: only the fields 1-9 of the first schema
    old = schemas.message_class("AccelBlock")(
        schema_version=1,
        run_id="run-a",
        seq=4,
        t0_ns=10,
        fs_hz=256.0,
        channels=["a", "b"],
        units=["m/s^2", "m/s^2"],
        n_samples=2,
        samples_f32le=np.arange(4, dtype="<f4").tobytes(),
    )
    data = old.SerializeToString(deterministic=True)
    b = wire.decode_accel(data)
    assert b.input_channels == () and b.inputs is None and not b.has_inputs
    assert np.array_equal(b.samples, [[0, 1], [2, 3]])
    assert wire.encode(b) == data  # the same bytes: recorded sessions replay identically


def test_mode_method_round_trips_and_older_modes_read_empty():
    m = ModeMsg(3.1, 0.01, 0.0137, 0.0002, 2, 0.9, (), "io-lscf")
    est = wire.EstimateMsg("r", 0, 5, "TP1", 150.0, "test_point", 0, 5, (m,))
    assert wire.decode_estimate(wire.encode(est)).modes[0].method == "io-lscf"
    assert ModeMsg(3.1, 0.01, 0.0137, 0.0002).method == ""


BAD = [
    (dict(input_units=("N", "N")), errors.WireChannelError, "1 input channels but 2 input_units"),
    (dict(input_points=()), errors.WireChannelError, "input_points"),
    (dict(input_channels=("s0.acc",)), errors.WireChannelError, "differ from the accelerometer"),
    (dict(input_kinds=("torque",)), errors.WireValueError, "input_kinds"),
    (dict(inputs=None), errors.WireEmptyError, "without input samples"),
    (dict(inputs=np.zeros((31, 1), np.float32)), errors.WireSizeError, "31 rows"),
    (dict(inputs=np.full((32, 1), np.nan, np.float32)), errors.WireValueError, "finite"),
]


@pytest.mark.parametrize(("kw", "err", "text"), BAD)
def test_bad_inputs_are_refused_by_name(kw, err, text):
    with pytest.raises(err, match=text):
        block(**kw)


def test_duplicate_input_names_and_orphan_fields_are_refused():
    with pytest.raises(errors.WireChannelError, match="unique"):
        block(r=2, input_channels=("x.force", "x.force"))
    with pytest.raises(errors.WireChannelError, match="without input channels"):
        block(r=0, input_units=("N",))


def test_truncated_input_bytes_are_a_size_error():
    m = schemas.message_class("AccelBlock")()
    m.ParseFromString(wire.encode(block()))
    m.input_samples_f32le = m.input_samples_f32le[:-4]
    with pytest.raises(errors.WireSizeError, match="input sample bytes"):
        wire.decode_accel(m.SerializeToString())
