"""Sensor chain: anti-alias response as documented, chunk invariance, noise level, clipping."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.signal

from flutterwatch.predictor.errors import ConfigError
from flutterwatch.simulator.sensors import SensorChain, SensorConfig


def _gain_db(cfg, f_over_fs):
    _, h = scipy.signal.sosfreqz(
        cfg.antialias_sos(), worN=np.asarray(f_over_fs) * cfg.fs_hz, fs=cfg.internal_fs_hz
    )
    return 20 * np.log10(np.abs(h))


def test_default_antialias_filter_meets_documented_response():
    cfg = SensorConfig()
    assert _gain_db(cfg, [0.25])[0] > -0.05
    assert _gain_db(cfg, [0.4])[0] == pytest.approx(-3.01, abs=0.01)  # the -3 dB cut-off
    assert _gain_db(cfg, [0.5])[0] < -11.0
    assert np.all(_gain_db(cfg, np.linspace(0.6, 1.99, 200)) < -21.0)


def test_chain_output_does_not_depend_on_chunking_without_noise():
    cfg = SensorConfig(fs_hz=100.0, oversample=3, clip=2.5)
    x = np.random.default_rng(0).standard_normal((3001, 2))
    whole = SensorChain(cfg, 2, np.random.default_rng(1)).process(x)
    chain = SensorChain(cfg, 2, np.random.default_rng(1))
    cuts = [0, 1, 2, 50, 51, 999, 3001]
    pieces = np.concatenate([chain.process(x[a:b]) for a, b in itertools.pairwise(cuts)])
    assert whole.dtype == np.float32 and whole.shape == (1001, 2)  # ceil(3001 / 3)
    assert np.array_equal(whole, pieces)
    assert np.max(np.abs(whole)) <= 2.5


def test_point_sampling_without_filter_is_decimation():
    cfg = SensorConfig(fs_hz=10.0, oversample=4, antialias_order=0)
    x = np.arange(40.0)[:, None]
    np.testing.assert_array_equal(
        SensorChain(cfg, 1, np.random.default_rng()).process(x)[:, 0], np.arange(0, 40, 4)
    )


def test_noise_is_the_requested_percentage_of_rms():
    cfg = SensorConfig(fs_hz=100.0, oversample=1, antialias_order=0, noise_percent_rms=10.0)
    t = np.arange(200_000) / 100.0
    clean = np.column_stack([np.sin(2 * np.pi * 3 * t), 5 * np.cos(2 * np.pi * 7 * t)])
    out = SensorChain(cfg, 2, np.random.default_rng(2)).process(clean)
    noise_sd = (out - clean).std(axis=0)
    rms = np.sqrt(np.mean(clean**2, axis=0))
    # sample sd of 2e5 Gaussian draws: relative sd 1/sqrt(2 n) = 0.16 %; 5 sigma plus float32
    np.testing.assert_allclose(noise_sd, 0.1 * rms, rtol=0.008)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"fs_hz": 0.0}, "fs_hz"),
        ({"oversample": 0}, "oversample"),
        ({"oversample": 2.5}, "oversample"),
        ({"antialias_order": -1}, "antialias_order"),
        ({"antialias_cutoff": 2.5}, "antialias_cutoff"),
        ({"noise_percent_rms": -1.0}, "noise_percent_rms"),
        ({"clip": 0.0}, "clip"),
    ],
)
def test_sensor_config_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SensorConfig(**kwargs)


def test_chain_rejects_wrong_channel_count():
    with pytest.raises(ConfigError, match=r"expects \(m, 2\)"):
        SensorChain(SensorConfig(), 2, np.random.default_rng()).process(np.zeros((5, 3)))
