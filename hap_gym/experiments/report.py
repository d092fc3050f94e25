"""`hap-gym report DIR`: the paper's figures and tables regenerated from a sweep's rows.

From `DIR/rows/*.json` (or `DIR/rows.parquet`) it writes `DIR/report/`:
- `times.png`: motion planning time per episode, execution time per task and sequencing time
  against the task count, per method, mean with ±1 std band (the paper's Fig. 5 Sawyer, Fig. 6
  UR5);
- `success.png`: box plots of the planning success rate per trial (Fig. 7);
- `jerk.png`: max jerk per trajectory, both measures, per method (Tables I-II as boxes);
- `report.md`: Tables I-II (max jerk mean ± std over successful trajectories, in the paper's
  measure and TOPP-RA's), the subspaces used per trial, the HAP / baseline ratios the abstract
  claims, the paper's orderings checked one by one, and where HAP's jerk comes from (by seed,
  by path source, by subspace). The paper's numbers are quoted beside ours (its figures are
  plots only: their values are read from the text, not from the images).
Only rows with status ok enter the metrics; failed trials are counted and listed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

LABELS = {
    "hap": "HAP",
    "hap-noprior": "HAP-no-prior",
    "robotsp": "RoboTSP",
    "cluster-rtsp": "Cluster-RTSP",
    "greedy": "greedy",
    "random": "random",
}
BASELINES = ("robotsp", "cluster-rtsp")
# Tables I and II (rad/s³, mean ± std over successful trajectories)
PAPER_JERK = {
    "bookshelf-sawyer": {
        "hap": (501.00, 203.56),
        "hap-noprior": (1415.43, 820.88),
        "cluster-rtsp": (2607.88, 2130.33),
        "robotsp": (2390.36, 1269.95),
    },
    "bookshelf-ur5": {
        "hap": (1743.73, 649.29),
        "hap-noprior": (4048.48, 2378.24),
        "cluster-rtsp": (5651.06, 4776.34),
        "robotsp": (3615.76, 2664.09),
    },
    "bookshelf-ur5-mobile": {"hap": (1968.07, 772.99)},  # HAP-mobile, Table II
}
PAPER_SUBSPACES = {"bookshelf-ur5": 1.9, "bookshelf-ur5-mobile": 2.45}
PAPER_FIGURE = {"bookshelf-sawyer": "Fig. 5 / Table I", "bookshelf-ur5": "Fig. 6 / Table II",
                "bookshelf-ur5-mobile": "Table II (HAP-mobile)"}  # fmt: skip


def label(agent: str, env: str) -> str:
    """The paper's name of a method (HAP on the mobile UR5 is HAP-mobile)."""
    if agent == "hap" and env.endswith("mobile"):
        return "HAP-mobile"
    return LABELS.get(agent, agent)


def load(out: Path) -> list[dict[str, Any]]:
    """The sweep's rows: rows/*.json if present (the live state), else rows.parquet."""
    out = Path(out)
    if (out / "rows").is_dir() and any((out / "rows").glob("*.json")):
        from hap_gym.experiments.store import load_rows

        return load_rows(out)
    pq_path = out / "rows.parquet"
    if not pq_path.exists():
        raise ValueError(f"{out}: no rows (rows/*.json or rows.parquet)")
    import pyarrow.parquet as pq

    return pq.read_table(pq_path).to_pylist()


def _segments(r: dict[str, Any]) -> list[dict[str, Any]]:
    s = r.get("segments_json")
    return json.loads(s) if isinstance(s, str) else list(s or [])


SUMMARY_FIELDS = (
    "success_rate",
    "max_jerk_mean",
    "max_jerk_std",
    "max_jerk_median",
    "max_jerk_p95",
    "max_jerk_toppra_mean",
    "max_jerk_toppra_std",
    "max_jerk_toppra_median",
    "max_jerk_toppra_p95",
    "motion_planning_time_s",
    "exec_time_per_task_s",
    "exec_time_vmax_per_task_s",
    "sequencing_time_s",
    "subspaces_used",
)


def summary_table(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per agent over its ok rows (`runner.summarize` of the rows): jerk (both measures) over
    all successful trajectories, and per-episode means of the time and success metrics; NaN
    where an agent has no ok row or no trajectory."""
    from hap_gym.runner import summarize

    out: dict[str, dict[str, Any]] = {}
    for a in agent_order(rows):
        ok = [r for r in rows if r["agent"] == a and r["status"] == "ok"]
        s = summarize(ok) if ok else {}
        m: dict[str, Any] = {
            "trials": len(ok),
            "failed_trials": sum(r["agent"] == a and r["status"] != "ok" for r in rows),
            "trajectories": sum(len(r["max_jerk"]) for r in ok),
        }
        for k in SUMMARY_FIELDS:
            v = s.get(k)
            m[k] = float("nan") if v is None else v
        out[a] = m
    return out


def agent_order(rows: list[dict[str, Any]]) -> list[str]:
    """The sweep's agents, the paper's methods first (HAP, HAP-no-prior, RoboTSP, Cluster-RTSP)."""
    seen = list(dict.fromkeys(r["agent"] for r in rows))
    return sorted(seen, key=lambda a: (list(LABELS).index(a) if a in LABELS else len(LABELS), a))


def _color(a: str) -> str:
    return f"C{list(LABELS).index(a)}" if a in LABELS else "C9"


def per_count(rows: list[dict[str, Any]], key: str) -> dict[str, dict[int, list[float]]]:
    """agent -> task count -> values of `key` over ok trials (agents in `agent_order`)."""
    out: dict[str, dict[int, list[float]]] = {a: {} for a in agent_order(rows)}
    for r in rows:
        if r["status"] == "ok":
            out.setdefault(r["agent"], {}).setdefault(int(r["tasks"]), []).append(float(r[key]))
    return out


def _plot_times(rows, env: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [
        ("motion_planning_time_s", "(a) motion planning time / episode (s)"),
        ("exec_time_vmax_per_task_s", "(b) execution time / task (s), at max joint velocity"),
        ("sequencing_time_s", "(c) sequencing time (s)"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, (k, title) in zip(axes, keys, strict=True):
        for a, by in per_count(rows, k).items():
            n = sorted(by)
            mean = np.array([np.mean(by[x]) for x in n])
            std = np.array([np.std(by[x]) for x in n])
            ax.plot(n, mean, "o-", label=label(a, env), color=_color(a))
            ax.fill_between(n, mean - std, mean + std, color=_color(a), alpha=0.15)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("number of tasks")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"{env}: time benchmarks (mean ± 1 std over trials; paper {PAPER_FIGURE.get(env, '')})"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_success(rows, env: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = per_count(rows, "planning_success_rate")
    agents = list(by)
    counts = sorted({n for a in agents for n in by[a]})
    fig, ax = plt.subplots(figsize=(12, 4.2))
    width = 0.8 / max(1, len(agents))
    for i, a in enumerate(agents):
        pos = [c + (i - (len(agents) - 1) / 2) * width * 5 for c in counts]
        data = [np.array(by[a].get(c, [np.nan])) * 100 for c in counts]
        bp = ax.boxplot(data, positions=pos, widths=width * 4.5, patch_artist=True,
                        showmeans=True, manage_ticks=False)  # fmt: skip
        color = _color(a)
        for b in bp["boxes"]:
            b.set_facecolor(color)
            b.set_alpha(0.5)
        bp["boxes"][0].set_label(label(a, env))
    ax.set_xticks(counts)
    ax.set_xlabel("number of tasks")
    ax.set_ylabel("planning success per trial (%)")
    ax.set_title(f"{env}: planning success (Fig. 7; orange lines medians, green triangles means)")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_jerk(rows, env: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = agent_order(rows)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, k, title in ((axes[0], "max_jerk", "paper's measure (max-velocity law, waypoints)"),
                         (axes[1], "max_jerk_toppra", "TOPP-RA at 250 Hz")):  # fmt: skip
        data = [[j for r in rows if r["agent"] == a and r["status"] == "ok" for j in r[k]]
                for a in agents]  # fmt: skip
        data = [d if d else [np.nan] for d in data]
        ax.boxplot(data, showmeans=True, showfliers=False)
        ax.set_xticks(range(1, len(agents) + 1), [label(a, env) for a in agents], fontsize=8)
        paper = [(i, PAPER_JERK[env][a][0]) for i, a in enumerate(agents, 1)
                 if k == "max_jerk" and a in PAPER_JERK.get(env, {})]  # fmt: skip
        if paper:
            ax.plot(*zip(*paper, strict=True), "r*", ms=10, label="the paper's mean")
            ax.legend(fontsize=8)
        ax.set_title(f"max jerk per trajectory, {title}", fontsize=10)
        ax.set_ylabel("rad/s³")
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"{env}: max trajectory jerk (boxes without outliers; means as triangles)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _f(x: float, d: int = 0) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x:,.{d}f}"


def _jerk_breakdown(rows, agent: str, by: str) -> list[tuple[str, int, float, float]]:
    """(group, trajectories, mean, median) of the paper's jerk over the agent's successful
    segments, grouped by a segment field."""
    groups: dict[str, list[float]] = {}
    for r in rows:
        if r["agent"] != agent or r["status"] != "ok":
            continue
        for s in _segments(r):
            if s["success"]:
                g = _duration_bin(s["exec_time_vmax_s"]) if by == "duration" else str(s.get(by))
                groups.setdefault(g, []).append(float(s["max_jerk"]))
    out = [(g, len(v), float(np.mean(v)), float(np.median(v))) for g, v in groups.items()]
    if by in ("duration", "subspace"):
        return sorted(out, key=lambda t: int(t[0]) if by == "subspace" else t[0])
    return sorted(out, key=lambda t: -t[1])


def _median(x: list[float]) -> float:
    return float(np.median(x)) if x else float("nan")


def _duration_bin(t: float) -> str:
    lo = 0.0
    for hi in (0.1, 0.2, 0.4):
        if t < hi:
            return f"{lo:.1f}-{hi:.1f} s"
        lo = hi
    return "≥ 0.4 s"


def _seed_stats(rows, agent: str) -> dict[str, Any]:
    segs = [s for r in rows if r["agent"] == agent and r["status"] == "ok" for s in _segments(r)]
    task = [s for s in segs if s["task"] >= 0]
    agent_seeded = [s for s in segs if s.get("seed_kind") == "agent"]
    return {
        "segments": len(segs),
        "task_segments": len(task),
        "task_segments_agent_seed": sum(s.get("seed_kind") == "agent" for s in task),
        "agent_seeded": len(agent_seeded),
        "seed_valid": sum(bool(s.get("seed_valid")) for s in agent_seeded),
        "seeded_optimizer_ok": sum(bool(s["optimizer_success"]) for s in agent_seeded),
        "seeded_fallback": sum(bool(s["fallback_used"]) for s in agent_seeded),
        "straight_valid": sum(bool(s.get("straight_valid")) for s in agent_seeded),
        "seed_valid_straight_valid": sum(
            bool(s.get("straight_valid")) and bool(s.get("seed_valid")) for s in agent_seeded
        ),
        "jerk_seeded_straight_free": _median(
            [s["max_jerk"] for s in agent_seeded if s["success"] and s.get("straight_valid")]
        ),
        "jerk_seeded_straight_blocked": _median(
            [
                s["max_jerk"]
                for s in agent_seeded
                if s["success"] and s.get("straight_valid") is False
            ]
        ),
        "seed_jerk_median": float(np.median([s["seed_max_jerk"] for s in agent_seeded]))
        if agent_seeded else float("nan"),
    }  # fmt: skip


def write_report(out: Path) -> Path:
    """Write DIR/report/{times,success,jerk}.png and report.md; returns the Markdown path."""
    out = Path(out)
    rows = load(out)
    if not rows:
        raise ValueError(f"{out}: the sweep has no rows yet")
    env = rows[0]["env"]
    rep = out / "report"
    rep.mkdir(exist_ok=True)
    _plot_times(rows, env, rep / "times.png")
    _plot_success(rows, env, rep / "success.png")
    _plot_jerk(rows, env, rep / "jerk.png")
    tab = summary_table(rows)
    settings = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").exists() else {}
    counts = sorted({int(r["tasks"]) for r in rows})
    per_setting: dict[tuple[str, int], int] = {}
    for r in rows:
        per_setting[(r["agent"], int(r["tasks"]))] = (
            per_setting.get((r["agent"], int(r["tasks"])), 0) + 1
        )
    lo, hi = min(per_setting.values()), max(per_setting.values())
    trials = f"{lo}" if lo == hi else f"{lo}-{hi}"
    L: list[str] = []
    L.append(f"# {env}: the paper's experiment ({PAPER_FIGURE.get(env, '')})\n")
    runs = settings.get("runs", [])
    wall = sum(r.get("wall_time_s", 0.0) for r in runs)
    stopped = sum(r.get("finished") is False for r in runs)  # older records have no "finished"
    refs = [
        r.get(k) for r in runs for k in ("machine_reference_s_start", "machine_reference_s_end")
    ]
    refs = [x for x in refs if x]
    L.append(
        f"{len(rows)} rows: agents {', '.join(label(a, env) for a in tab)}; task counts "
        f"{', '.join(map(str, counts))}; {trials} trials per setting (the paper: 50); "
        f"motion `{rows[0]['motion']}`; sweep seed {rows[0]['sweep_seed']}. Wall time of the "
        f"runs: {wall / 60:.1f} min over {len(runs)} run(s)"
        + (f" ({stopped} stopped before the end)" if stopped else "")
        + (f", workers {', '.join(str(r['workers']) for r in runs if r.get('workers'))}")
        + (f"; machine_reference_s {min(refs):.3f}-{max(refs):.3f}" if refs else "")
        + ".\n"
    )  # fmt: skip
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        L.append(f"**{len(failed)} failed trial(s)** (not in the metrics):\n")
        for r in failed[:10]:
            L.append(f"- {label(r['agent'], env)}, {r['tasks']} tasks, trial {r['trial']}: "
                     f"`{r['error'].split(' | ')[0][:160]}`")  # fmt: skip
        L.append("")
    L.append("![times](times.png)\n\n![success](success.png)\n\n![jerk](jerk.png)\n")
    L.append(
        "## Max trajectory jerk (Tables I-II), rad/s³, over successful trajectories: mean ± std, "
        "median, 95th percentile\n"
    )
    L.append(
        "| method | trajectories | paper's measure: mean ± std | median | p95 | the paper | "
        "TOPP-RA 250 Hz: mean ± std | median | p95 |"
    )
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for a, m in tab.items():
        p = PAPER_JERK.get(env, {}).get(a)
        L.append(
            f"| {label(a, env)} | {m['trajectories']} | {_f(m['max_jerk_mean'])} ± "
            f"{_f(m['max_jerk_std'])} | {_f(m['max_jerk_median'])} | {_f(m['max_jerk_p95'])} | "
            f"{f'{p[0]:,.0f} ± {p[1]:,.0f}' if p else '–'} | "
            f"{_f(m['max_jerk_toppra_mean'])} ± {_f(m['max_jerk_toppra_std'])} | "
            f"{_f(m['max_jerk_toppra_median'])} | {_f(m['max_jerk_toppra_p95'])} |"
        )
    L.append("")
    L.append("## Per method, mean over trials\n")
    L.append("| method | trials (failed) | planning success | motion planning time / episode (s) | "
             "exec time / task at vmax (s) | exec time / task TOPP-RA (s) | sequencing time (s) | "
             "subspaces used |")  # fmt: skip
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for a, m in tab.items():
        L.append(
            f"| {label(a, env)} | {m['trials']} ({m['failed_trials']}) | "
            f"{_f(100 * m['success_rate'], 1)} % | {_f(m['motion_planning_time_s'], 2)} | "
            f"{_f(m['exec_time_vmax_per_task_s'], 3)} | {_f(m['exec_time_per_task_s'], 3)} | "
            f"{_f(m['sequencing_time_s'], 3)} | "
            f"{_f(m['subspaces_used'], 2) if a.startswith('hap') else '–'} |"
        )
    if "hap" in tab and env in PAPER_SUBSPACES:
        used = tab["hap"]["subspaces_used"]
        L.append(f"\nSubspaces used per trial by {label('hap', env)}: {used:.2f} "
                 f"(the paper: {PAPER_SUBSPACES[env]}).")  # fmt: skip
    L.append("")
    L += _orderings(rows, tab, env, counts)
    L += _where_jerk(rows, tab, env)
    md = rep / "report.md"
    md.write_text("\n".join(L) + "\n")
    return md


def _orderings(rows, tab, env: str, counts: list[int]) -> list[str]:
    L = ["## The paper's claims, checked from the rows\n"]
    if "hap" not in tab:
        return L + ["(no HAP rows)\n"]
    succ = per_count(rows, "planning_success_rate")
    plan = per_count(rows, "motion_planning_time_s")
    hap = label("hap", env)
    L.append(
        "(motion planning time: the paper reports up to 3× for RoboTSP, 2× for Cluster-RTSP)\n"
    )
    L.append("| check | per task count (" + ", ".join(map(str, counts)) + ") | holds |")
    L.append("| --- | --- | --- |")
    others = [x for x in tab if x != "hap"]

    def success(h: float, o: float) -> tuple[str, bool]:
        return f"{100 * h:.0f}/{100 * o:.0f}", h >= o

    def time_ratio(h: float, o: float) -> tuple[str, bool]:
        r = o / h if h > 0 else float("inf")
        return f"{r:.2f}×", r > 1

    for series, check, title in (
        (succ, success, "success {hap} ≥ {b} (%)"),
        (plan, time_ratio, "motion planning time, {b} / {hap}"),
    ):
        for b in others:
            vals, ok = [], True
            for n in counts:
                h, o = series["hap"].get(n), series.get(b, {}).get(n)
                if h is None or o is None:
                    vals.append("–")
                    continue
                text, holds = check(float(np.mean(h)), float(np.mean(o)))
                vals.append(text)
                ok &= holds
            name = title.format(hap=hap, b=label(b, env))
            L.append(f"| {name} | {', '.join(vals)} | {_holds(ok, b)} |")
    L.append("")
    L.append(
        "| jerk ratio, method / HAP (paper's measure; abstract: up to 5×) | ours | the paper |"
    )
    L.append("| --- | --- | --- |")
    pj = PAPER_JERK.get(env, {})
    for b in [x for x in tab if x != "hap"]:
        r = tab[b]["max_jerk_mean"] / tab["hap"]["max_jerk_mean"]
        rt = tab[b]["max_jerk_toppra_mean"] / tab["hap"]["max_jerk_toppra_mean"]
        p = f"{pj[b][0] / pj['hap'][0]:.2f}×" if b in pj and "hap" in pj else "–"
        L.append(f"| {label(b, env)} / {hap} | {r:.2f}× (TOPP-RA: {rt:.2f}×) | {p} |")
    if any(b in tab for b in BASELINES):
        for stat in ("mean", "p95"):
            j = {a: tab[a][f"max_jerk_{stat}"] for a in tab}
            base = [j[b] for b in BASELINES if b in j and j[b] is not None]
            chain = [j["hap"]] + ([j["hap-noprior"]] if "hap-noprior" in j else []) + [min(base)]
            holds = all(x <= y for x, y in zip(chain[:-1], chain[1:], strict=True))
            noprior = f"HAP-no-prior {_f(j['hap-noprior'])} ≤ " if "hap-noprior" in j else ""
            L.append(
                f"\nThe paper's jerk ordering, {stat} (paper's measure): {hap} {_f(j['hap'])} ≤ "
                f"{noprior}min(baselines) {_f(min(base))}: {'yes' if holds else '**no**'}; "
                f"{hap} / best baseline {j['hap'] / min(base):.2f} (the goal ≤ 0.5; the paper "
                f"0.48 against RoboTSP)."
            )
        t = {a: tab[a]["exec_time_vmax_per_task_s"] for a in tab}
        best = min(t[b] for b in BASELINES if b in t)
        L.append(
            f"\nExecution time per task at vmax: {hap} {_f(t['hap'], 3)} s against the best "
            f"baseline's {_f(best, 3)} s: {'at most' if t['hap'] <= best else '**above**'}."
        )
    return L + [""]


def _holds(ok: bool, agent: str) -> str:
    """A claim about the baselines must hold; against HAP-no-prior it is shown, not claimed."""
    if agent not in BASELINES:
        return "yes" if ok else "no (not claimed)"
    return "yes" if ok else "**no**"


def _where_jerk(rows, tab, env: str) -> list[str]:
    L = ["## Where the jerk comes from\n"]
    for a in [x for x in ("hap", "hap-noprior") if x in tab]:
        s = _seed_stats(rows, a)
        if not s["agent_seeded"]:
            L.append(f"**{label(a, env)}**: {s['segments']} segments, none with an agent's seed.\n")
            continue
        L.append(
            f"**{label(a, env)}**: {s['segments']} segments, {s['task_segments']} to tasks; "
            f"{s['task_segments_agent_seed']} task segments carry the agent's seed (roadmap), "
            f"{s['agent_seeded']} segments in all; of those the seed was collision-free as given "
            f"in {s['seed_valid']}, the optimiser succeeded from it in {s['seeded_optimizer_ok']}, "
            f"the fallback ran in {s['seeded_fallback']}; the seeds' own max jerk (paper's "
            f"measure) median {_f(s['seed_jerk_median'])}. The straight line was collision-free "
            f"in {s['straight_valid']} of the seeded segments; median jerk of seeded segments "
            f"where it was free {_f(s['jerk_seeded_straight_free'])}, where it was blocked "
            f"{_f(s['jerk_seeded_straight_blocked'])}.\n"
        )
    groups = (
        (
            "duration",
            "move duration at max joint velocity (the law's time scale: jerk ∝ 1/T³ for one shape)",
        ),
        ("seed_kind", "seed (agent = roadmap path, return = the way back home, none = straight)"),
        ("source", "path source"),
        ("subspace", "HAP subspace of the task (-1: home or outside every subspace)"),
    )
    for by, title in groups:
        L.append(f"Paper's-measure jerk by {title}: trajectories, mean, median\n")
        L.append("| method | " + " | ".join(["group", "n", "mean", "median"]) + " |")
        L.append("| --- | --- | --- | --- | --- |")
        for a in tab:
            for g, n, mean, med in _jerk_breakdown(rows, a, by):
                L.append(f"| {label(a, env)} | {g} | {n} | {_f(mean)} | {_f(med)} |")
        L.append("")
    return L
