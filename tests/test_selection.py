"""The selection rule (`training.selection`, `hap-gym select`): by-hand verdicts, the tie margin,
merging runs, the errors, and the sixth round's recorded choice repeated from its saved files."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from hap_gym.training.selection import SelectionRule, merge_runs, select, selection_markdown

DOCS = Path(__file__).resolve().parent.parent / "docs" / "bench"


def _agent(returns, success=1.0, jerk=(100.0, 10.0, 500.0)):
    return {
        "returns": list(map(float, returns)),
        "mean_return": float(np.mean(returns)),
        "success_rate": success,
        "max_jerk_mean": jerk[0],
        "max_jerk_median": jerk[1],
        "max_jerk_p95": jerk[2],
    }


def _run(agents, seed=6_000_000):
    return {
        "env": "bookshelf-ur5", "episodes": 4, "tasks": 10, "seed": seed, "motion": "full",
        "motion_settings": {"fallback_max_checks": 200000}, "agents": agents,
    }  # fmt: skip


HAP = [-10.0, -12.0, -11.0, -13.0]  # mean −11.5: 10 % gain needs ≥ −10.35


def _candidates():
    return {
        "hap": _agent(HAP, 0.97),
        # +15.2 %, jerk under HAP's on all three: eligible, the highest return (B)
        "a": _agent([-8.5, -10.2, -9.4, -10.9], 0.99, (90.0, 9.0, 450.0)),
        # +13.0 %, lower jerk; its paired difference to a is −0.25 ± 0.37: inside 1 s.e.
        "b": _agent([-9.5, -9.7, -9.3, -11.5], 0.98, (50.0, 5.0, 300.0)),
        # the highest return of all, but its median jerk is above HAP's: not eligible
        "c": _agent([-7.0, -8.0, -7.5, -9.0], 1.0, (90.0, 11.0, 450.0)),
        # +13.0 %, low jerk, success 2 points under HAP's: not eligible
        "d": _agent([-9.5, -9.7, -9.3, -11.5], 0.95, (10.0, 1.0, 50.0)),
        # +8.7 %: under the 10 % gain
        "e": _agent([-9.5, -11.0, -10.0, -11.5], 1.0, (10.0, 1.0, 50.0)),
    }


def test_rule_by_hand():
    out = select(_run(_candidates()), ["a", "b", "c", "d", "e"])
    v = out["candidates"]
    assert out["reference"]["mean_return"] == pytest.approx(-11.5)
    assert v["a"]["gain_percent"] == pytest.approx(100 * (-9.75 + 11.5) / 11.5)
    assert v["a"]["eligible"] and v["b"]["eligible"]
    assert v["c"]["tests"] == {"return": True, "success": True, "jerk": False}
    assert v["d"]["tests"] == {"return": True, "success": False, "jerk": True}
    assert v["e"]["tests"] == {"return": False, "success": True, "jerk": True}
    assert out["best"] == "a"
    d = np.array([-9.5, -9.7, -9.3, -11.5]) - np.array([-8.5, -10.2, -9.4, -10.9])
    assert v["b"]["vs_best"]["mean"] == pytest.approx(d.mean())
    assert v["b"]["vs_best"]["stderr"] == pytest.approx(d.std(ddof=1) / 2)
    assert v["b"]["tie"] and v["a"]["tie"]
    assert v["a"]["jerk_score"] == pytest.approx(np.mean([0.9, 0.9, 0.9]))
    assert v["b"]["jerk_score"] == pytest.approx(np.mean([0.5, 0.5, 0.6]))
    assert out["chosen"] == "b"  # within noise of a on return, lower jerk
    # the first rounds' rule: the highest eligible return
    assert (
        select(_run(_candidates()), list("abcde"), rule=SelectionRule(tie_stderr=None))["chosen"]
        == "a"
    )
    # a margin too small for b's difference
    assert (
        select(_run(_candidates()), list("abcde"), rule=SelectionRule(tie_stderr=0.5))["chosen"]
        == "a"
    )
    # with a looser success tolerance, d (lower jerk still, same returns as b) wins
    loose = SelectionRule(success_tolerance=0.02)
    assert select(_run(_candidates()), list("abcde"), rule=loose)["chosen"] == "d"
    md = selection_markdown(out)
    assert "| **b** |" in md and "no (jerk)" in md and "chosen: b" in md


def test_nothing_eligible_and_zero_reference_jerk():
    agents = {"hap": _agent(HAP, 1.0, (100.0, 0.0, 500.0)), "x": _agent(HAP, 1.0)}
    out = select(_run(agents), ["x"])
    assert out["chosen"] is None and out["best"] is None
    assert out["candidates"]["x"]["jerk_ratios"][1] == float("inf")  # 10 against HAP's 0
    assert "chosen: none" in selection_markdown(out)
    agents["y"] = _agent([-9.0, -10.0, -9.0, -11.0], 1.0, (100.0, 0.0, 500.0))
    out = select(_run(agents), ["x", "y"])
    assert out["candidates"]["y"]["jerk_ratios"] == [1.0, 1.0, 1.0]
    assert out["chosen"] == "y"


def test_merge_runs_checks_the_episodes():
    c = _candidates()
    r1 = _run({"hap": c["hap"], "a": c["a"]})
    r2 = _run({"hap": c["hap"], "b": c["b"]})
    merged = merge_runs([("one.json", r1), ("two.json", r2)])
    assert list(merged["agents"]) == ["hap", "a", "b"]
    with pytest.raises(ValueError, match=r"two\.json: field seed is 7000000"):
        merge_runs([("one.json", r1), ("two.json", _run({"b": c["b"]}, seed=7_000_000))])
    other = dict(c["hap"], returns=[-10.0, -12.0, -11.0, -13.5])
    with pytest.raises(ValueError, match=r"two\.json: agents\.hap\.returns differ from one\.json"):
        merge_runs([("one.json", r1), ("two.json", _run({"hap": other}))])
    with pytest.raises(ValueError, match="no agent zz"):
        select(merged, ["a", "zz"])
    with pytest.raises(ValueError, match="tie_stderr"):
        SelectionRule(tie_stderr=-1.0)


def _main(argv):
    from hap_gym.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_cli(tmp_path):
    c = _candidates()
    f1, f2 = tmp_path / "one.json", tmp_path / "two.json"
    f1.write_text(json.dumps(_run({"hap": c["hap"], "a": c["a"], "c": c["c"]})))
    f2.write_text(json.dumps(_run({"hap": c["hap"], "b": c["b"]})))
    code, out, _ = _main(["select", str(f1), str(f2), "--candidates", "a,b,c", "--json"])
    assert code == 0
    res = json.loads(out)
    assert res["chosen"] == "b" and res["best"] == "a"
    assert res["candidates"]["b"]["jerk_ratios"][0] == pytest.approx(0.5)
    code, out, _ = _main(
        ["select", str(f1), str(f2), "--candidates", "a,b", "--tie-stderr", "none"]
    )
    assert code == 0 and out.rstrip().endswith("chosen: a")
    code, _, err = _main(["select", str(f1), "--candidates", "a,b"])
    assert code == 2 and "argument --candidates: no agent b in" in err
    code, _, err = _main(["select", str(f1), "--candidates", "a,a"])
    assert code == 2 and "--candidates" in err
    f3 = tmp_path / "three.json"
    f3.write_text(json.dumps(_run({"b": c["b"]}, seed=1)))
    code, _, err = _main(["select", str(f1), str(f3), "--candidates", "a,b"])
    assert code == 2 and "three.json: field seed is 1" in err
    code, _, err = _main(["select", str(tmp_path / "none.json"), "--candidates", "a"])
    assert code == 2 and "argument RUN: no such file" in err
    with pytest.raises(SystemExit):
        _main(["select", str(f1), "--candidates", "a", "--tie-stderr", "-1"])


def test_sixth_round_choice_repeats_from_its_files():
    """The README's sixth round on the UR5: with the first rounds' rule (highest return), the
    fifth-round policy (−11.36) stays ahead of W = 0.2 (−11.47); with rule v2's tie margin, the
    W = 0.2 run, 0.11 behind within one paired standard error and lower on every jerk figure, is
    chosen. Read from the saved selection runs in docs/bench."""
    files = [
        DOCS / "selection-bookshelf-ur5-straight-scratch-split.json",
        DOCS / "selection-bookshelf-ur5-straight-scratch-w02.json",
    ]
    runs = [(f.name, json.loads(f.read_text())) for f in files]
    merged = merge_runs(runs)
    w02 = next(n for n in runs[1][1]["agents"] if n.startswith("policy:"))
    cands = ["ppo-ur5-straight-scratch", w02]
    first = select(merged, cands, rule=SelectionRule(tie_stderr=None))
    assert first["chosen"] == "ppo-ur5-straight-scratch"
    assert first["candidates"]["ppo-ur5-straight-scratch"]["mean_return"] == pytest.approx(
        -11.362, abs=5e-4
    )
    v2 = select(merged, cands)
    assert v2["candidates"][w02]["tie"] and v2["chosen"] == w02


def test_select_imports_no_simulator(tmp_path):
    from light_cli import run_fresh

    f = tmp_path / "run.json"
    f.write_text(json.dumps(_run(_candidates())))
    code, heavy, stdout = run_fresh(["select", str(f), "--candidates", "a,b"])
    assert (code, heavy) == (0, [])
    assert stdout.rstrip().endswith("chosen: b")


def test_select_help_text(capsys):
    from hap_gym.cli import main

    with pytest.raises(SystemExit):
        main(["select", "--help"])
    out = capsys.readouterr().out
    assert "MIN_GAIN % over the reference's" in out and "%%" not in out
    assert "(default: 1.0)" in out  # the tie margin's and the tolerance's defaults are shown
