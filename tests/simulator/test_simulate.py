"""Exact ZOH, free decay, response spectra, schedules and ground truth of the simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from flutterwatch.predictor.errors import ComputationError, ConfigError
from flutterwatch.predictor.model import load_model
from flutterwatch.predictor.poles import modal_parameters
from flutterwatch.predictor.structure import vibration_frequencies
from flutterwatch.simulator.excitation import Exciter, SineDwell
from flutterwatch.simulator.schedule import Schedule, TestPoint, TruthDeviation
from flutterwatch.simulator.sensors import SensorConfig
from flutterwatch.simulator.simulate import (
    Channel,
    _recursion,
    channels,
    deviate_model,
    discretise,
    model_system_factory,
    oscillatory_poles,
    parse_channel,
    propagate,
    schedule_truth,
    simulate_response,
    simulate_schedule,
    zoh,
)
from flutterwatch.simulator.turbulence import Turbulence

from .standin import modal_standin, three_mode
from .test_turbulence import _folded, _welch_check

BAH = str(Path(__file__).resolve().parents[2] / "models" / "bah_wing.json")


@pytest.fixture(scope="module")
def bah():
    return load_model(BAH)


# --------------------------------------------------------------------------- exact ZOH


def test_zoh_step_response_of_sdof_is_exact():
    # unit-mass SDOF, step force F: x = F/w^2 (1 - e^{-s t}(cos wd t + s/wd sin wd t)),
    # x' = F/wd e^{-s t} sin wd t, x'' = F/wd e^{-s t} (wd cos wd t - s sin wd t)
    w, z, force = 2 * np.pi * 3.0, 0.05, 7.0
    sys = modal_standin([w], [z], [[1.0]])
    fs, n = 100.0, 400
    chans = (Channel("p1", "deflection"), Channel("p1", "velocity"), Channel("p1", "acceleration"))
    disc = discretise(sys, 1 / fs, chans)
    y, _ = propagate(disc, np.zeros(2), np.full((n, 1), force), None, n)
    t = np.arange(n) / fs
    s, wd = z * w, w * math.sqrt(1 - z * z)
    e = np.exp(-s * t)
    x = force / w**2 * (1 - e * (np.cos(wd * t) + s / wd * np.sin(wd * t)))
    v = force / wd * e * np.sin(wd * t)
    a = force / wd * e * (wd * np.cos(wd * t) - s * np.sin(wd * t))
    # exact up to rounding: expm is accurate to ~1e-15 relative, 400 steps accumulate < 1e-12
    assert np.max(np.abs(y[:, 0] - x)) < 1e-10 * force / w**2
    assert np.max(np.abs(y[:, 1] - v)) < 1e-10 * force / w
    assert np.max(np.abs(y[:, 2] - a)) < 1e-10 * force


def test_zoh_of_integrator_chain():
    # x'' = u held: phi = [[1, dt], [0, 1]], gamma = [dt^2/2, dt] exactly
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    phi, gam = zoh(a, np.array([[0.0], [1.0]]), 0.1)
    np.testing.assert_allclose(phi, [[1, 0.1], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(gam[:, 0], [0.005, 0.1], atol=1e-15)


@pytest.mark.parametrize(
    "m, lift", [(1, 8), (15, 8), (16, 8), (17, 8), (100, 8), (4096, 45), (5000, 45), (5000, 4999)]
)
def test_lifted_recursion_equals_step_by_step(m, lift):
    rng = np.random.default_rng(m)
    n = 12
    phi = rng.standard_normal((n, n))
    phi *= 0.99 / np.max(np.abs(np.linalg.eigvals(phi)))
    drive = rng.standard_normal((m, n))
    z0 = rng.standard_normal(n)
    ref = np.empty((m, n))
    z = z0
    for k in range(m):
        ref[k] = z
        z = phi @ z + drive[k]
    states, z_end = _recursion(phi, np.linalg.matrix_power(phi, lift), lift, z0, drive)
    # same sums in another order: rounding only (states are O(10))
    np.testing.assert_allclose(states, ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(z_end, z, rtol=0, atol=1e-11)


# --------------------------------------------------------------------------- free decay


def _peaks(y, fs):
    """Positive local maxima with parabolic interpolation: (times [s], values)."""
    i = np.where((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]) & (y[1:-1] > 0))[0] + 1
    a, b, c = y[i - 1], y[i], y[i + 1]
    p = 0.5 * (a - c) / (a - 2 * b + c)
    return (i + p) / fs, b - 0.25 * (a - c) * p


def _log_decrement_damping(sys, pole, point, fs=512.0):
    """Sine dwell at the pole's damped frequency, cut-off, damping from the log decrement.

    As a test engineer would: the free decay is band-passed (zero-phase, 3rd-order Butterworth,
    0.8-1.25 f_d), which leaves the decay rate of a free mode unchanged and suppresses the other
    modes' decays; the filter's own transients (pole real parts ~ -0.7 f_d /s, e^-7 after
    10 cycles) are skipped for 10 cycles after the cut-off and before the end of the record; the
    decay is then followed until it has fallen to e^-1.5.  ``delta`` is the least-squares slope
    of ln(peak) per cycle, ``zeta = delta / sqrt(4 pi^2 + delta^2)``.
    """
    fd = pole.imag / (2 * np.pi)
    zeta_true = float(modal_parameters(pole).damping_ratio)
    settle_s = 10.0 / fd
    dwell = SineDwell(fd, 10.0, 1000.0)
    cycles = math.ceil(1.5 / (2 * np.pi * zeta_true))  # decay to e^-1.5 ~ 0.22
    dur = dwell.cutoff_s + cycles / fd + 2 * settle_s
    r = simulate_response(
        sys, [Channel(point)], fs, int(dur * fs), exciters=[Exciter(dwell, (point,))]
    )
    y = r.y[:, 0]
    sos = scipy.signal.butter(3, [0.8 * fd, 1.25 * fd], btype="band", fs=fs, output="sos")
    y = scipy.signal.sosfiltfilt(sos, y)
    sel = (r.t > dwell.cutoff_s + settle_s) & (r.t < r.t[-1] - settle_s)
    _, vp = _peaks(y[sel], fs)
    delta = -np.polyfit(np.arange(vp.size), np.log(vp), 1)[0]
    return delta / math.sqrt(4 * np.pi**2 + delta**2), zeta_true


def test_free_decay_log_decrement_standin():
    sys = three_mode()
    _, poles = oscillatory_poles(sys.a)
    for pole in poles:
        zeta, zeta_true = _log_decrement_damping(sys, pole, "p1")
        # 1 % relative (the requirement); peak interpolation error at >= 46 samples per cycle is
        # ~1e-5 and the other modes are band-passed out
        assert zeta == pytest.approx(zeta_true, rel=0.01)


@pytest.mark.parametrize("speed", [300.0, 600.0])
def test_free_decay_log_decrement_bah_wing(bah, speed):
    # BAH wing at sea level, tip trailing-edge exciter and accelerometer (s5_h3): the 2nd, 3rd
    # and 4th modes (zeta 0.015-0.040).  (At 900 ft/s the 3rd mode, zeta 0.07, decays beside two
    # lighter modes and a single-point log decrement no longer separates them: a limit of the
    # measurement, not of the simulation.)
    sys = model_system_factory(bah)(speed, None)
    _, poles = oscillatory_poles(sys.a)
    for pole in poles[1:4]:
        zeta, zeta_true = _log_decrement_damping(sys, pole, "s5_h3")
        assert zeta == pytest.approx(zeta_true, rel=0.01)


# --------------------------------------------------------------------------- spectra


def _assert_psd_peaks(sys, chans, poles, fs, seconds, seed, turbulence):
    """Summed auto-PSD of ``chans`` under turbulence has its maximum near every pole.

    Window f_d (1 +- 3 zeta); the maximum must be interior (a peak) and within zeta f_d + df of
    f_d: inside the half-power band, where the PSD is within 3 dB of its peak, so the estimator's
    scatter (Welch, ~70 averages: +-25 %) cannot move it further; df is the bin width.
    """
    r = simulate_response(
        sys, chans, fs, int(seconds * fs), turbulence=turbulence, rng=np.random.default_rng(seed)
    )
    f, p = scipy.signal.welch(r.y, fs=fs, nperseg=4096, axis=0)
    p = p.sum(axis=1)
    mp = modal_parameters(poles)
    for fd, z in zip(mp.frequency_rad_s / (2 * np.pi), mp.damping_ratio):
        w = (f >= fd * (1 - 3 * z)) & (f <= fd * (1 + 3 * z))
        pw, fw = p[w], f[w]
        i = int(np.argmax(pw))
        assert 0 < i < pw.size - 1, f"no PSD peak near {fd:.3f} Hz"
        assert abs(fw[i] - fd) <= z * fd + f[1], (fd, fw[i])


def test_response_psd_peaks_at_eigenfrequencies_standin():
    sys = three_mode()
    _, poles = oscillatory_poles(sys.a)
    _assert_psd_peaks(
        sys, channels(sys.labels), poles, 64.0, 600.0, 1, Turbulence("dryden", 3.0, 300.0)
    )


def test_response_psd_peaks_at_eigenfrequencies_bah_wing(bah):
    # 300 ft/s: modes below 25 Hz with zeta < 5 % (all six of them), all ten accelerometers
    sys = model_system_factory(bah)(300.0, None)
    _, poles = oscillatory_poles(sys.a)
    mp = modal_parameters(poles)
    keep = (mp.frequency_rad_s / (2 * np.pi) < 25) & (mp.damping_ratio < 0.05)
    assert keep.sum() == 6
    _assert_psd_peaks(
        sys, channels(sys.labels), poles[keep], 128.0, 600.0, 2, Turbulence("dryden", 3.0, 1750.0)
    )


def test_gust_inside_augmented_system_has_filter_spectrum():
    # the gust state of the aircraft + filter discretisation is the same process as gust_series
    sys = three_mode(speed=200.0)
    turb = Turbulence("von_karman", 2.0, 100.0)
    fs, nperseg, k_avg = 8.0, 1024, 200
    r = simulate_response(
        sys, [Channel("p1")], fs, nperseg * k_avg, turbulence=turb, rng=np.random.default_rng(5)
    )
    _welch_check(r.gust, fs, nperseg, _folded(turb.filter(200.0).psd, fs), f_max=3.0)


# --------------------------------------------------------------------------- schedules


def _standin_factory(calls=None):
    def system_at(v, rho):
        if calls is not None:
            calls.append(v)
        return three_mode(speed=v)

    return system_at


def _schedule(turbulence=True, acceleration_s=2.0):
    from flutterwatch.simulator.schedule import schedule_from_dict

    return schedule_from_dict(
        {
            "acceleration_s": acceleration_s,
            "transition_steps": 3,
            "turbulence": {"kind": "dryden", "sigma_w": 2.0, "scale_length": 300.0}
            if turbulence
            else None,
            "points": [
                {
                    "airspeed": 100.0,
                    "dwell_s": 3.0,
                    "excitation": {
                        "kind": "burst_random",
                        "at": ["p1", "p2"],
                        "gains": [1, -0.5],
                        "rms": 10.0,
                        "f_low_hz": 1,
                        "f_high_hz": 15,
                        "period_s": 1.0,
                        "on_fraction": 0.5,
                        "seed": 4,
                    },
                },
                {
                    "airspeed": 150.0,
                    "dwell_s": 2.5,
                    "excitation": {
                        "kind": "dwell",
                        "at": "p4",
                        "frequency_hz": 5.0,
                        "dwell_s": 1.0,
                        "amplitude": 5.0,
                    },
                },
            ],
        }
    )


def _collect(blocks):
    blocks = list(blocks)
    cat = {
        k: np.concatenate([getattr(b, k) for b in blocks])
        for k in ("samples", "airspeed", "density", "test_point", "steady")
    }
    return blocks, cat


def test_block_size_does_not_change_samples():
    sch = _schedule()
    sensors = SensorConfig(fs_hz=64.0, oversample=4, noise_percent_rms=5.0)
    chans = channels(["p1", "p3"]) + (Channel("p2", "deflection"),)
    ref_blocks, ref = _collect(
        simulate_schedule(
            _standin_factory(), sch, chans, sensors, seed=9, block_size=10**6, chunk_size=100
        )
    )
    assert len(ref_blocks) == 1
    for bs in (1, 7, 64, 333):
        blocks, cat = _collect(
            simulate_schedule(
                _standin_factory(), sch, chans, sensors, seed=9, block_size=bs, chunk_size=100
            )
        )
        for k in ref:
            assert np.array_equal(cat[k], ref[k]), (bs, k)
        assert all(b.n_samples == bs for b in blocks[:-1])
        assert [b.start_index for b in blocks] == list(range(0, ref["samples"].shape[0], bs))
    # and the noise/turbulence depend on the seed
    _, other = _collect(simulate_schedule(_standin_factory(), sch, chans, sensors, seed=10))
    assert not np.array_equal(other["samples"], ref["samples"])


def test_schedule_timeline_and_flight_state():
    sch = _schedule()
    sensors = SensorConfig(fs_hz=64.0, oversample=2)
    _, cat = _collect(simulate_schedule(_standin_factory(), sch, channels(["p1"]), sensors))
    n = cat["samples"].shape[0]
    assert n == round(sch.duration_s * 64.0)  # 3 + 2 + 2.5 s
    assert cat["samples"].dtype == np.float32
    # dwell 1 at 100, three steps of 2/3 s at the mid-point speeds, dwell 2 at 150; output j is
    # internal sample 2 j (128 Hz), segment boundaries at round(cumulative time * 128)
    bounds = np.round(np.array([0, 3, 3 + 2 / 3, 3 + 4 / 3, 5, 7.5]) * 128)
    speeds = np.array([100.0, 100 + 50 / 6, 125.0, 150 - 50 / 6, 150.0])
    expect_v = speeds[np.searchsorted(bounds, 2 * np.arange(n), side="right") - 1]
    np.testing.assert_allclose(cat["airspeed"], expect_v, rtol=1e-12)
    assert np.array_equal(cat["steady"], np.r_[np.ones(192), np.zeros(128), np.ones(160)] > 0)
    assert np.array_equal(cat["test_point"], np.r_[np.zeros(192), np.ones(288)].astype(int))


def test_simulation_is_lazy_with_bounded_work():
    calls: list[float] = []
    long = Schedule(
        tuple(TestPoint(100.0 + 10 * k, 1000.0) for k in range(5)),
        5.0,
        2,
        Turbulence("dryden", 1.0, 300.0),
    )
    it = simulate_schedule(
        _standin_factory(calls), long, channels(["p1"]), SensorConfig(fs_hz=64.0), block_size=64
    )
    first = next(it)
    assert first.n_samples == 64 and first.start_index == 0
    assert calls == [100.0]  # only the first test point was built to produce the first block


def test_state_is_carried_across_a_speed_change():
    # no acceleration, point sampling: the run equals two chained single-speed responses
    dwell = SineDwell(2.0, 1.0, 3.0)
    sch = Schedule(
        (TestPoint(100.0, 2.0, (Exciter(dwell, ("p2",)),)), TestPoint(160.0, 2.0)),
        acceleration_s=0.0,
    )

    def system_at(v, rho):  # a different system at each speed
        return modal_standin(
            2 * np.pi * np.array([2.0, 5.0]) * (v / 100.0),
            [0.02, 0.03],
            [[1.0, 0.5], [0.7, -0.8]],
            speed=v,
        )

    fs = 50.0
    sensors = SensorConfig(fs_hz=fs, oversample=1, antialias_order=0)
    _, cat = _collect(simulate_schedule(system_at, sch, channels(["p1"]), sensors))
    r1 = simulate_response(
        system_at(100.0, None), channels(["p1"]), fs, 100, exciters=[Exciter(dwell, ("p2",))]
    )
    r2 = simulate_response(system_at(160.0, None), channels(["p1"]), fs, 100, z0=r1.z_end)
    ref = np.concatenate([r1.y[:, 0], r2.y[:, 0]])
    np.testing.assert_allclose(
        cat["samples"][:, 0], ref.astype(np.float32), rtol=2e-7, atol=1e-7 * np.abs(ref).max()
    )  # float32 output rounding


def test_diverging_response_raises():
    unstable = modal_standin([2 * np.pi * 2.0], [-0.5], [[1.0]])
    sch = Schedule((TestPoint(100.0, 200.0, (Exciter(SineDwell(2.0, 1.0, 1.0), ("p1",)),)),))
    with pytest.raises(ComputationError, match="unstable"):
        list(
            simulate_schedule(
                lambda v, rho: unstable,
                sch,
                channels(["p1"]),
                SensorConfig(fs_hz=20.0, oversample=1, antialias_order=0),
            )
        )


def test_stationary_start_needs_a_stable_first_point():
    unstable = modal_standin([2 * np.pi * 2.0], [-0.1], [[1.0]], gust_gain=[[1.0]])
    sch = Schedule((TestPoint(100.0, 1.0),), turbulence=Turbulence("dryden", 1.0, 100.0))
    with pytest.raises(ConfigError, match="stationary_start"):
        next(simulate_schedule(lambda v, rho: unstable, sch, channels(["p1"])))


@pytest.mark.parametrize(
    "call, match",
    [
        (
            lambda: list(simulate_schedule(_standin_factory(), _schedule(), channels(["tip"]))),
            "control point 'tip' is not in the model",
        ),
        (lambda: list(simulate_schedule(_standin_factory(), _schedule(), ())), "at least one"),
        (
            lambda: list(
                simulate_schedule(_standin_factory(), _schedule(), channels(["p1", "p1"]))
            ),
            "duplicate",
        ),
        (
            lambda: list(
                simulate_schedule(_standin_factory(), _schedule(), channels(["p1"]), block_size=0)
            ),
            "block_size",
        ),
        (lambda: Channel("p1", "jerk"), "quantity"),
        (lambda: parse_channel("p1.acceleration"), "suffix"),
    ],
)
def test_simulation_errors(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


def test_parse_channel():
    assert parse_channel("s5_h3") == Channel("s5_h3", "acceleration")
    assert parse_channel("s5_h3.vel") == Channel("s5_h3", "velocity")
    assert parse_channel("s5_h3.disp").name == "s5_h3.disp"


# --------------------------------------------------------------------------- ground truth


def test_truth_poles_of_standin_are_exact():
    sch = _schedule()
    truth = schedule_truth(_standin_factory(), sch)
    w = 2 * np.pi * np.array([2.0, 5.0, 11.0])
    z = np.array([0.01, 0.02, 0.03])
    for t in truth:
        np.testing.assert_allclose(t.modal.natural_frequency_rad_s, w, rtol=1e-12)
        np.testing.assert_allclose(t.modal.damping_ratio, z, rtol=1e-10)
        assert np.all(t.poles.imag > 0) and t.eigenvalues.size == 6
    assert [t.airspeed for t in truth] == [100.0, 150.0]
    assert [t.name for t in truth] == ["TP1", "TP2"]


def test_truth_in_vacuo_bah_wing_matches_published_vibration_frequencies(bah):
    # at vanishing density the aeroelastic poles are the structure's: BAH / NASTRAN D11-03-1A
    # give 12.798, 22.322, 45.744, 73.504 rad/s (5 digits: 5e-5 relative)
    sch = Schedule((TestPoint(100.0, 1.0, density=1e-12),))
    (t,) = schedule_truth(model_system_factory(bah), sch)
    np.testing.assert_allclose(
        t.modal.frequency_rad_s[:4], [12.798, 22.322, 45.744, 73.504], rtol=5e-5
    )
    assert np.all(np.abs(t.modal.damping_ratio) < 1e-9)


def test_truth_deviation_scales_the_structure(bah):
    w0 = vibration_frequencies(bah)
    np.testing.assert_allclose(
        vibration_frequencies(deviate_model(bah, TruthDeviation(stiffness_scale=1.21))),
        1.1 * w0,
        rtol=1e-9,
    )
    np.testing.assert_allclose(
        vibration_frequencies(deviate_model(bah, TruthDeviation(mass_scale=1.21))),
        w0 / 1.1,
        rtol=1e-9,
    )
    assert deviate_model(bah, TruthDeviation()) is bah
    # added modal damping: every in-vacuo mode gets zeta = 0.02 (classical damping)
    sys = model_system_factory(bah, TruthDeviation(added_damping_ratio=0.02))(100.0, 1e-12)
    _, poles = oscillatory_poles(sys.a)
    mp = modal_parameters(poles)
    np.testing.assert_allclose(mp.damping_ratio, 0.02, rtol=1e-6)
    np.testing.assert_allclose(mp.natural_frequency_rad_s, w0, rtol=1e-6)


def test_truth_deviation_of_a_modal_structure():
    from flutterwatch.predictor.model import parse_model

    raw = {
        "units": {"length": "ft", "mass": "slug", "force": "lbf", "time": "s"},
        "structure": {
            "kind": "modal",
            "frequencies_rad_s": [10.0, 30.0],
            "generalized_mass": [2.0, 3.0],
            "damping_ratio": [0.02, 0.01],
            "shapes": [[1.0, 0.5], [0.8, -0.6], [0.3, 1.0], [0.1, 0.2]],
        },
        "strips": [
            {"semichord": 3.0, "width": 4.0, "y": 2.0},
            {"semichord": 2.5, "width": 4.0, "y": 6.0},
        ],
        "reference": {"area": 44.0, "semichord": 2.75, "density": 0.002378},
    }
    m = parse_model(raw)
    d = deviate_model(
        m,
        TruthDeviation(
            stiffness_scale=1.21, mass_scale=1.44, damping_scale=2.0, added_damping_ratio=0.005
        ),
    )
    s = d.structure
    # omega sqrt(K/M scale) = omega * 1.1 / 1.2; physical C scaled by 2: zeta 2/sqrt(1.21 1.44)
    np.testing.assert_allclose(s.frequencies_rad_s, np.array([10.0, 30.0]) * 1.1 / 1.2)
    np.testing.assert_allclose(s.generalized_mass, [2.88, 4.32])
    np.testing.assert_allclose(s.damping_ratio, np.array([0.02, 0.01]) * 2 / (1.1 * 1.2) + 0.005)
    # and the simulated aircraft's in-vacuo poles follow
    sys = model_system_factory(m, TruthDeviation(stiffness_scale=1.21))(50.0, 1e-12)
    _, poles = oscillatory_poles(sys.a)
    np.testing.assert_allclose(np.abs(poles), [11.0, 33.0], rtol=1e-9)


def test_block_times_in_integer_nanoseconds():
    sch = Schedule((TestPoint(100.0, 3.0),))
    blocks = list(
        simulate_schedule(
            _standin_factory(), sch, channels(["p1"]), SensorConfig(fs_hz=300.0), block_size=256
        )
    )
    assert [b.start_time_ns for b in blocks] == [round(b.start_index * 1e9 / 300) for b in blocks]
    assert blocks[3].start_time_ns == 2_560_000_000  # 768 / 300 s exactly


def test_truth_to_dict_is_json_and_exact():
    import json

    from flutterwatch.simulator.simulate import truth_to_dict

    d = json.loads(json.dumps(truth_to_dict(schedule_truth(_standin_factory(), _schedule()))))
    assert [p["airspeed"] for p in d] == [100.0, 150.0]
    modes = d[0]["modes"]
    np.testing.assert_allclose(
        [m["frequency_hz"] for m in modes],
        np.array([2.0, 5.0, 11.0]) * np.sqrt(1 - np.array([1, 2, 3]) ** 2 * 1e-4),
        rtol=1e-12,
    )
    np.testing.assert_allclose([m["damping_ratio"] for m in modes], [0.01, 0.02, 0.03], rtol=1e-10)
    assert d[0]["real_poles"] == []


def test_free_decay_through_schedule_and_sensor_chain_bah_wing(bah):
    # end to end: a schedule, the default sensor chain (x4 oversampling, 6th-order anti-alias at
    # 205 Hz, float32 output): the decay of the 2nd mode (3.4 Hz) is untouched by the chain
    factory = model_system_factory(bah)
    sys = factory(600.0, None)
    _, poles = oscillatory_poles(sys.a)
    pole = poles[1]
    fd = pole.imag / (2 * np.pi)
    zeta_true = float(modal_parameters(pole).damping_ratio)
    dwell = SineDwell(fd, 10.0, 1000.0)
    sch = Schedule((TestPoint(600.0, dwell.cutoff_s + 12.0, (Exciter(dwell, ("s5_h3",)),)),))
    fs = 512.0
    _, cat = _collect(simulate_schedule(factory, sch, channels(["s5_h3"]), SensorConfig(fs)))
    y = cat["samples"][:, 0].astype(float)
    t = np.arange(y.size) / fs
    sos = scipy.signal.butter(3, [0.8 * fd, 1.25 * fd], btype="band", fs=fs, output="sos")
    yb = scipy.signal.sosfiltfilt(sos, y)
    settle = 10.0 / fd
    cycles = math.ceil(1.5 / (2 * np.pi * zeta_true))
    sel = (t > dwell.cutoff_s + settle) & (t < dwell.cutoff_s + settle + cycles / fd)
    _, vp = _peaks(yb[sel], fs)
    delta = -np.polyfit(np.arange(vp.size), np.log(vp), 1)[0]
    zeta = delta / math.sqrt(4 * np.pi**2 + delta**2)
    assert zeta == pytest.approx(zeta_true, rel=0.01)
