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
#: the jerk figures' paired bootstrap: draws, the Generator's seed, the interval's coverage
JERK_BOOTSTRAP = {"draws": 2000, "seed": 0, "interval": 0.95}
#: the jerk figures compared (over every successful move of the episodes)
JERK_FIGURES = ("mean", "median", "p95")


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


def _jerk_figures(moves: np.ndarray) -> np.ndarray:
    """(mean, median, p95) of one pool of moves' max jerk, as `runner.summarize` computes them
    (NaN for an empty pool)."""
    if moves.size == 0:
        return np.full(3, np.nan)
    return np.array([moves.mean(), *np.quantile(moves, [0.5, 0.95])])


def _episode_draws(n: int, draws: int, seed: int) -> np.ndarray:
    """(draws, n) how many times each of n episodes is drawn in each bootstrap draw (n draws
    with replacement, numpy Generator `seed`)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (draws, n)) if n else np.zeros((draws, 0), int)
    counts = np.zeros((draws, n), np.int64)
    np.add.at(counts, (np.arange(draws)[:, None], idx), 1)
    return counts


def _drawn_figures(episodes: list[np.ndarray], counts: np.ndarray) -> np.ndarray:
    """(draws, 3) `_jerk_figures` of each draw's pool, the moves of episode e repeated
    counts[:, e] times, without building the pools: the moves sorted once, each draw's
    cumulative multiplicities locate np.quantile's (linear) order statistics."""
    draws = counts.shape[0]
    sizes = np.array([len(e) for e in episodes], np.int64)
    moves = np.concatenate(episodes) if episodes else np.zeros(0)
    owner = np.repeat(np.arange(len(episodes)), sizes)
    order = np.argsort(moves, kind="stable")
    x, owner = moves[order], owner[order]
    out = np.full((draws, 3), np.nan)
    total = counts @ sizes  # each draw's pool size
    ok = total > 0
    if not ok.any():
        return out
    sums = np.array([e.sum() for e in episodes]) if episodes else np.zeros(0)
    out[ok, 0] = (counts @ sums)[ok] / total[ok]
    mult = counts[:, owner]  # (draws, moves): each sorted move's multiplicity
    cum = np.cumsum(mult, axis=1)
    rows = np.flatnonzero(ok)
    span = int(total.max()) + 1
    flat = (cum[rows] + (np.arange(rows.size) * span)[:, None]).ravel()
    for j, q in ((1, 0.5), (2, 0.95)):
        h = (total[rows] - 1) * q
        lo = np.floor(h).astype(np.int64)
        frac = h - lo
        hi = np.minimum(lo + 1, total[rows] - 1)
        base = np.arange(rows.size) * span
        i_lo = np.searchsorted(flat, lo + base, side="right") - np.arange(rows.size) * x.size
        i_hi = np.searchsorted(flat, hi + base, side="right") - np.arange(rows.size) * x.size
        out[rows, j] = x[i_lo] + frac * (x[i_hi] - x[i_lo])
    return out


def paired_jerk(
    agents: dict[str, dict[str, Any]],
    references: tuple[str, ...] | list[str],
    draws: int = JERK_BOOTSTRAP["draws"],
    seed: int = JERK_BOOTSTRAP["seed"],
    interval: float = JERK_BOOTSTRAP["interval"],
) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """Each agent's jerk figures (mean, median, p95 of the paper-measure max jerk over all its
    successful moves) against each reference's, with a paired cluster bootstrap: the episodes
    are resampled with replacement, the same draw for both agents (their moves in one episode
    are not independent, and the episodes' shared difficulty cancels), and each draw's figures
    are computed over the pooled moves of the drawn episodes. Per figure: the agent's value,
    the reference's, `difference` (agent − reference), `ratio`, the `interval`'s percentile
    bounds of the difference (`low`, `high`) and `share_le`, the share of draws in which the
    agent's figure is ≤ the reference's (draws where either pool is empty are left out). Needs
    each agent's `max_jerks` (one list of moves per episode); agents or references without them
    are skipped. Returns {agent: {reference: {figure: {...}}}}."""
    if draws < 1:
        raise ValueError(f"paired jerk: draws must be >= 1, got {draws}")
    if not 0 < interval < 1:
        raise ValueError(f"paired jerk: interval must be in (0, 1), got {interval}")
    have = {n: m["max_jerks"] for n, m in agents.items() if m.get("max_jerks") is not None}
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for name, mine in have.items():
        row: dict[str, dict[str, dict[str, float]]] = {}
        for ref in references:
            if ref == name or ref not in have:
                continue
            theirs = have[ref]
            if len(mine) != len(theirs):
                raise ValueError(
                    f"paired jerk: {name} has {len(mine)} episodes' moves, {ref} {len(theirs)}"
                )
            a_eps = [np.asarray(e, float) for e in mine]
            b_eps = [np.asarray(e, float) for e in theirs]
            a0 = _jerk_figures(np.concatenate(a_eps)) if a_eps else np.full(3, np.nan)
            b0 = _jerk_figures(np.concatenate(b_eps)) if b_eps else np.full(3, np.nan)
            counts = _episode_draws(len(a_eps), draws, seed)
            diffs = _drawn_figures(a_eps, counts) - _drawn_figures(b_eps, counts)
            ok = np.isfinite(diffs).all(axis=1)
            tail = 100 * (1 - interval) / 2
            lo, hi = (
                np.percentile(diffs[ok], [tail, 100 - tail], axis=0)
                if ok.any()
                else np.full((2, 3), np.nan)
            )
            row[ref] = {
                fig: {
                    "agent": float(a0[j]),
                    "reference": float(b0[j]),
                    "difference": float(a0[j] - b0[j]),
                    "ratio": float(a0[j] / b0[j]) if b0[j] != 0 else float("nan"),
                    "low": float(lo[j]),
                    "high": float(hi[j]),
                    "share_le": float((diffs[ok, j] <= 0).mean()) if ok.any() else float("nan"),
                }
                for j, fig in enumerate(JERK_FIGURES)
            }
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
    return head + "\n".join(rows) + "\n" + _jerk_markdown(agents, refs)


def _jerk_markdown(agents: dict[str, dict[str, Any]], refs: list[str]) -> str:
    """The jerk figures against each reference, with their paired bootstrap intervals
    (`paired_jerk`); empty when the run holds no per-episode moves (`max_jerks`, saved since
    2026-12-25)."""
    jerk = paired_jerk(agents, refs)
    refs = [r for r in refs if any(r in row for row in jerk.values())]
    if not refs:
        return ""
    b = JERK_BOOTSTRAP
    head = (
        f"\nMax jerk (paper's measure) − the reference's, over all successful moves; in brackets "
        f"the {100 * b['interval']:.0f} % interval of a paired bootstrap over episodes "
        f"({b['draws']:,} draws, seed {b['seed']}):\n\n"
        "| agent |"
        + "".join(f" {f} − {r}'s |" for r in refs for f in JERK_FIGURES)
        + "\n"
        + "| --- " * (1 + 3 * len(refs))
        + "|\n"
    )
    rows = []
    for name, row in jerk.items():
        cells = "".join(
            " – |" if r not in row else f" {_jerk_cell(row[r][f])} |"
            for r in refs
            for f in JERK_FIGURES
        )
        rows.append(f"| {name} |{cells}")
    return head + "\n".join(rows) + "\n"


def _jerk_cell(d: dict[str, float]) -> str:
    """ "+161 [−312, +640]"."""
    if not np.isfinite(d["difference"]):
        return "–"
    lo, hi = ("–" if not np.isfinite(v) else f"{v:+,.0f}" for v in (d["low"], d["high"]))
    return f"{d['difference']:+,.0f} [{lo}, {hi}]"


def _paired_cell(d: dict[str, float] | None) -> str:
    """ "+1.63 ± 0.72 (+13.3 %, 2.26 s.e.)"; "–" for the reference itself."""
    if d is None:
        return "–"
    z = "–" if not np.isfinite(d["z"]) else f"{d['z']:.2f}"
    se = "–" if not np.isfinite(d["stderr"]) else f"{d['stderr']:.2f}"
    return f"{d['mean']:+.2f} ± {se} ({d['percent']:+.1f} %, {z} s.e.)"
