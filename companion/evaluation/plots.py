"""Plots people look at: a scenario's trajectories (in the manner of the paper's
figures) and the statistics of an evaluation. matplotlib with the Agg backend, files only."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.extras import require

require("matplotlib", "plots", "plotting").use("Agg")  # files only: no display needed
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

ZONE_EVERY_S = 10.0


def plot_trajectory(scenario, trace, resolver: str, path: str | Path, outcome=None) -> Path:
    """Ownship and intruder tracks, zones drawn at intervals, contact points aimed at, waypoints;
    with a sensor, the reports heard and the track the resolver believed (NaN gaps: no track)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 8))
    own = trace.own_nea_m
    # The paper draws x east, y north.
    ax.plot(own[:, 1], own[:, 0], color="tab:blue", lw=1.5, label="ownship")
    avoiding = np.where(trace.avoiding, own[:, 0], np.nan)
    ax.plot(own[:, 1], avoiding, color="tab:orange", lw=3, alpha=0.6, label="avoiding")
    route = [(scenario.ownship.north_m, scenario.ownship.east_m)] + [(w.north_m, w.east_m) for w in scenario.ownship.waypoints]
    route = np.array(route)
    ax.plot(route[:, 1], route[:, 0], ls=":", color="grey", lw=1, label="route")
    ax.scatter(route[1:, 1], route[1:, 0], marker="*", s=160, color="tab:green", zorder=5, label="waypoints")
    aim = trace.aim_ne_m
    if np.isfinite(aim).any():
        ax.scatter(aim[:, 1], aim[:, 0], s=6, color="tab:purple", label="contact point aimed at")

    stride = max(1, int(round(ZONE_EVERY_S / trace.dt_s)))
    z = scenario.zone
    for j, intruder in enumerate(scenario.intruders):
        track = trace.intruder_nea_m[:, j, :]
        ax.plot(track[:, 1], track[:, 0], color="tab:red", lw=1.2, label="intruders" if j == 0 else None)
        for k in range(0, len(track), stride):
            vn, ve, _ = intruder.velocity_at(float(trace.t_s[k]))  # a track's segment's velocity
            course_deg = np.degrees(np.arctan2(vn, ve))
            alpha = 0.15 + 0.5 * k / max(len(track), 1)
            ax.add_patch(Ellipse((track[k, 1], track[k, 0]), 2 * (z.r1_m + z.margin_m), 2 * (z.r2_m + z.margin_m),
                                 angle=course_deg, fill=False, ls="--", color="tab:red", alpha=alpha, lw=0.8))
            ax.add_patch(Ellipse((track[k, 1], track[k, 0]), 2 * z.r1_m, 2 * z.r2_m, angle=course_deg,
                                 fill=False, color="tab:red", alpha=alpha, lw=0.8))
            ax.plot([own[k, 1], track[k, 1]], [own[k, 0], track[k, 0]], color="grey", lw=0.3, alpha=0.4)
        ax.annotate(intruder.icao, (track[0, 1], track[0, 0]), fontsize=8, color="tab:red")
        if trace.reported_nea_m is not None:  # sensed: what was heard, and what the tracker made of it
            reported, believed = trace.reported_nea_m[:, j], trace.believed_nea_m[:, j]
            ax.scatter(reported[:, 1], reported[:, 0], s=7, marker="x", color="tab:brown", alpha=0.7, lw=0.8,
                       label="ADS-B reports" if j == 0 else None)
            ax.plot(believed[:, 1], believed[:, 0], color="black", ls="--", lw=0.9,
                    label="track believed" if j == 0 else None)
    title = f"{scenario.id} - resolver {resolver}"
    if scenario.sensor is not None:
        sensor = scenario.sensor
        title += (f", sensor {sensor.rate_hz:g} Hz, {sensor.latency_s:g} s old, {sensor.position_sigma_m:g} m, "
                  f"{100 * sensor.dropout:g} % lost")
    if outcome is not None:
        sep = "n/a" if outcome.min_separation_m is None else f"{outcome.min_separation_m:.0f} m"
        title += (f"\nmin sep {sep}, LoS {outcome.los}, NMAC {outcome.nmac}, reached {outcome.reached}, "
                  f"extra path {100 * outcome.extra_path:.1f} %")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_evaluation(summaries: dict[str, dict], outcomes: dict[str, list], path: str | Path) -> Path:
    """LoS and NMAC rates by category for each resolver, and the distributions of
    minimum separation and extra path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    resolvers = list(summaries)
    categories = sorted({c for s in summaries.values() for c in s["by_category"]})
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    width = 0.8 / max(len(resolvers), 1)
    x = np.arange(len(categories))
    for metric, ax in (("los_rate", axes[0, 0]), ("nmac_rate", axes[0, 1])):
        for i, name in enumerate(resolvers):
            rates = [100 * summaries[name]["by_category"].get(c, {}).get(metric, 0.0) for c in categories]
            ax.bar(x + i * width, rates, width, label=name)
        ax.set_xticks(x + width * (len(resolvers) - 1) / 2, categories, rotation=30, ha="right")
        ax.set_ylabel(f"{metric.replace('_rate', '').upper()} [% of encounters]")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend()
    _cdf(axes[1, 0], {n: [o.min_separation_m for o in outcomes[n] if o.min_separation_m is not None]
                      for n in resolvers}, "minimum horizontal separation to co-altitude traffic [m]", 10)
    _cdf(axes[1, 1], {n: [100 * o.extra_path for o in outcomes[n]] for n in resolvers},
         "extra path flown [% of route]", 1)
    fig.suptitle(f"{sum(len(v) for v in outcomes.values()) // max(len(resolvers), 1)} encounters")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _cdf(ax, values: dict[str, list], xlabel: str, linthresh: float) -> None:
    """Empirical distribution functions, one line per resolver."""
    for name, v in values.items():
        if v:
            ax.plot(np.sort(v), np.arange(1, len(v) + 1) / len(v), label=name)
    ax.set_xscale("symlog", linthresh=linthresh)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of encounters")
    ax.grid(True, alpha=0.3)
    ax.legend()
