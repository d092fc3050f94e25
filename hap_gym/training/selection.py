"""The selection rule that picks which trained policy ships, over saved `bench policies --json`
runs on the selection seeds (plain dicts; numpy only, no simulator). The README's rounds wrote
their rule down before each run; this module applies it, so a choice can be repeated from the
saved files with `hap-gym select`.

A candidate is *eligible* when, against the reference (the expert, HAP):
- its mean return beats the reference's by at least `min_gain_percent` (returns are negative:
  10 means R ≥ 0.9 × R_ref);
- its success rate is at least the reference's − `success_tolerance`;
- each jerk figure (the paper's measure: mean, median, p95 of the per-move max jerk) is at most
  the reference's.

Among the eligible, B is the one with the highest mean return. With `tie_stderr` = None (the
first rounds' rule) B is chosen. Otherwise the tie set is every eligible candidate whose return
differs from B's, paired over the same episodes, by at most `tie_stderr` standard errors of that
difference, and the member with the lowest *jerk score* is chosen: the mean over the jerk
figures of candidate / reference (a figure the reference has at 0 counts 1 if the candidate's is
0 too, else infinity). Ties in the score go to the higher return. So a return difference within
noise is not allowed to outrank a jerk difference, which the goals weigh alike.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

JERK_FIGURES = ("max_jerk_mean", "max_jerk_median", "max_jerk_p95")
#: the run fields that must agree between files for their rows to be compared episode by episode
RUN_FIELDS = ("env", "episodes", "tasks", "seed", "motion", "motion_settings")


@dataclass(frozen=True)
class SelectionRule:
    """The rule's settings; the defaults are rule v2 of the README's seventh round."""

    min_gain_percent: float = 10.0
    success_tolerance: float = 0.01
    tie_stderr: float | None = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.min_gain_percent):
            raise ValueError(f"min_gain_percent must be finite, got {self.min_gain_percent}")
        if not 0.0 <= self.success_tolerance <= 1.0:
            raise ValueError(f"success_tolerance must be in [0, 1], got {self.success_tolerance}")
        if self.tie_stderr is not None and not self.tie_stderr >= 0.0:
            raise ValueError(f"tie_stderr must be >= 0 or None, got {self.tie_stderr}")


def merge_runs(runs: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """One run from several `(label, bench policies result)` of the same episodes: the fields in
    `RUN_FIELDS` must agree, and an agent in two files must have the same per-episode returns
    (the runs are deterministic on a work budget, so a difference means other settings or code).
    Errors name the files and the field."""
    if not runs:
        raise ValueError("merge_runs: no runs given")
    first_label, first = runs[0]
    merged: dict[str, Any] = {k: first.get(k) for k in RUN_FIELDS}
    merged["agents"] = {}
    source: dict[str, str] = {}
    for label, run in runs:
        for k in RUN_FIELDS:
            if run.get(k) != merged[k]:
                raise ValueError(
                    f"{label}: field {k} is {run.get(k)!r}, but {first_label} has {merged[k]!r}: "
                    "the runs are not of the same episodes"
                )
        for name, row in run["agents"].items():
            if name in merged["agents"]:
                a = np.asarray(merged["agents"][name]["returns"], float)
                b = np.asarray(row["returns"], float)
                if a.shape != b.shape or not np.allclose(a, b, rtol=0.0, atol=1e-9):
                    raise ValueError(
                        f"{label}: agents.{name}.returns differ from {source[name]}'s: "
                        "the same agent on the same episodes must read the same"
                    )
                continue
            merged["agents"][name] = row
            source[name] = label
    return merged


def _jerk_ratio(candidate: float | None, reference: float | None) -> float:
    if candidate is None or reference is None:
        return float("inf")
    if reference > 0:
        return float(candidate) / float(reference)
    return 1.0 if candidate == 0 else float("inf")


def select(
    run: dict[str, Any],
    candidates: list[str],
    reference: str = "hap",
    rule: SelectionRule | None = None,
) -> dict[str, Any]:
    """Apply `rule` to `candidates` of `run` (a merged `bench policies` result). Returns the
    reference's figures, one verdict per candidate (each test, the jerk score, the paired
    difference to B, in the tie set or not), `best` (B) and `chosen` (None if none is
    eligible)."""
    rule = rule or SelectionRule()
    agents = run["agents"]
    missing = [n for n in [reference, *candidates] if n not in agents]
    if missing:
        raise ValueError(
            f"select: no agent {', '.join(missing)} in the runs (they hold {', '.join(agents)})"
        )
    if not candidates:
        raise ValueError("select: no candidates given")
    ref = agents[reference]
    r_ref = float(np.mean(ref["returns"]))
    verdicts: dict[str, dict[str, Any]] = {}
    for name in candidates:
        m = agents[name]
        r = float(np.mean(m["returns"]))
        gain = 100.0 * (r - r_ref) / abs(r_ref) if r_ref != 0 else float("nan")
        ratios = [_jerk_ratio(m.get(k), ref.get(k)) for k in JERK_FIGURES]
        tests = {
            "return": bool(gain >= rule.min_gain_percent),
            "success": bool(
                m["success_rate"] >= ref["success_rate"] - rule.success_tolerance - 1e-12
            ),
            "jerk": all(x <= 1.0 for x in ratios),
        }
        verdicts[name] = {
            "mean_return": r,
            "gain_percent": gain,
            "success_rate": float(m["success_rate"]),
            "jerk": [m.get(k) for k in JERK_FIGURES],
            "jerk_ratios": ratios,
            "jerk_score": float(np.mean(ratios)),
            "tests": tests,
            "eligible": all(tests.values()),
            "vs_best": None,
            "tie": False,
        }
    eligible = [n for n in candidates if verdicts[n]["eligible"]]
    best = max(eligible, key=lambda n: verdicts[n]["mean_return"]) if eligible else None
    chosen = best
    if best is not None:
        rb = np.asarray(agents[best]["returns"], float)
        for n in eligible:
            d = np.asarray(agents[n]["returns"], float) - rb
            se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
            verdicts[n]["vs_best"] = {"mean": float(d.mean()), "stderr": se}
            margin = 0.0 if rule.tie_stderr is None else rule.tie_stderr * se
            verdicts[n]["tie"] = bool(n == best or abs(float(d.mean())) <= margin)
        if rule.tie_stderr is not None:
            tie = [n for n in eligible if verdicts[n]["tie"]]
            chosen = min(
                tie, key=lambda n: (verdicts[n]["jerk_score"], -verdicts[n]["mean_return"])
            )
    return {
        "env": run.get("env"),
        "episodes": run.get("episodes"),
        "seed": run.get("seed"),
        "rule": asdict(rule),
        "reference": {
            "name": reference,
            "mean_return": r_ref,
            "success_rate": float(ref["success_rate"]),
            "jerk": [ref.get(k) for k in JERK_FIGURES],
        },
        "candidates": verdicts,
        "best": best,
        "chosen": chosen,
    }


def selection_markdown(result: dict[str, Any]) -> str:
    """`select`'s result as a Markdown table, one row per candidate, the choice in bold."""
    ref = result["reference"]
    j = " / ".join("–" if x is None else f"{x:,.0f}" for x in ref["jerk"])
    rule = result["rule"]
    tie = "none (highest return)" if rule["tie_stderr"] is None else f"{rule['tie_stderr']:g} s.e."
    lines = [
        f"**{result['env']}**, {result['episodes']} episodes from seed {result['seed']}; "
        f"{ref['name']}: {ref['mean_return']:.3f}, {100 * ref['success_rate']:.1f} %, jerk {j}; "
        f"rule: ≥ {rule['min_gain_percent']:g} % return, success ≥ reference − "
        f"{100 * rule['success_tolerance']:g} pt, jerk ≤ reference's, tie margin {tie}",
        "",
        "| candidate | return (vs reference) | success | jerk (mean / median / p95) | jerk score "
        "| eligible | − best, paired (± s.e.) | tie |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, v in result["candidates"].items():
        jerk = " / ".join("–" if x is None else f"{x:,.0f}" for x in v["jerk"])
        failed = [k for k, ok in v["tests"].items() if not ok]
        elig = "yes" if v["eligible"] else f"no ({', '.join(failed)})"
        vb = v["vs_best"]
        diff = "–" if vb is None else f"{vb['mean']:+.3f} ± {vb['stderr']:.3f}"
        label = f"**{name}**" if name == result["chosen"] else name
        lines.append(
            f"| {label} | {v['mean_return']:.3f} ({v['gain_percent']:+.1f} %) | "
            f"{100 * v['success_rate']:.1f} % | {jerk} | {v['jerk_score']:.3f} | {elig} | "
            f"{diff} | {'yes' if v['tie'] else '–'} |"
        )
    lines.append("")
    lines.append(f"chosen: {result['chosen'] or 'none (no candidate is eligible)'}")
    return "\n".join(lines) + "\n"
