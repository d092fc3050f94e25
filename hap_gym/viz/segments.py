"""One segment in a trace: its seed, executed path and failure marker (drawn at the current
time), and the step's scalars and event text, from what the env reported."""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from hap_gym.viz.scene import LABEL_OFFSET
from hap_gym.viz.style import FAILURE_COLOR, PATH_COLOR, SEED_COLOR

CAUSE_TEXT_COLOR = (255, 235, 235)


def densify(waypoints: np.ndarray, per_edge: int = 12) -> np.ndarray:
    """The C-space polyline through `waypoints` with `per_edge` points per edge (its tool path
    is then drawn as the robot would follow the straight joint-space lines)."""
    w = np.asarray(waypoints, dtype=float)
    k = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    dense = w[:-1, None] + (w[1:] - w[:-1])[:, None] * k[None, :, None]
    return np.vstack([dense.reshape(-1, w.shape[1]), w[-1:]])


def failure_cause(seg: dict[str, Any]) -> str:
    """The cause the env gives a failed segment (`info["segment"]["failure"]`)."""
    return str(seg.get("failure") or "unknown cause")


def log_segment(
    rec: rr.RecordingStream,
    base: str,
    seed_xyz: np.ndarray,
    seed_label: str,
    path_xyz: np.ndarray | None,
    failure: str | None,
) -> list[str]:
    """Draw a segment under entity `base` (`.../segments/<i>`): its seed's tool path (red and
    thick when it failed), the executed path if any, and for a failure (`failure`: its text)
    a red marker at the seed's end plus the text under it. Returns the entities drawn."""
    ok = failure is None
    rec.log(
        f"{base}/seed",
        rr.LineStrips3D(
            [seed_xyz],
            radii=0.002 if ok else 0.005,
            colors=[SEED_COLOR if ok else FAILURE_COLOR],
            labels=[seed_label if ok else f"{seed_label}, {failure}"],
            show_labels=False,
        ),
    )
    drawn = [f"{base}/seed"]
    if path_xyz is not None:
        rec.log(f"{base}/path", rr.LineStrips3D([path_xyz], radii=0.004, colors=[PATH_COLOR]))
        drawn.append(f"{base}/path")
    if failure is not None:
        end = seed_xyz[-1]
        rec.log(  # the marker; its label is its hover text
            f"{base}/failure",
            rr.Points3D(
                [end], radii=0.03, colors=[FAILURE_COLOR], labels=[failure], show_labels=False
            ),
        )
        rec.log(  # the cause in light text under the marker (`hide_cause` after the hold)
            f"{base}/cause",
            rr.Points3D(
                [end - LABEL_OFFSET],
                radii=0.001,
                colors=[CAUSE_TEXT_COLOR],
                labels=[failure],
                show_labels=True,
            ),
        )
        drawn += [f"{base}/failure", f"{base}/cause"]
    return drawn


def hide_cause(rec: rr.RecordingStream, base: str) -> None:
    """From the current time on, the failure marker of segment `base` stays unlabelled."""
    rec.log(f"{base}/cause", rr.Points3D.from_fields(show_labels=False))


def step_values(seg: dict[str, Any], reward: float) -> dict[str, float]:
    """The per-step scalars of `trace.STEP_METRICS` from the env's segment info."""
    planning_ms = float(seg["planning_time_s"]) * 1e3
    return {
        "reward": float(reward),
        "exec_time_s": float(seg["exec_time_s"]),
        "max_jerk": float(seg["max_jerk"]),
        "planning_time_s": float(seg["planning_time_s"]),
        "planning_time_log10_ms": float(np.log10(max(planning_ms, 1e-3))),
        "optimizer_time_s": float(seg["optimizer_time_s"]),
        "fallback_time_s": float(seg["fallback_time_s"]),
        "fallback_used": float(seg["fallback_used"]),
        "success": float(seg["success"]),
        "path_length": float(seg["path_length"]),
    }


def step_event(head: str, seg: dict[str, Any]) -> tuple[str, str]:
    """(text, level) of a step's event line: execution and planning time, or the cause."""
    planning_ms = float(seg["planning_time_s"]) * 1e3
    if seg["success"]:
        text = f"{head} ok, exec {seg['exec_time_s']:.3f} s, planning {planning_ms:.1f} ms"
        return text + (", fallback" if seg["fallback_used"] else ""), "INFO"
    return f"{head} FAILED: {failure_cause(seg)} (planning {planning_ms:.1f} ms)", "WARN"
