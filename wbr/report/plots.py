"""PNG plots (matplotlib, Agg backend): metric bars by prior, joints against limits, foot heights,
dynamic consistency and joint torques.

The plotted quantities come from ``wbr.metrics.analyse``, the same per-frame arrays the metrics are
computed from, so a figure and its table never disagree on a definition.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.io.atomic import atomic_open
from wbr.metrics import TrajectoryAnalysis
from wbr.metrics.spec import METRIC_SPECS, TOUCH_HEIGHT_M
from wbr.report.tables import EvalResult, unique
from wbr.robot.model import RobotModel


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | os.PathLike[str]) -> Path:
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=80)
    _pyplot().close(fig)
    return Path(path)


def plot_metric_bars(results: Sequence[EvalResult], path: str | os.PathLike[str]) -> Path:
    """One panel per metric: a bar per label (prior, and input when corrupted; mean over clips), one dot per clip.

    Returns:
        The PNG path written.
    """
    plt = _pyplot()
    priors = unique([r.label for r in results])
    clips = unique([r.clip for r in results])
    ncol = 5
    nrow = math.ceil(len(METRIC_SPECS) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = "ovs^Dp*hx+"
    for ax, spec in zip(axes.flat, METRIC_SPECS):
        for i, prior in enumerate(priors):
            vals = np.array([r.metrics.values[spec.name] for r in results if r.label == prior], dtype=float)
            finite = vals[~np.isnan(vals)]
            if finite.size:
                ax.bar(i, finite.mean(), color=colours[i % len(colours)], alpha=0.7)
            for r in results:
                if r.label == prior and not math.isnan(r.metrics.values[spec.name]):
                    ax.plot(i, r.metrics.values[spec.name], markers[clips.index(r.clip) % len(markers)],
                            color="k", ms=4)
        ax.set_xticks(range(len(priors)), priors, fontsize=7)
        arrow = "↓" if spec.better == "lower" else "↑"
        ax.set_title(f"{spec.label} [{spec.unit}] {arrow}", fontsize=8)
        ax.tick_params(axis="y", labelsize=7)
    for ax in list(axes.flat)[len(METRIC_SPECS):]:
        ax.axis("off")
    handles = [plt.Line2D([], [], marker=markers[i % len(markers)], color="k", ls="", label=c)
               for i, c in enumerate(clips)]
    fig.legend(handles=handles, loc="lower right", fontsize=8, title="clips (dots); bars: mean")
    fig.tight_layout()
    return _save(fig, path)



def plot_metric_histograms(results: Sequence[EvalResult], path: str | os.PathLike[str]) -> Path:
    """One panel per metric: the histogram of its values over clips, one outline per robot.

    ``EvalResult.prior`` labels the series (a batch report puts the robot there). Made for
    datasets: the figure's size does not grow with the number of clips.

    Returns:
        The PNG path written.
    """
    plt = _pyplot()
    series = unique([r.prior for r in results])
    ncol = 5
    nrow = math.ceil(len(METRIC_SPECS) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, spec in zip(axes.flat, METRIC_SPECS):
        per_series = [
            np.array([r.metrics.values.get(spec.name, math.nan) for r in results if r.prior == s], dtype=float)
            for s in series
        ]
        finite = [v[~np.isnan(v)] for v in per_series]
        every = np.concatenate(finite) if finite else np.empty(0)
        if every.size:
            lo, hi = float(every.min()), float(every.max())
            if hi - lo <= 1e-9 * max(1.0, abs(lo)):  # every clip the same: one bin around the value
                pad = max(0.1 * abs(lo), 1e-3)
                lo, hi = lo - pad, hi + pad
            edges = np.linspace(lo, hi, 21)
            for i, (label, vals) in enumerate(zip(series, finite)):
                if vals.size:
                    ax.hist(vals, bins=edges, histtype="step", color=colours[i % len(colours)], label=label)
        arrow = "↓" if spec.better == "lower" else "↑"
        ax.set_title(f"{spec.label} [{spec.unit}] {arrow}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.ticklabel_format(axis="x", useOffset=False)
    for ax in list(axes.flat)[len(METRIC_SPECS):]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=colours[i % len(colours)], label=s) for i, s in enumerate(series)]
    fig.legend(handles=handles, loc="lower right", fontsize=8, title="clips per bin")
    fig.tight_layout()
    return _save(fig, path)


def plot_joint_limits(
    an: TrajectoryAnalysis, robot: RobotModel, path: str | os.PathLike[str], title: str = ""
) -> Path:
    """Every joint's angle normalised to its URDF range (0 = lower, 1 = upper limit) over time.

    Legs and the upper body are drawn in two panels; joints that come within 1 % of a limit, or go
    beyond it, are drawn thick and named.
    """
    plt = _pyplot()
    dof = an.kin.qs[:, 7:]
    lo, hi = robot.lower, robot.upper
    span = np.where(hi - lo > 1e-9, hi - lo, 1.0)
    norm = (dof - lo) / span
    t = np.arange(dof.shape[0]) / an.kin.fps
    names = robot.joint_names
    legs = [i for i, n in enumerate(names) if any(k in n for k in ("leg", "hip", "knee", "ankle"))]
    upper = [i for i in range(len(names)) if i not in legs]
    fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for ax, idx, label in ((axes[0], legs, "legs"), (axes[1], upper, "torso, arms, head")):
        for i in idx:
            # Joints that reach within 1 % of a limit (or beyond) are drawn thick and named.
            near = bool(np.any((norm[:, i] < 0.01) | (norm[:, i] > 0.99)))
            ax.plot(t, norm[:, i], lw=1.6 if near else 0.6, alpha=1.0 if near else 0.5,
                    label=names[i] if near else None)
        ax.axhline(0.0, color="k", ls="--", lw=1)
        ax.axhline(1.0, color="k", ls="--", lw=1)
        ax.set_ylabel(f"{label}\n(q - lower) / (upper - lower)", fontsize=8)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5), title="at a limit (1 %)")
    axes[1].set_xlabel("time (s)")
    fig.suptitle(title or "joint angles against their URDF limits (dashed)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_foot_heights(
    an: TrajectoryAnalysis,
    path: str | os.PathLike[str],
    human_contacts: NDArray[np.bool_] | None = None,
    title: str = "",
) -> Path:
    """Height of each foot's lowest collision point over time, with the contact timeline below.

    Timeline rows: robot touching (lowest point < 1 cm, the metrics' rule), the trajectory's
    contacts (what the solver enforced) and the human's contacts, for each foot.
    """
    plt = _pyplot()
    t = np.arange(an.kin.num_frames) / an.kin.fps
    fig, (ax, tl) = plt.subplots(2, 1, figsize=(11, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for f, side in enumerate(("left", "right")):
        ax.plot(t, an.feet.height[:, f] * 100.0, label=f"{side} foot")
    ax.axhline(TOUCH_HEIGHT_M * 100.0, color="k", ls="--", lw=1, label="touch threshold (1 cm)")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylabel("lowest point height (cm)")
    ax.legend(fontsize=8, loc="upper right")
    rows: list[tuple[str, NDArray[np.bool_]]] = [("robot touching", an.touching)]
    if an.contacts is not an.touching:
        rows.append(("trajectory contacts", an.contacts))
    if human_contacts is not None:
        rows.append(("human contacts", np.asarray(human_contacts, bool)))
    dt = 1.0 / an.kin.fps
    labels = []
    y = 0
    for name, mask in rows:
        for f, side in enumerate(("L", "R")):
            starts = np.flatnonzero(mask[:, f])
            tl.broken_barh([(s * dt, dt) for s in starts], (y + 0.1, 0.8), color=f"C{f}")
            labels.append(f"{name} {side}")
            y += 1
    tl.set_yticks(np.arange(y) + 0.5, labels, fontsize=7)
    tl.set_ylim(0, y)
    tl.set_xlabel("time (s)")
    fig.suptitle(title or "foot height and contact timeline", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_dynamics(an: TrajectoryAnalysis, path: str | os.PathLike[str], title: str = "") -> Path:
    """The dynamic residual per frame over the contact timeline, and the joint torques against limits.

    Panels, on the dynamics check's strided (about 30 fps) frames: the residual r (body weights,
    consistent at or below the dashed line); which bodies touch (lowest point at most 1 cm high);
    the largest |torque| / effort limit over the joints, with the joints that exceed their limit
    drawn and named (worst first, at most six).
    """
    if an.dynamics is None:
        raise ValueError("the analysis has no dynamics; build it with wbr.metrics.analyse")
    dyn = an.dynamics
    plt = _pyplot()
    t = dyn.frames / an.kin.fps
    dt = 1.0 / dyn.fps
    fig, (ax, tl, tq) = plt.subplots(3, 1, figsize=(11, 8), sharex=True,
                                     gridspec_kw={"height_ratios": [2, 1, 2]})
    ok = dyn.consistent
    ax.plot(t, dyn.residual, color="0.3", lw=1)
    ax.plot(t[ok], dyn.residual[ok], "o", color="C2", ms=3, label="consistent")
    bad = dyn.evaluated & ~ok
    ax.plot(t[bad], dyn.residual[bad], "o", color="C3", ms=3, label="not consistent")
    ax.axhline(dyn.config.consistent_residual, color="k", ls="--", lw=1,
               label=f"threshold ({dyn.config.consistent_residual:g})")
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("dynamic residual (body weights)")
    share = float(np.mean(ok[dyn.evaluated])) if dyn.evaluated.any() else float("nan")
    ax.set_title(f"{share:.0%} of frames dynamically consistent", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    ever = np.flatnonzero(dyn.touching.any(axis=0))
    for row, b in enumerate(ever):
        starts = np.flatnonzero(dyn.touching[:, b])
        tl.broken_barh([(t[s] - dt / 2, dt) for s in starts], (row + 0.1, 0.8), color=f"C{row % 10}")
    tl.set_yticks(np.arange(len(ever)) + 0.5, [dyn.body_names[b] for b in ever], fontsize=7)
    tl.set_ylim(0, max(len(ever), 1))
    tl.set_ylabel("touching", fontsize=8)
    tq.plot(t, dyn.frame_torque_ratio, color="0.3", lw=1.2, label="max over joints")
    for k, over in enumerate(dyn.joints_over_limit()[:6]):
        j = dyn.joint_names.index(over.joint)
        tq.plot(t, dyn.torque_ratio[:, j], lw=0.8, color=f"C{k}",
                label=f"{over.joint} (max {over.max_ratio:.3g}, {len(over.frames)} frames)")
    tq.axhline(1.0, color="k", ls="--", lw=1, label="effort limit")
    tq.set_yscale("symlog", linthresh=0.1)
    tq.set_ylim(bottom=0.0)
    tq.set_ylabel("|torque| / effort limit")
    tq.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
    tq.set_xlabel("time (s)")
    fig.suptitle(title or "dynamic consistency, contacts and joint torques", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
