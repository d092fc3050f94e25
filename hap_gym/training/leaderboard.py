"""The leaderboard's arithmetic and table over `bench policies` results (plain dicts, as its
JSON holds them): paired differences against reference agents and the Markdown table. No
simulator import, so `hap-gym bench policies --load FILE --markdown` renders a saved run at
once."""

from __future__ import annotations

from typing import Any

import numpy as np

#: the normalised score's references (D4RL's convention): 0 = random, 100 = the expert (HAP)
SCORE_REFERENCES = ("random", "hap")
#: the agents every other agent is compared with, episode by episode, by default
PAIRED_REFERENCES = ("hap",)


def paired_differences(
    agents: dict[str, dict[str, Any]], references: tuple[str, ...] | list[str]
) -> dict[str, dict[str, dict[str, float]]]:
    """Each agent's return against each reference's, paired over the same episodes (seeds):
    `mean` of R_agent − R_ref per episode, its `stderr` (sample std / √n), `z` = mean / stderr
    (how many standard errors; NaN when every difference is equal, e.g. an agent against
    itself) and `percent`, 100 × (mean R_agent − mean R_ref) / |mean R_ref| (returns are
    negative: 10 means R_agent = 0.9 × R_ref). Pairing removes the episodes' shared difficulty,
    so the standard error is much smaller than the unpaired ones' sum. References not among the
    agents are skipped. Returns {agent: {reference: {...}}}; a reference is not compared with
    itself."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, m in agents.items():
        row: dict[str, dict[str, float]] = {}
        for ref in references:
            if ref == name or ref not in agents:
                continue
            a, b = np.asarray(m["returns"], float), np.asarray(agents[ref]["returns"], float)
            if a.shape != b.shape:
                raise ValueError(
                    f"paired differences: {name} has {a.size} episode returns, {ref} {b.size}"
                )
            d = a - b
            se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
            mean = float(d.mean())
            z = mean / se if se > 0 else float("nan")
            ref_mean = float(b.mean())
            pct = 100.0 * mean / abs(ref_mean) if ref_mean != 0 else float("nan")
            row[ref] = {"mean": mean, "stderr": se, "z": z, "percent": pct}
        out[name] = row
    return out


def policies_markdown(
    result: dict[str, Any], paired: tuple[str, ...] | list[str] | None = None
) -> str:
    """`bench_policies`' result as the leaderboard's Markdown table of one env; its heading names
    the run's `motion_settings` (e.g. BIT* on a work budget), which the figures depend on. One
    column per `paired` reference (default: the result's `paired_references`, else HAP): each
    agent's return against it, paired over the episodes, ± its standard error, with the
    percentage and the number of standard errors; computed from the per-episode `returns`, so a
    result saved before the paired figures existed renders the same."""
    settings = result.get("motion_settings") or {}
    given = "".join(f", {k}={v}" for k, v in sorted(settings.items()))
    agents = result["agents"]
    refs = list(result.get("paired_references", PAIRED_REFERENCES) if paired is None else paired)
    refs = [r for r in refs if r in agents]
    diffs = paired_differences(agents, refs)
    head = (
        f"**{result['env']}**, {result['tasks']} tasks, {result['motion']} mode{given}, "
        f"{result['episodes']} episodes on seeds {result['seed']}.."
        f"{result['seed'] + result['episodes'] - 1}\n\n"
        "| agent | return (± s.e.) | success | exec time / task | max jerk, paper's measure "
        "(mean / median / p95) | normalised score (± s.e.) |"
        + "".join(f" return − {r}'s, paired (± s.e.) |" for r in refs)
        + "\n"
        + "| --- " * (6 + len(refs))
        + "|\n"
    )
    rows = []
    for name, m in agents.items():
        jerk = "/".join(
            "–" if m[k] is None else f"{m[k]:,.0f}"
            for k in ("max_jerk_mean", "max_jerk_median", "max_jerk_p95")
        )
        score = (
            f"{m['normalised_score']:.1f} ± {m['stderr_normalised_score']:.1f}"
            if "normalised_score" in m
            else "–"
        )
        cells = "".join(f" {_paired_cell(diffs[name].get(r))} |" for r in refs)
        rows.append(
            f"| {name} | {m['mean_return']:.2f} ± {m['stderr_return']:.2f} | "
            f"{100 * m['success_rate']:.1f} % | {m['exec_time_per_task_s']:.3f} s | {jerk} | "
            f"{score} |{cells}"
        )
    return head + "\n".join(rows) + "\n"


def _paired_cell(d: dict[str, float] | None) -> str:
    """ "+1.63 ± 0.72 (+13.3 %, 2.26 s.e.)"; "–" for the reference itself."""
    if d is None:
        return "–"
    z = "–" if not np.isfinite(d["z"]) else f"{d['z']:.2f}"
    se = "–" if not np.isfinite(d["stderr"]) else f"{d['stderr']:.2f}"
    return f"{d['mean']:+.2f} ± {se} ({d['percent']:+.1f} %, {z} s.e.)"
