"""The short summary ``wbr solve`` prints: frames, speed, worst violations measured on the result."""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path

import numpy as np

from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

log = logging.getLogger(__name__)


def summarize(traj: RobotTrajectory, robot: RobotModel, total_s: float, out: Path) -> str:
    """Human-readable summary of a solved trajectory (limits and velocities measured on the result)."""
    q = traj.dof_pos
    beyond = float(np.max(np.maximum(robot.lower - q, q - robot.upper).clip(min=0.0)))
    vel = np.abs(np.diff(q, axis=0)) * traj.fps / robot.velocity_limit
    lines = [
        f"wrote {out}",
        f"  {traj.num_frames} frames at {traj.fps:g} fps, prior {traj.prior}, robot {traj.robot}",
        f"  solve {traj.wall_time_s:.2f} s ({traj.num_frames / max(traj.wall_time_s, 1e-9):.0f} frames/s), total {total_s:.2f} s",
        f"  joint limits: worst {beyond:.2e} rad beyond; velocity: worst {float(vel.max(initial=0.0)):.3f} x limit",
    ]
    try:
        from wbr.metrics import evaluate

        m = evaluate(traj, robot)
        shown = (
            ("ground penetration", "penetration_max_m", "m"),
            ("foot slip", "slip_mean_m_s", "m/s"),
            ("self-collision depth", "self_collision_max_m", "m"),
            ("CoM outside support", "balance_frac", "of contact frames"),
            ("ZMP outside support", "zmp_frac", "of contact frames"),
        )
        parts = [f"{label} {m[key]:.3g} {unit}" for label, key, unit in shown if key in m.values]
        if parts:
            lines.append("  " + ", ".join(parts))
        if not np.isnan(m.values.get("dyn_consistent_frac", float("nan"))):
            lines.append(
                f"  dynamics: {m['dyn_consistent_frac']:.0%} of frames consistent, root speed up to "
                f"{m['root_speed_max_m_s']:.2f} m/s, CoM acceleration up to {m['com_acc_max_g']:.1f} g, "
                f"torque up to {m['torque_max_ratio']:.2f} x effort limit ({m['torque_over_frac']:.0%} of frames over)"
            )
            from wbr.metrics.dynamics import CAUSE_LABELS, CAUSE_METRICS, CAUSES

            causes = [(c, m[key]) for c, key in zip(CAUSES, CAUSE_METRICS) if m[key] > 0.0]
            if causes:
                lines.append("  inconsistent frames: " + ", ".join(f"{CAUSE_LABELS[c]} {v:.0%}" for c, v in causes))
    except Exception as exc:  # noqa: BLE001 - the summary must never fail the solve
        log.warning("summary metrics failed: %s: %s", type(exc).__name__, exc)
    if traj.relaxations:
        counts = Counter(r.constraint for r in traj.relaxations)
        notes = {
            # Not a URDF limit: the refinement's, from the problem file (kept no worse than the
            # per-frame solution where that already exceeded it).
            "acceleration_limit": f" (joint acceleration over the problem file's {robot.problem.acceleration_limit_rad_s2:g} rad/s²)",
        }
        lines.append("  relaxed: " + ", ".join(f"{c} on {n} frame(s){notes.get(c, '')}" for c, n in counts.items()))
    else:
        lines.append("  every hard constraint held on every frame")
    return "\n".join(lines)
