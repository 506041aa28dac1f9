"""PNG of predicted loci (frequency, damping ratio, and 2 gamma_s against the k-method's g).

Plotting is kept out of the numerical modules; matplotlib is imported only here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_loci(path: str | Path, loci, units: str = "ft/s", vg=None, n_modes: int | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nm = loci.poles.shape[0] if n_modes is None else min(n_modes, loci.poles.shape[0])
    fig, ax = plt.subplots(3, 1, figsize=(9, 11), sharex=True)
    colours = plt.cm.tab10(np.arange(nm) % 10)
    for j in range(nm):
        c = colours[j]
        ax[0].plot(loci.speeds, loci.frequency_rad_s[j], color=c, label=f"mode {j + 1}")
        ax[1].plot(loci.speeds, 100 * loci.damping_ratio[j], color=c)
        two_gs = 2 * loci.decay_coefficient[j]
        ax[2].plot(loci.speeds, np.where(np.isfinite(two_gs), two_gs, np.nan), color=c,
                   label=f"2γs mode {j + 1}")
        if vg is not None and j < vg.g.shape[0]:
            inside = (vg.speed[j] >= loci.speeds[0]) & (vg.speed[j] <= loci.speeds[-1])
            ax[2].plot(np.where(inside, vg.speed[j], np.nan), vg.g[j], color=c, ls="--", lw=1)
    shown = [f for f in loci.flutter if f.mode <= nm]
    for i, f in enumerate(shown):
        for a in ax:
            a.axvline(f.speed, color=colours[f.mode - 1], ls=":", lw=1)
        ax[1].annotate(f"flutter, mode {f.mode}: {f.speed:.0f}", (f.speed, -2 - 2.5 * i), fontsize=8,
                       color=colours[f.mode - 1], xytext=(3, 0), textcoords="offset points")
    for d in loci.divergence:
        for a in ax:
            a.axvline(d.speed, color="k", ls="-.", lw=1)
        ax[0].annotate(f"divergence\n{d.speed:.0f}", (d.speed, 0), fontsize=8, xytext=(3, 5),
                       textcoords="offset points")
    ax[0].set_ylabel("frequency ω [rad/s]")
    ax[0].legend(fontsize=8, ncol=2)
    ax[1].set_ylabel("damping ratio ζ [%]")
    ax[1].axhline(0, color="k", lw=0.8)
    ax[1].set_ylim(-10, 40)
    ax[2].set_ylabel("2γs (solid), k-method g (dashed)")
    ax[2].axhline(0, color="k", lw=0.8)
    ax[2].set_ylim(-0.6, 0.2)
    ax[2].set_xlabel(f"airspeed [{units}]")
    ax[2].set_xlim(loci.speeds[0], loci.speeds[-1])
    ax[0].set_title(f"{loci.model_name}\n{loci.method} method, ρ = {loci.density:g}", fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
