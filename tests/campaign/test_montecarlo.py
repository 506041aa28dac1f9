"""Monte-Carlo flutter prediction: seeded sampling, the predictor per sample as Dask tasks.

Tiers: analytic scaling laws of the aeroelastic equations (without structural damping, as the
BAH wing: K -> s K is V -> sqrt(s) V exactly, and M -> s M with rho -> s rho is K -> K / s),
checked per sample to the event refinement's tolerance; and exact reproducibility: the same seed
gives the same samples and the same distribution, bit for bit, on 1 and on 2 workers.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from flutterwatch import cli
from flutterwatch.campaign.cluster import ClusterConfig
from flutterwatch.campaign.mc_run import MonteCarloConfig, main
from flutterwatch.campaign.montecarlo import (
    parse_vary,
    predict_chunk,
    sample_factors,
)
from flutterwatch.predictor.errors import ConfigError
from flutterwatch.predictor.loci import compute_loci, parse_speeds
from flutterwatch.predictor.model import load_model
from tests.campaign.conftest import MODEL

SPEEDS = parse_speeds("100:1500:20")  # the BAH wing: flutter (mode 2) 1154.8, divergence 1419.8


@pytest.fixture(scope="module")
def bah():
    model = load_model(MODEL)
    return model, compute_loci(model, SPEEDS, n_modes=4)


def test_vary_syntax_and_its_errors(bah):
    v = parse_vary("stiffness:normal(1, 0.03)")
    assert (v.param, v.dist.kind, v.dist.a, v.dist.b) == ("stiffness", "normal", 1.0, 0.03)
    assert str(parse_vary("wagner_beta2:lognormal(0,0.1)")) == "wagner_beta2:lognormal(0,0.1)"
    for text, msg in [
        ("stiffnes:normal(1,0.1)", "PARAM must be"),
        ("mass:gauss(1,0.1)", "DIST must be"),
        ("mass:normal(1,0.3)", "MEAN > 5 SD"),
        ("density:uniform(0,1)", "0 < LO < HI"),
        ("mass:normal(a,0.1)", "numbers"),
        ("mass", "PARAM:DIST"),
    ]:
        with pytest.raises(ConfigError, match=msg.replace("(", r"\(")):
            parse_vary(text)
    model, _ = bah
    cfg = dict(model=model, model_path=str(MODEL), speeds=SPEEDS, n_samples=4)
    for text, msg in [
        ("frequency2:normal(1,0.01)", "modal structure"),
        ("damping:normal(1,0.1)", "no structural damping"),
        ("wagner_alpha3:normal(1,0.1)", "terms 1..2"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            MonteCarloConfig(**cfg, varies=(parse_vary(text),))


def test_sample_i_comes_from_its_own_spawned_seed_whatever_n():
    varies = (parse_vary("stiffness:normal(1,0.05)"), parse_vary("density:uniform(0.9,1.1)"))
    f = sample_factors(varies, 20, seed=7)
    assert np.array_equal(sample_factors(varies, 10, seed=7), f[:10])
    rng = np.random.default_rng(np.random.SeedSequence(7).spawn(20)[13])
    assert f[13].tolist() == [rng.normal(1, 0.05), rng.uniform(0.9, 1.1)]
    assert not np.array_equal(sample_factors(varies, 20, seed=8), f)
    # the draws are the distributions asked for (20 samples: loose, 4-sigma bounds)
    assert abs(f[:, 0].mean() - 1) < 4 * 0.05 / math.sqrt(20)
    assert 0.9 <= f[:, 1].min() and f[:, 1].max() <= 1.1


def test_stiffness_factor_scales_flutter_and_divergence_by_its_square_root(bah):
    model, nominal = bah
    (flutter,) = nominal.flutter
    (div,) = nominal.divergence
    assert (flutter.mode, round(flutter.speed, 1), round(div.speed, 1)) == (2, 1154.8, 1419.8)
    varies = (parse_vary("stiffness:lognormal(0,0.05)"),)
    f = sample_factors(varies, 6, seed=3)
    res = predict_chunk(
        model, SPEEDS, varies, range(6), f, density=model.reference.density, n_modes=4
    )
    for r in res:
        s = r.factors[0]
        assert r.error is None
        # 1e-8: the regula-falsi refinement of the crossing (observed < 1e-9)
        assert r.flutter[1] == pytest.approx(math.sqrt(s) * flutter.speed, rel=1e-8)
        assert r.flutter_frequency_rad_s[1] == pytest.approx(
            math.sqrt(s) * flutter.frequency_rad_s, rel=1e-8
        )
        assert r.divergence == pytest.approx(math.sqrt(s) * div.speed, rel=1e-12)
        assert np.isnan(r.flutter[[0, 2, 3]]).all()  # modes 1, 3, 4 stay stable below 1500


def test_mass_and_density_together_act_as_the_inverse_stiffness(bah):
    model, nominal = bah
    varies = (parse_vary("mass:uniform(0.8,1.2)"), parse_vary("density:uniform(0.8,1.2)"))
    s = np.array([0.9, 1.05, 1.15])
    res = predict_chunk(
        model,
        SPEEDS,
        varies,
        range(3),
        np.column_stack([s, s]),
        density=model.reference.density,
        n_modes=4,
    )
    for r, si in zip(res, s):
        assert r.flutter[1] == pytest.approx(nominal.flutter[0].speed / math.sqrt(si), rel=1e-8)


@pytest.fixture(scope="module")
def on_1_and_2_workers(bah):
    model, nominal = bah
    varies = (
        parse_vary("stiffness:lognormal(0,0.05)"),
        parse_vary("density:uniform(0.9,1.1)"),
        parse_vary("wagner_beta1:normal(1,0.1)"),
    )
    out = []
    for w in (1, 2):
        cfg = MonteCarloConfig(
            model=model,
            model_path=str(MODEL),
            speeds=SPEEDS,
            n_samples=24,
            varies=varies,
            seed=11,
            n_modes=4,
            envelope=1200.0,
            cluster=ClusterConfig(workers=w, processes=False),
        )
        out.append(main(cfg, nominal, quiet=True))
    return out


def test_the_same_seed_gives_the_same_distribution_on_1_and_2_workers(on_1_and_2_workers):
    one, two = on_1_and_2_workers
    assert (one.report["cluster"]["workers"], two.report["cluster"]["workers"]) == (1, 2)
    drop = ("cluster", "wall_s")
    r1 = {k: v for k, v in one.report.items() if k not in drop}
    r2 = {k: v for k, v in two.report.items() if k not in drop}
    assert r1 == r2  # every statistic and every sample, exactly
    for a, b in zip(one.samples, two.samples):
        assert a.index == b.index and a.factors == b.factors
        assert np.array_equal(a.damping_ratio, b.damping_ratio, equal_nan=True)
    assert [s.index for s in one.samples] == list(range(24))


def test_the_distribution_is_the_samples_statistics(on_1_and_2_workers, bah):
    _, nominal = bah
    rep = on_1_and_2_workers[0].report
    x = np.array([r["flutter"][1] for r in rep["samples_table"]])
    assert np.isfinite(x).all() and rep["failed"] == 0
    m2 = rep["modes"][1]
    assert m2["mode"] == 2 and m2["samples_in_range"] == 24
    assert m2["mean"] == pytest.approx(x.mean(), rel=1e-12)
    assert m2["std"] == pytest.approx(x.std(ddof=1), rel=1e-12)
    srt = np.sort(x)
    assert m2["p5"] == srt[math.ceil(0.05 * 24) - 1] and m2["p1"] == srt[0] == m2["min"]
    assert m2["probability_in_envelope"] == np.mean(x <= 1200.0)
    assert m2["nominal"] == pytest.approx(nominal.flutter[0].speed)
    # physically sensible: ~2.5 % from stiffness, ~3 % from density, so sigma 30-90 ft/s
    assert 1100 < m2["mean"] < 1210 and 20 < m2["std"] < 90
    assert rep["modes"][0]["samples_in_range"] == 0 and rep["modes"][0]["mean"] is None
    assert rep["probability_flutter_in_envelope"] == m2["probability_in_envelope"]
    assert 0 < rep["probability_flutter_in_envelope"] < 1


def test_predict_command_with_monte_carlo(tmp_path, capsys):
    out, png = tmp_path / "loci.json", tmp_path / "band.png"
    argv = [
        "predict",
        str(MODEL),
        "--speeds",
        "100:1500:20",
        "--out",
        str(out),
        "--modes",
        "4",
        "--monte-carlo",
        "8",
        "--vary",
        "stiffness:lognormal(0,0.05)",
        "--seed",
        "5",
        "--workers",
        "1",
        "--plot",
        str(png),
    ]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "probability of flutter inside the envelope" in text
    rep = json.loads((tmp_path / "loci.montecarlo.json").read_text())
    assert rep["format"] == "flutterwatch-montecarlo" and rep["samples"] == 8
    assert rep["seed"] == 5 and rep["vary"] == ["stiffness:lognormal(0,0.05)"]
    f = sample_factors((parse_vary("stiffness:lognormal(0,0.05)"),), 8, 5)[:, 0]
    x = np.array([r["flutter"][1] for r in rep["samples_table"]])
    assert x == pytest.approx(np.sqrt(f) * rep["modes"][1]["nominal"], rel=1e-8)
    assert png.read_bytes()[:4] == b"\x89PNG" and json.loads(out.read_text())["flutter"]
    # outputs are never replaced without --overwrite; bad input is one line, exit 2
    for bad, msg in [
        (argv, "already exists; give --overwrite"),
        (argv[:-6] + ["--vary", "stiff:normal(1,0.1)", "--overwrite"], "--vary"),
        (argv[:-6] + ["--overwrite", "--monte-carlo", "0"], "--monte-carlo"),
        (argv + ["--overwrite", "--method", "pk"], "transient"),
        (argv + ["--overwrite", "--mc-out", str(png / "sub" / "mc.json")], "is not a folder"),
    ]:
        assert cli.main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("flutterwatch predict: error:"), err
        assert msg in err[0]


def modal_bah(model):
    """The BAH wing in modal form with all 10 modes (Eq. 81: a change of coordinates, the same
    poles; tests/predictor/test_forms.py)."""
    import dataclasses

    import scipy.linalg as sl

    from flutterwatch.predictor.model import Structure

    s = model.structure
    w2, phi = sl.eigh(np.linalg.inv(s.flexibility), s.mass)
    gm = np.diag(phi.T @ s.mass @ phi)
    return dataclasses.replace(
        model,
        structure=Structure(
            "modal",
            frequencies_rad_s=np.sqrt(w2),
            generalized_mass=gm,
            damping_ratio=np.zeros(10),
            shapes=phi,
        ),
    )


def test_modal_frequency_and_wagner_factors_change_exactly_their_fields(bah):
    from flutterwatch.campaign.montecarlo import apply_factors

    model, nominal = bah
    modal = modal_bah(model)
    varies = (
        parse_vary("frequency3:normal(1,0.05)"),
        parse_vary("wagner_alpha2:normal(1,0.1)"),
        parse_vary("wagner_beta1:normal(1,0.1)"),
        parse_vary("density:normal(1,0.1)"),
    )
    m, rho = apply_factors(modal, varies, [1.1, 0.9, 1.2, 0.95], 0.002)
    w0, w1 = modal.structure.frequencies_rad_s, m.structure.frequencies_rad_s
    assert w1[2] == pytest.approx(1.1 * w0[2], rel=1e-15)
    assert np.array_equal(np.delete(w1, 2), np.delete(w0, 2))
    assert m.wagner.alpha == (modal.wagner.alpha[0], 0.9 * modal.wagner.alpha[1])
    assert m.wagner.beta == (1.2 * modal.wagner.beta[0], modal.wagner.beta[1])
    assert rho == pytest.approx(0.0019, rel=1e-15)
    assert modal.structure.frequencies_rad_s[2] == w0[2]  # the nominal model is untouched


def test_every_modal_frequency_times_s_is_flutter_speed_times_s(bah):
    # omega_k -> s omega_k for all k is K -> s^2 K (zero structural damping): V -> s V; 1e-6:
    # the modal form equals the physical one to ~1e-8 (test_forms), the crossing refined to 1e-8
    model, nominal = bah
    modal = modal_bah(model)
    varies = tuple(parse_vary(f"frequency{k}:normal(1,0.05)") for k in range(1, 11))
    s = np.array([0.95, 1.04])
    res = predict_chunk(
        modal,
        SPEEDS,
        varies,
        range(2),
        np.repeat(s[:, None], 10, axis=1),
        density=model.reference.density,
        n_modes=4,
    )
    for r, si in zip(res, s):
        assert r.flutter[1] == pytest.approx(si * nominal.flutter[0].speed, rel=1e-6)


def test_an_existing_scheduler_gives_the_same_samples(bah, on_1_and_2_workers):
    from distributed import LocalCluster

    model, nominal = bah
    ref = on_1_and_2_workers[0]
    # an in-process "existing" cluster: its worker threads get one BLAS thread from the main
    # thread, as open_client does for its own in-process clusters (campaign/blas.py)
    with (
        threadpool_limits(limits=1, user_api="blas"),
        LocalCluster(n_workers=2, processes=False, dashboard_address="127.0.0.1:0") as lc,
    ):
        cfg = MonteCarloConfig(
            model=model,
            model_path=str(MODEL),
            speeds=SPEEDS,
            n_samples=24,
            varies=tuple(parse_vary(v) for v in ref.report["vary"]),
            seed=11,
            n_modes=4,
            envelope=1200.0,
            chunk=5,
            cluster=ClusterConfig(scheduler=lc.scheduler_address),
        )
        res = main(cfg, nominal, quiet=True)
    assert res.report["cluster"] == {"scheduler": lc.scheduler_address, "workers": 2}
    assert res.report["samples_table"] == ref.report["samples_table"]  # chunks of 5: same
    assert res.report["modes"] == ref.report["modes"]
