"""The loci plot with the Monte-Carlo band: the nominal frequency and damping loci against speed
(the predictor's plot, ``predictor/plot.py``, in its colours), the 5-95 % band of the samples
around each, and the distribution of each fluttering mode's flutter speed (a histogram, with the
envelope). Matplotlib with the Agg backend."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flutterwatch.campaign.montecarlo import SampleResult


def plot_band(
    path: str | Path,
    nominal: Any,
    samples: Sequence[SampleResult],
    speeds: np.ndarray,
    report: dict[str, Any],
    unit: str,
    n_modes: int = 6,
    band: tuple[float, float] = (5.0, 95.0),
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [s for s in samples if s.error is None]
    nm = min(n_modes, nominal.poles.shape[0])
    zeta = np.array([s.damping_ratio[:nm] for s in ok])  # (n, nm, n_speeds)
    w = np.array([s.frequency_rad_s[:nm] for s in ok])
    fig, ax = plt.subplots(3, 1, figsize=(9, 11), gridspec_kw={"height_ratios": [1, 1, 0.6]})
    colours = plt.cm.tab10(np.arange(nm) % 10)
    lo, hi = band
    for j in range(nm):
        c = colours[j]
        ax[0].plot(
            nominal.speeds, nominal.frequency_rad_s[j], color=c, lw=1.2, label=f"mode {j + 1}"
        )
        ax[1].plot(nominal.speeds, 100 * nominal.damping_ratio[j], color=c, lw=1.2)
        if ok:
            for a, y, s in ((ax[0], w[:, j], 1.0), (ax[1], zeta[:, j], 100.0)):
                q = np.nanpercentile(y, [lo, hi], axis=0)
                a.fill_between(speeds, s * q[0], s * q[1], color=c, alpha=0.25, lw=0)
    env = report["envelope"]
    for a in ax[:2]:
        a.axvline(env, color="k", ls="--", lw=1)
        a.grid(alpha=0.3)
        a.set_xlim(speeds[0], speeds[-1])
    ax[1].axhline(0, color="k", lw=0.8)
    ax[0].set_ylabel("frequency ω [rad/s]")
    ax[1].set_ylabel("damping ratio [%]")
    ax[1].set_xlabel(f"speed [{unit}]")
    ax[0].legend(fontsize=8, ncol=3)
    ax[0].set_title(
        f"{nominal.model_name}\nnominal loci and the {lo:g}-{hi:g} % band of "
        f"{len(ok)} samples ({', '.join(report['vary'])})",
        fontsize=9,
    )
    top = min(ax[1].get_ylim()[1], 40.0)  # a heavily damped mode would flatten the rest
    ax[1].set_ylim(min(ax[1].get_ylim()[0], -2.0), top)
    bins = np.linspace(speeds[0], speeds[-1], 151)
    drawn = False
    for m in report["modes"]:
        x = np.array([s.flutter[m["mode"] - 1] for s in ok])
        x = x[np.isfinite(x)]
        if x.size:
            c = colours[(m["mode"] - 1) % 10]
            ax[2].hist(
                x,
                bins=bins,
                color=c,
                alpha=0.6,
                label=f"mode {m['mode']}: P(<= {env:g}) = {m['probability_in_envelope']:.3f}",
            )
            drawn = True
    div = np.array([s.divergence for s in ok])
    div = div[np.isfinite(div)]
    if div.size:
        ax[2].hist(div, bins=bins, color="k", alpha=0.4, label="divergence")
        drawn = True
    ax[2].axvline(env, color="k", ls="--", lw=1)
    ax[2].set_xlim(speeds[0], speeds[-1])
    ax[2].set_xlabel(f"flutter / divergence speed [{unit}]")
    ax[2].set_ylabel("samples")
    if drawn:
        ax[2].legend(fontsize=8)
    else:
        ax[2].text(
            0.5,
            0.5,
            "no flutter or divergence in the speed range",
            ha="center",
            transform=ax[2].transAxes,
        )
    out = Path(path)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
