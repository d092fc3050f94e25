"""The default blueprint of a comparison trace, its camera, and the episode summary table."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from hap_gym.config.spec import EnvSpec
from hap_gym.viz.scene import legend_bounds, scene_eye

# time series in the blueprint: (entity under metrics/, title); the fallback markers share the
# planning-time plot (the viewer 0.46 has no log axis, so the series itself is log10(ms))
PLOTS = (
    ("planning_time_log10_ms", "planning time, log10(ms) (x = fallback)"),
    ("exec_time_s", "execution time per segment (s)"),
    ("max_jerk", "max jerk per segment (rad/s³)"),
)
SUMMARY_ENTITY = "summary"


def comparison_blueprint(
    roots: Sequence[str],
    spec: EnvSpec | None = None,
    n_subspaces: int = 0,
    timeline: str = "episode 0",
) -> rrb.Blueprint:
    """One 3D view per root side by side (framed on `spec`'s shelf and robot when given), under
    them the plots overlaying the roots, the events text log, the episode summary table and
    the first root's legend (`n_subspaces` subspace rings).
    Side panels start collapsed; the time panel shows `timeline`."""
    eye = None
    if spec is not None:
        pos, target = scene_eye(spec)
        eye = rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital, position=pos, look_target=target, eye_up=(0, 0, 1)
        )
    views = [
        rrb.Spatial3DView(
            origin=f"/{r}",
            name=r,
            contents=[
                "+ $origin/**",
                "- $origin/metrics/**",
                "- $origin/episode/**",
                "- $origin/legend/**",
            ],
            eye_controls=eye,
            line_grid=rrb.LineGrid3D(visible=False),
        )
        for r in roots
    ]
    plots = []
    for m, title in PLOTS:
        contents = [f"+ /{r}/metrics/{m}" for r in roots]
        if m == "planning_time_log10_ms":
            contents += [f"+ /{r}/metrics/fallback" for r in roots]
        plots.append(
            rrb.TimeSeriesView(
                name=title,
                contents=contents,
                plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftTop, visible=m == "exec_time_s"),
            )
        )
    events = rrb.TextLogView(name="events", contents=[f"+ /{r}/events" for r in roots])
    summary = rrb.TextDocumentView(name="episode summary", origin=f"/{SUMMARY_ENTITY}")
    x0, x1, y0, y1 = legend_bounds(n_subspaces)
    legend = rrb.Spatial2DView(
        name="legend: status, subspace",
        origin=f"/{roots[0]}/legend",
        visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1]),
    )
    bottom = rrb.Horizontal(
        rrb.Vertical(*plots),
        rrb.Vertical(summary, events, row_shares=[4, 3]),
        legend,
        column_shares=[5, 4, 2],
    )
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(*views), bottom, row_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline),
    )


def scene_blueprint(root: str, spec: EnvSpec, n_subspaces: int) -> rrb.Blueprint:
    """Only `root`'s 3D view, framed like the comparison's, beside its legend (for pictures of
    the scene, e.g. docs/scene.png)."""
    pos, target = scene_eye(spec)
    x0, x1, y0, y1 = legend_bounds(n_subspaces)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin=f"/{root}",
                name=f"{spec.name}: an episode's tasks and objects ({root})",
                contents=["+ $origin/**", "- $origin/metrics/**", "- $origin/legend/**"],
                eye_controls=rrb.EyeControls3D(
                    kind=rrb.Eye3DKind.Orbital, position=pos, look_target=target, eye_up=(0, 0, 1)
                ),
                line_grid=rrb.LineGrid3D(visible=False),
            ),
            rrb.Spatial2DView(
                name="legend",
                origin=f"/{root}/legend",
                visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1]),
            ),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
        rrb.TimePanel(state="hidden", timeline="episode 0"),
    )


def summary_markdown(results: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """A markdown table, one row per agent and episode: tasks done, planning and execution
    time, jerk, failures and fallbacks (from the env's episode metrics)."""
    rows = [
        "| agent | ep | done | planning (s) | exec/task (s) | max jerk (rad/s³) | failed "
        "| fallback |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for agent, eps in results.items():
        for i, m in enumerate(eps):
            jerk = [j for j in m.get("max_jerk", []) if np.isfinite(j)]
            jerk_s = f"{np.mean(jerk):.3g}" if jerk else "-"
            rows.append(
                f"| {agent} | {i} | {m['tasks_done']}/{m['tasks']} "
                f"| {m['motion_planning_time_s']:.2f} | {m['exec_time_per_task_s']:.2f} "
                f"| {jerk_s} | {m['failed_segments']} | {m['fallback_segments']} |"
            )
    return "\n".join(rows)
