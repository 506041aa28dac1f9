"""Fuzz: random bytes and mutated valid messages raise nothing but WireError."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flutterwatch.service import wire
from flutterwatch.service.errors import WireError

from .test_wire import VALUES

DECODERS = [d for _, d in VALUES.values()]
VALID = [wire.encode(v) for v, _ in VALUES.values()]
FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def decode_or_wire_error(decoder, data):
    try:
        value = decoder(data)
    except WireError as exc:
        assert str(exc)  # always a message
        return None
    # whatever decodes is valid, so it re-encodes and decodes to itself
    assert decoder(wire.encode(value)) == value
    return value


@FUZZ
@given(data=st.binary(max_size=600), which=st.integers(0, len(DECODERS) - 1))
def test_random_bytes(data, which):
    decode_or_wire_error(DECODERS[which], data)


@FUZZ
@given(
    which=st.integers(0, len(VALID) - 1),
    edits=st.lists(
        st.tuples(st.integers(0, 10_000), st.integers(0, 255), st.sampled_from("fid")),
        min_size=1,
        max_size=8,
    ),
    cut=st.integers(0, 10_000),
)
def test_mutated_valid_messages(which, edits, cut):
    # flip, insert or delete bytes of a valid message, then maybe truncate it
    buf = bytearray(VALID[which])
    for pos, byte, op in edits:
        i = pos % (len(buf) + 1)
        if op == "f" and i < len(buf):
            buf[i] ^= byte or 1
        elif op == "i":
            buf.insert(i, byte)
        elif op == "d" and i < len(buf):
            del buf[i]
    if cut % 3 == 0:
        del buf[cut % (len(buf) + 1) :]
    decode_or_wire_error(DECODERS[which], bytes(buf))


@FUZZ
@given(
    samples=st.lists(
        st.floats(width=32, allow_nan=True, allow_infinity=True), min_size=1, max_size=40
    ),
    channels=st.integers(1, 4),
)
def test_arbitrary_float32_samples(samples, channels):
    n = max(1, len(samples) // channels)
    arr = np.resize(np.array(samples, np.float32), (n, channels))
    try:
        b = wire.AccelBlock("r", 0, 0, 10.0, tuple("abcd"[:channels]), ("g",) * channels, arr)
    except WireError:
        assert not np.isfinite(arr).all()
        return
    assert wire.decode_accel(wire.encode(b)).samples.tobytes() == arr.tobytes()
