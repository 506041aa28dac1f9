"""PNGs of predicted loci (frequency, damping ratio, and 2 gamma_s against the k-method's g) and
of the flutter boundary over altitude (EAS and TAS, with the flight envelope and its 15 % margin).

Plotting is kept out of the numerical modules; matplotlib is imported only here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def plot_loci(
    path: str | Path,
    loci,
    units: str = "ft/s",
    vg=None,
    n_modes: int | None = None,
    density_unit: str = "",
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nm = loci.poles.shape[0] if n_modes is None else min(n_modes, loci.poles.shape[0])
    fig, ax = plt.subplots(3, 1, figsize=(9, 11), sharex=True)
    colours = plt.cm.tab10(np.arange(nm) % 10)
    for j in range(nm):
        c = colours[j]
        ax[0].plot(
            loci.speeds, loci.frequency_rad_s[j] / (2 * np.pi), color=c, label=f"mode {j + 1}"
        )
        ax[1].plot(loci.speeds, 100 * loci.damping_ratio[j], color=c)
        two_gs = 2 * loci.decay_coefficient[j]
        ax[2].plot(
            loci.speeds,
            np.where(np.isfinite(two_gs), two_gs, np.nan),
            color=c,
            label=f"2γs mode {j + 1}",
        )
        if vg is not None and j < vg.g.shape[0]:
            inside = (vg.speed[j] >= loci.speeds[0]) & (vg.speed[j] <= loci.speeds[-1])
            ax[2].plot(np.where(inside, vg.speed[j], np.nan), vg.g[j], color=c, ls="--", lw=1)
    shown = [f for f in loci.flutter if f.mode <= nm]
    for i, f in enumerate(shown):
        for a in ax:
            a.axvline(f.speed, color=colours[f.mode - 1], ls=":", lw=1)
        ax[1].annotate(
            f"flutter, mode {f.mode}: {f.speed:.0f}",
            (f.speed, -2 - 2.5 * i),
            fontsize=8,
            color=colours[f.mode - 1],
            xytext=(3, 0),
            textcoords="offset points",
        )
    for d in loci.divergence:
        for a in ax:
            a.axvline(d.speed, color="k", ls="-.", lw=1)
        ax[0].annotate(
            f"divergence\n{d.speed:.0f}",
            (d.speed, 0),
            fontsize=8,
            xytext=(3, 5),
            textcoords="offset points",
        )
    ax[0].set_ylabel("frequency f [Hz]")
    ax[0].legend(fontsize=8, ncol=2)
    ax[1].set_ylabel("damping ratio ζ [%]")
    ax[1].axhline(0, color="k", lw=0.8)
    ax[1].set_ylim(-10, 40)
    ax[2].set_ylabel("2γs (solid), k-method g (dashed) [-]")
    ax[2].axhline(0, color="k", lw=0.8)
    ax[2].set_ylim(-0.6, 0.2)
    ax[2].set_xlabel(f"true airspeed [{units}]")
    ax[2].set_xlim(loci.speeds[0], loci.speeds[-1])
    ax[0].set_title(
        f"{loci.model_name}\n{loci.method} method, ρ = {loci.density:g} {density_unit}".rstrip(),
        fontsize=10,
    )
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


KNOT_M_S = 1852.0 / 3600.0


def plot_boundary(
    path: str | Path,
    boundary,
    units: str = "ft/s",
    density_unit: str = "",
    envelope=None,
    margin: float = 0.15,
    speed_m_s: float | None = None,
) -> None:
    """Flutter boundary: lowest flutter speed (EAS solid, TAS dashed) and divergence against ISA
    altitude, the flight envelope (max EAS vs altitude) and the envelope's margin line (EAS x
    (1 + margin): the flutter boundary must lie beyond it, 14 CFR / CS 25.629)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    alt = boundary.altitudes_m
    order = np.argsort(alt)
    fig, ax = plt.subplots(1, 1, figsize=(8, 6.5))
    ax.plot(boundary.flutter_eas()[order], alt[order], "o-", color="C3", label="flutter (EAS)")
    ax.plot(
        boundary.flutter_tas()[order],
        alt[order],
        "o--",
        color="C3",
        alpha=0.6,
        label="flutter (TAS)",
    )
    if np.isfinite(boundary.divergence_eas()).any():
        ax.plot(
            boundary.divergence_eas()[order], alt[order], "s-", color="C0", label="divergence (EAS)"
        )
        ax.plot(
            boundary.divergence_tas()[order],
            alt[order],
            "s--",
            color="C0",
            alpha=0.6,
            label="divergence (TAS)",
        )
    ax.plot(
        boundary.flutter_eas()[order] / (1 + margin),
        alt[order],
        ":",
        color="C3",
        label=f"flutter EAS / {1 + margin:.2f} (margin line)",
    )
    if envelope is not None:
        ax.plot(
            envelope.max_eas,
            envelope.altitude_m,
            "-",
            color="k",
            lw=2,
            label="flight envelope (max EAS)",
        )
        ax.plot(
            envelope.max_eas * (1 + margin),
            envelope.altitude_m,
            "--",
            color="k",
            lw=1,
            label=f"envelope EAS x {1 + margin:.2f}",
        )
    for p in boundary.points:
        ax.annotate(
            f"ρ = {p.density:.4g}",
            (0, p.altitude_m),
            xycoords=("axes fraction", "data"),
            fontsize=7,
            xytext=(3, 2),
            textcoords="offset points",
            color="0.4",
        )
    ax.set_xlabel(f"airspeed [{units}] (EAS solid, TAS dashed)")
    ax.set_ylabel("ISA altitude [m]")
    if speed_m_s:
        kt = float(speed_m_s) / KNOT_M_S

        def to_kt(v: Any) -> Any:
            return np.asarray(v, float) * kt

        def from_kt(x: Any) -> Any:
            return np.asarray(x, float) / kt

        sec = ax.secondary_xaxis("top", functions=(to_kt, from_kt))
        sec.set_xlabel("airspeed [kt]")

    def to_ft(h: Any) -> Any:
        return np.asarray(h, float) / 0.3048

    def from_ft(x: Any) -> Any:
        return np.asarray(x, float) * 0.3048

    sec_y = ax.secondary_yaxis("right", functions=(to_ft, from_ft))
    sec_y.set_ylabel("ISA altitude [ft]")
    ax.set_title(f"flutter boundary, densities in {density_unit}".rstrip(", "), fontsize=10, pad=36)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
