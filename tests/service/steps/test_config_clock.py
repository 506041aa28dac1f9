"""Configuration loading/validation and the clocks."""

from __future__ import annotations

import json
import time

import pytest

from flutterwatch.service.clock import Clock, VirtualClock, WallClock
from flutterwatch.service.config import (
    StepsConfig,
    TrendConfig,
    config_from_dict,
    config_to_dict,
    load_config,
)
from flutterwatch.service.errors import ConfigError


def test_defaults_and_their_sources():
    c = StepsConfig()
    assert c.alarms.threshold.damping_ratio_min == 0.015  # MIL-A-8870C g = 0.03
    assert c.alarms.trend.margin_fraction == 0.15  # 14 CFR 25.629 1.15 V_D
    assert c.alarms.deviation.k_sigma == 3.0
    assert c.segment.tolerance(100.0) == 3.0 and c.segment.tolerance(200.0) == 4.0


def test_json_and_toml_files_load_and_roundtrip(tmp_path):
    data = {
        "segment": {"min_dwell_s": 15},
        "alarms": {
            "threshold": {"damping_ratio_min": 0.02},
            "flutter_margin": {"pair": [2, 3]},
            "clear_after": 2,
        },
    }
    pj = tmp_path / "alarms.json"
    pj.write_text(json.dumps(data))
    c = load_config(pj)
    assert c.segment.min_dwell_s == 15.0 and isinstance(c.segment.min_dwell_s, float)
    assert c.alarms.flutter_margin.pair == (2, 3) and c.alarms.clear_after == 2
    assert c.alarms.trend == TrendConfig()  # untouched sections keep their defaults
    pt = tmp_path / "alarms.toml"
    pt.write_text(
        "[alarms.threshold]\ndamping_ratio_min = 0.02\n[segment]\nmin_dwell_s = 15\n"
        "[alarms.flutter_margin]\npair = [2, 3]\n[alarms]\nclear_after = 2\n"
    )
    assert load_config(pt) == c
    assert config_from_dict(json.loads(json.dumps(config_to_dict(c)))) == c


@pytest.mark.parametrize(
    "data, message",
    [
        ({"alarms": {"trend": {"margin": 0.1}}}, "unknown key alarms.trend.margin"),
        ({"alarm": {}}, "unknown key alarm "),
        (
            {"alarms": {"threshold": {"damping_ratio_min": 1.5}}},
            r"alarms.threshold.damping_ratio_min must be in \(0, 1\), got 1.5",
        ),
        ({"alarms": {"deviation": {"k_sigma": -1}}}, "alarms.deviation.k_sigma must be > 0"),
        ({"alarms": {"trend": {"min_points": 2.5}}}, "alarms.trend.min_points must be an integer"),
        ({"alarms": {"trend": {"fit": "cubic"}}}, "alarms.trend.fit must be one of"),
        ({"alarms": {"trend": {"enabled": "yes"}}}, "alarms.trend.enabled must be true or false"),
        (
            {"alarms": {"flutter_margin": {"pair": [1]}}},
            r"alarms.flutter_margin.pair must be a list",
        ),
        ({"segment": {"max_gap_s": float("nan")}}, "segment.max_gap_s must be finite"),
        ({"segment": {"tolerance_fraction": 0, "tolerance_m_s": 0}}, "must not both be 0"),
        ({"alarms": {"trend": {"window_points": 2}}}, "alarms.trend.window_points must be 0"),
        ({"alarms": []}, "alarms must be a table"),
    ],
)
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)


def test_unreadable_or_invalid_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read configuration file"):
        load_config(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="is not valid"):
        load_config(bad)


def test_virtual_clock_moves_only_forward():
    c = VirtualClock(100)
    assert isinstance(c, Clock) and isinstance(WallClock(), Clock)
    assert c.advance_to(250) and c.now_ns() == 250
    assert not c.advance_to(200) and c.now_ns() == 250  # an out-of-order timestamp
    c.advance_by(50)
    assert c.now_ns() == 300
    with pytest.raises(ConfigError, match="duration_ns must be >= 0"):
        c.advance_by(-1)
    with pytest.raises(ConfigError, match="start_ns"):
        VirtualClock(-5)


def test_wall_clock_is_the_system_clock():
    before = time.time_ns()
    now = WallClock().now_ns()
    after = time.time_ns()
    assert before <= now <= after  # ordering only: no assertion on elapsed wall time
