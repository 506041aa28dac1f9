"""The report figure's decision aids: trend and band, next point, flutter marks, go/no-go, labels.

A synthetic report with a known linear trend (zeta = 0.05 - 1e-4 v, known covariance) is drawn on
a real matplotlib axis; the drawn artists' data are compared with the analytic values (1e-12
relative: the same float64 arithmetic in a different order).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from flutterwatch.replay import report_aids  # noqa: E402
from flutterwatch.replay.report_plot import _color, plot_report  # noqa: E402
from tests.service.sinks.test_rerun_sink import _loci  # noqa: E402

COEF = [0.05, -1e-4]
COV = [[4e-6, -1.5e-8], [-1.5e-8, 1e-10]]


def _report() -> dict:
    tps = [
        {
            "id": f"TP{i + 1}",
            "airspeed_eas_m_s": v,
            "modes": [
                {
                    "frequency_hz": 7.1,
                    "frequency_hz_std": 0.05,
                    "damping_ratio": 0.05 - 1e-4 * v,
                    "damping_ratio_std": 0.002,
                    "predicted_mode": 2,
                }
            ],
        }
        for i, v in enumerate((60.0, 100.0, 120.0))
    ]
    decisions = [
        {
            "test_point_id": "TP3",
            "airspeed_eas_m_s": 120.0,
            "decision": "hold",
            "next_eas_m_s": 130.0,
            "check_eas_m_s": 149.5,
            "modes": [
                {
                    "mode": 2,
                    "decision": "hold",
                    "trend_coefficients": COEF,
                    "trend_coefficients_covariance": COV,
                    "trend_airspeeds_eas_m_s": [60.0, 100.0, 120.0],
                }
            ],
        },
        {
            "test_point_id": "TP2",
            "airspeed_eas_m_s": 100.0,
            "decision": "go",
            "next_eas_m_s": 120.0,
            "check_eas_m_s": 138.0,
            "modes": [],
        },
    ]
    decisions.reverse()  # in test order: TP2's, then TP3's
    return {
        "test_points": tps,
        "alarms": [],
        "decisions": decisions,
        "flutter_estimates": [
            {
                "mode": 2,
                "method": "damping_trend",
                "flutter_speed_eas_m_s": 500.0,
                "flutter_speed_std_eas_m_s": 20.0,
            }
        ],
    }


def test_trend_band_next_point_flutter_and_decisions_are_drawn():
    fig, ax = plt.subplots()
    ax.set_xlim(50, 520)
    ax.set_ylim(-2, 8)
    report_aids.draw(ax, _report(), _loci(), _color)
    trend = next(ln for ln in ax.get_lines() if ln.get_label().startswith("mode 2 damping trend"))
    v = trend.get_xdata()
    assert v[0] == 60.0 and v[-1] == pytest.approx(149.5, abs=1e-12)  # fitted points to the check
    np.testing.assert_allclose(trend.get_ydata(), 100 * (0.05 - 1e-4 * v), rtol=1e-12)
    # the band: 100 (mean +- 2 sqrt(c00 + 2 v c01 + v^2 c11)) at the same EAS
    band = ax.collections[0].get_paths()[0].vertices
    std = np.sqrt(COV[0][0] + 2 * v * COV[0][1] + v**2 * COV[1][1])
    lo_drawn = band[1 : v.size + 1, 1]  # fill_between's path: start, lower edge, ..., upper edge
    np.testing.assert_allclose(lo_drawn, 100 * (0.05 - 1e-4 * v - 2 * std), rtol=1e-12)
    # next point and check speed: vertical lines at 130 and 149.5 m/s
    vlines = sorted(ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_linestyle() == ":")
    assert vlines == [130.0, 149.5]
    # predicted flutter of the loci (mode 1 at speed 280 model units x 0.5 = 140 m/s) at 0 %
    flutter = next(ln for ln in ax.get_lines() if "predicted flutter" in ln.get_label())
    assert (flutter.get_xdata()[0], flutter.get_ydata()[0]) == (140.0, 0.0)
    assert "140.0 m/s" in flutter.get_label()
    texts = [t.get_text() for t in ax.texts]
    assert "GO" in texts and "HOLD" in texts and "next point 130" in texts
    labels = [h.get_label() for h in ax.get_legend_handles_labels()[0]]
    assert any("flutter from damping trend 500.0 ± 40.0 m/s (2σ)" in la for la in labels)
    plt.close(fig)


@pytest.mark.parametrize(
    "xs, widths, rows",
    [
        ([100.0, 101.0, 102.0], [5.0, 5.0, 5.0], [0, 1, 2]),  # all overlap: three rows
        ([100.0, 110.0, 120.0], [5.0, 5.0, 5.0], [0, 0, 0]),  # none overlap: one row
        (
            [100.0, 103.0, 108.0],
            [5.0, 5.0, 5.0],
            [0, 1, 0],
        ),  # 100 and 108 fit in a row (edges 102.5, 105.5)
        ([115.0, 100.0], [30.0, 5.0], [1, 0]),  # placed in x order (100..130 meets 102.5)
    ],
)
def test_stack_labels_puts_overlapping_labels_on_new_rows(xs, widths, rows):
    got = report_aids.stack_labels(xs, widths)
    assert got == rows
    for r in set(got):  # within a row, no two labels overlap
        spans = sorted((x - w / 2, x + w / 2) for x, w, g in zip(xs, widths, got) if g == r)
        assert all(a[1] < b[0] for a, b in zip(spans, spans[1:]))


def test_report_figure_reaches_the_check_speed_and_the_predicted_flutter(tmp_path):
    rep = _report()
    rep["flutter_estimates"] = []
    out = plot_report(rep, tmp_path / "r.png", loci=_loci())
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the x range is computed from the test points (60-120), the check speed 149.5 and the
    # predicted flutter 140 m/s: the figure must reach 149.5 (the extent helper)
    assert max(report_aids.extent(rep, _loci())) == 149.5
