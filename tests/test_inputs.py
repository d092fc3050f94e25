"""Every bad input a user can give, as a table: through the CLI (exit status 2, one line on
stderr naming the argument, no traceback) and through the API (the named exception).

The CLI rows fail before any env, kernel or decomposition work; the few that need an env or a
world are marked in their ids. They run in this process (`hap_gym.cli.main` with stdout and
stderr captured, a PyBullet connection counted as a world): 58 interpreters cost 25 s of a cold
suite. `test_cli_rows_in_a_process_match_in_process` checks, for a few rows, that
`python -m hap_gym` prints exactly what the in-process run captured and exits the same.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import traceback
import typing
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

import hap_gym
from hap_gym.cli.inputs import UsageError, load_user_poses, output_path, parse_overrides
from hap_gym.config.spec import EnvSpec, SpecError, load_env_spec
from hap_gym.util.paths import envs_dir

REPO = Path(__file__).resolve().parent.parent
#: PyBullet's C-level banners (not ours, printed when a world connects)
BANNERS = ("pybullet build time", "argv[0]=")


# --- bad files, written once ------------------------------------------------------------------
def _env_yaml(folder: Path, name: str, mutate=None, text_edit=None) -> Path:
    raw = yaml.safe_load((envs_dir() / "bookshelf-ur5.yaml").read_text())
    if mutate:  # the robot's relative urdf path resolves into the package from anywhere
        mutate(raw)
    text = yaml.safe_dump(raw, sort_keys=False)
    if text_edit:
        text = text_edit(text)
    path = folder / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    from hap_gym.scene.taskspace import grid_poses

    good = grid_poses(load_env_spec("bookshelf-ur5"))[:12]
    far = good.copy()
    far[:, 0, 3] += 10.0  # 10 m away: no IK solution
    skew = good.copy()
    skew[3, :3, :3] *= 1.5
    f = {
        "copy": _env_yaml(d, "my-shelf.yaml"),
        "syntax": _env_yaml(d, "syntax.yaml", text_edit=lambda t: t.replace("rows: 3", "rows: [3")),
        "typo": _env_yaml(d, "typo.yaml", lambda r: r["shelf"].__setitem__("colour", "red")),
        "motion_typo": _env_yaml(
            d, "motion.yaml", lambda r: r["motion"].__setitem__("max_iteratons", 10)
        ),
        "list": d / "list.yaml",
        "text": d / "poses.txt",
        "txt_npy": d / "text.npy",
        "npz_other": d / "other.npz",
        "npz_named": d / "named.npz",
        "empty": d / "empty.npy",
        "object": d / "object.npy",
        "shape": d / "shape.npy",
        "skew": d / "skew.npy",
        "far": d / "far.npy",
        "file": d / "a-file",
        "saved_sawyer": d / "saved-sawyer.json",
        "saved_short": d / "saved-short.json",
        "dir": d,
    }
    run = {"episodes": 2, "tasks": 10, "seed": 0, "motion": "full"}
    f["saved_sawyer"].write_text(
        json.dumps({"env": "bookshelf-sawyer", **run, "agents": {"hap": {"returns": [-1, -2]}}})
    )
    f["saved_short"].write_text(
        json.dumps({"env": UR5, **run, "agents": {"hap": {"returns": [-1.0]}}})
    )
    f["list"].write_text("- 1\n- 2\n")
    f["text"].write_text("0 0 0 1\n")
    f["txt_npy"].write_text("not numpy\n")
    np.savez(f["npz_other"], stuff=good)
    np.savez(f["npz_named"], poses=good, other=np.zeros(3))
    np.save(f["empty"], np.zeros((0, 4, 4)))
    np.save(f["object"], np.array([good[0], "x"], dtype=object), allow_pickle=True)
    np.save(f["shape"], np.zeros((5, 3, 3)))
    np.save(f["skew"], skew)
    np.save(f["far"], far)
    f["file"].write_text("a regular file\n")
    return f


# --- the CLI table: (id, argv, fragments the one error line must contain) -----------------------
UR5 = "bookshelf-ur5"
ROLL = ["rollout", UR5, "--agent", "greedy"]
POL = ["bench", "policies", UR5]
CLI_ROWS = [
    ("env-unknown-name", ["rollout", "no-such-env", "--agent", "hap"], ["unknown environment"]),
    ("env-missing-path", ["rollout", "{dir}/nope.yaml", "--agent", "hap"], ["no such env file"]),
    ("env-folder", ["decompose", "{dir}/"], ["is a folder"]),
    ("env-bad-gym-id", ["rollout", "hap_gym/Nope-v0", "--agent", "hap"], ["registered env id"]),
    ("env-yaml-syntax", ["rollout", "{syntax}", "--agent", "hap"], ["syntax.yaml:", "not valid"]),
    ("env-yaml-syntax-decompose", ["decompose", "{syntax}"], ["syntax.yaml:", "not valid YAML"]),
    ("env-yaml-not-mapping", ["decompose", "{list}"], ["list.yaml:1:", "mapping"]),
    ("env-field-typo", ["rollout", "{typo}", "--agent", "hap"], ["typo.yaml:", "shelf.colour"]),
    ("tasks-0", [*ROLL, "--tasks", "0"], ["--tasks", ">= 1"]),
    ("tasks-31", [*ROLL, "--tasks", "31"], ["--tasks", "1..30", "max_tasks"]),
    ("tasks-200", ["compare", UR5, "--agents", "hap", "--tasks", "200"], ["--tasks", "1..30"]),
    ("tasks-1000", [*ROLL, "--tasks", "1000"], ["--tasks", "1..30"]),
    ("tasks-text", [*ROLL, "--tasks", "ten"], ["--tasks", "integer"]),
    ("tasks-31-env-path", ["rollout", "{copy}", "--agent", "hap", "--tasks", "31"], ["1..30"]),
    ("episodes-0", [*ROLL, "--episodes", "0"], ["--episodes", ">= 1"]),
    ("episodes-neg", ["compare", UR5, "--agents", "hap", "--episodes", "-1"], ["--episodes"]),
    ("seed-neg", [*ROLL, "--seed", "-1"], ["--seed", ">= 0"]),
    ("seed-float", [*ROLL, "--seed", "1.5"], ["--seed", "integer"]),
    ("agent-unknown", ["compare", UR5, "--agents", "hap,nope"], ["--agents", "'nope'", "known"]),
    ("agent-twice", ["compare", UR5, "--agents", "hap,hap"], ["--agents", "twice"]),
    ("agent-empty", ["compare", UR5, "--agents", "hap,"], ["--agents", "comma-separated"]),
    ("agent-missing-file", ["rollout", UR5, "--agent", "{dir}/a.yaml"], ["no such agent file"]),
    ("rollout-two-agents", ["rollout", UR5, "--agent", "hap,greedy"], ["--agent", "one agent"]),
    ("motion-choice", [*ROLL, "--motion", "slow"], ["--motion", "invalid choice"]),
    ("rrd-below-file", [*ROLL, "--rrd", "{file}/t.rrd"], ["--rrd", "cannot create"]),
    ("rrd-suffix", [*ROLL, "--rrd", "{dir}/t.txt"], ["--rrd", ".rrd"]),
    ("bench-step-episodes-0", ["bench", "step", UR5, "--episodes", "0"], ["--episodes"]),
    ("bench-step-agent", ["bench", "step", UR5, "--agent", "nope"], ["--agent", "'nope'"]),
    ("bench-step-tasks-31", ["bench", "step", UR5, "--tasks", "31"], ["--tasks", "1..30"]),
    ("bench-seq-tasks-31", ["bench", "sequence", UR5, "--tasks", "5,31"], ["1..30"]),
    ("bench-seq-tasks-0", ["bench", "sequence", UR5, "--tasks", "5,0"], ["--tasks", "list"]),
    ("bench-seq-trials-0", ["bench", "sequence", UR5, "--trials", "0"], ["--trials"]),
    ("bench-motion-pairs-0", ["bench", "motion", UR5, "--pairs", "0"], ["--pairs"]),
    ("bench-kin-checks-0", ["bench", "kinematics", UR5, "--checks", "0"], ["--checks"]),
    ("bench-other-option", ["bench", "motion", UR5, "--trials", "3"], ["unrecognized"]),
    ("bench-unknown", ["bench", "speed", UR5], ["invalid choice"]),
    (
        "bench-pol-paired-not-run",
        ["bench", "policies", UR5, "--agents", "greedy", "--paired", "robotsp"],
        ["--paired", "'robotsp'", "not among", "greedy"],
    ),
    ("bench-pol-load-missing", [*POL, "--load", "{dir}/no.json"], ["--load", "no such file"]),
    ("bench-pol-load-not-json", [*POL, "--load", "{file}"], ["--load", "a-file", "not JSON"]),
    ("bench-pol-load-other-env", [*POL, "--load", "{saved_sawyer}"], ["bookshelf-sawyer, not"]),
    ("bench-pol-load-returns", [*POL, "--load", "{saved_short}"], ["agents.hap.returns", "2"]),
    ("poses-spacing-0", ["poses", UR5, "--spacing", "0", "--out", "{dir}/p.npy"], ["--spacing"]),
    ("poses-margin-neg", ["poses", UR5, "--margin", "-1", "--out", "{dir}/p.npy"], ["--margin"]),
    ("poses-spacing-nan", ["poses", UR5, "--spacing", "nan", "--out", "{dir}/p.npy"], ["> 0"]),
    ("poses-out-below-file", ["poses", UR5, "--out", "{file}/p.npy"], ["--out", "cannot"]),
    ("poses-out-suffix", ["poses", UR5, "--out", "{dir}/p.txt"], ["--out", ".npy"]),
    ("poses-out-folder", ["poses", UR5, "--out", "{dir}"], ["--out"]),
    ("decomp-poses-text", ["decompose", UR5, "--poses", "{text}"], ["--poses", "expected an .npy"]),
    ("decomp-poses-not-npy", ["decompose", UR5, "--poses", "{txt_npy}"], ["--poses", "expected"]),
    ("decomp-poses-npz-unnamed", ["decompose", UR5, "--poses", "{npz_other}"], ["'poses'"]),
    ("decomp-poses-npz-name", ["decompose", UR5, "--poses", "{npz_named}:nope"], ["'nope'"]),
    ("decomp-poses-empty", ["decompose", UR5, "--poses", "{empty}"], ["--poses", "no poses"]),
    ("decomp-poses-pickled", ["decompose", UR5, "--poses", "{object}"], ["Python objects"]),
    ("decomp-poses-shape", ["decompose", UR5, "--poses", "{shape}"], ["(N, 4, 4)"]),
    ("decomp-poses-not-rigid", ["decompose", UR5, "--poses", "{skew}"], ["pose 3", "rigid"]),
    ("decomp-poses-missing", ["decompose", UR5, "--poses", "{dir}/no.npy"], ["no such file"]),
    ("decomp-set-no-equals", ["decompose", UR5, "--set", "epsilon"], ["--set", "KEY=VALUE"]),
    ("decomp-set-unknown-key", ["decompose", UR5, "--set", "epsilonn=1"], ["--set", "epsilonn"]),
    ("decomp-out-suffix", ["decompose", UR5, "--out", "{dir}/d.npy"], ["--out", ".npz"]),
    ("decomp-plot-suffix", ["decompose", UR5, "--plot", "{dir}/d.gif"], ["--plot", ".png"]),
    ("decomp-poses-unreachable-needs-world", ["decompose", UR5, "--poses", "{far}"], ["none of"]),
    ("no-command", [], ["required"]),
    ("unknown-command", ["frobnicate"], ["invalid choice"]),
]


def _argv(row: list[str], files: dict[str, Path]) -> list[str]:
    return [a.format(**{k: str(v).rstrip("/") for k, v in files.items()}) for a in row]


def _run(argv: list[str], **env: str) -> subprocess.CompletedProcess:
    """`python -m hap_gym ARGV` in the checkout; the child picks its numba cache itself (the
    NUMBA_CACHE_DIR this process exported would bypass $HAP_GYM_CACHE)."""
    child = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    return subprocess.run(
        [sys.executable, "-m", "hap_gym", *argv],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        env={**child, **env},
    )


def _lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith(BANNERS)]


@dataclass
class CliRun:
    """What `python -m hap_gym ARGV` would give, run in this process."""

    returncode: int
    stdout: str
    stderr: str
    worlds: int  # PyBullet connections opened


def _run_here(argv: list[str]) -> CliRun:
    """`hap_gym.cli.main(argv)` as the interpreter would run it: its return value or SystemExit
    is the exit status, an uncaught exception a traceback on stderr and status 1; warnings
    and status lines go to the captured stderr as in a fresh process."""
    from hap_gym.cli import main
    from hap_gym.scene import client

    out, err = io.StringIO(), io.StringIO()
    opened = []
    connect = client.PhysicsClient.__init__

    def counting(self) -> None:
        opened.append(1)
        connect(self)

    client.PhysicsClient.__init__ = counting
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            with warnings.catch_warnings():
                warnings.simplefilter("default")
                try:
                    code = main(argv)
                except SystemExit as e:
                    code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                except Exception:  # noqa: BLE001  (the interpreter would print it and exit 1)
                    traceback.print_exc()
                    code = 1
    finally:
        client.PhysicsClient.__init__ = connect
    return CliRun(int(code), out.getvalue(), err.getvalue(), len(opened))


@pytest.fixture(scope="module")
def cli_results(files) -> dict[str, CliRun]:
    """Every CLI row, in this process."""
    return {rid: _run_here(_argv(argv, files)) for rid, argv, _ in CLI_ROWS}


@pytest.mark.parametrize(("rid", "argv", "fragments"), CLI_ROWS, ids=[r[0] for r in CLI_ROWS])
def test_cli_bad_input_exits_2_with_one_line(cli_results, rid, argv, fragments):
    r = cli_results[rid]
    lines = _lines(r.stderr)
    if "needs-world" in rid:  # it also printed the decomposition's status lines
        lines = [ln for ln in lines if not ln.startswith("hap-gym: ")]
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1, r.stderr
    assert "error:" in lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert r.stdout == ""


def test_cli_argument_errors_come_before_any_work(cli_results):
    """No argument row printed a status line (a compile, a decomposition) or opened a PyBullet
    world, except the one that needs a world by its nature (unless its decomposition is
    cached)."""
    for rid, r in cli_results.items():
        if "needs-world" in rid:
            continue
        status = [ln for ln in r.stderr.splitlines() if ln.startswith("hap-gym: ")]
        assert not [ln for ln in status if "error:" not in ln], (rid, r.stderr)
        assert r.worlds == 0, (rid, r.stderr)


#: rows also run as `python -m hap_gym` (an env name, an argparse error, an input file, none)
PROCESS_ROWS = ("env-unknown-name", "tasks-text", "decomp-poses-shape", "no-command")


def test_cli_rows_in_a_process_match_in_process(cli_results, files):
    """The interpreter's exit status and output are what the in-process run captured, and a
    process that fails on an argument prints no PyBullet banner (it made no world)."""
    rows = {rid: argv for rid, argv, _ in CLI_ROWS}
    for rid in PROCESS_ROWS:
        r, here = _run(_argv(rows[rid], files)), cli_results[rid]
        assert (r.returncode, r.stdout) == (here.returncode, here.stdout), rid
        assert _lines(r.stderr) == _lines(here.stderr), rid
        assert not any(b in r.stderr for b in BANNERS), (rid, r.stderr)


def test_broken_env_file_in_the_env_folder_does_not_stop_the_others(files, tmp_path):
    """A folder with a broken file, a duplicate id, a bad id and a good one: the good one is
    registered, each other one is a warning naming its file (and line for a syntax error)."""
    import gymnasium as gym

    folder = tmp_path / "envs"
    folder.mkdir()
    (folder / "a-syntax.yaml").write_text(files["syntax"].read_text())
    (folder / "b-dup.yaml").write_text(files["copy"].read_text())  # bookshelf-ur5's gym_id
    _env_yaml(folder, "c-bad-id.yaml", lambda r: r.__setitem__("gym_id", "not an id!"))
    _env_yaml(folder, "d-mine.yaml", lambda r: r.__setitem__("gym_id", "hap_gym/MineT-v0"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        done = hap_gym.register_envs(folder)
    try:
        assert done == ["hap_gym/MineT-v0"]
        msgs = [str(w.message) for w in caught if issubclass(w.category, hap_gym.EnvFileWarning)]
        assert len(msgs) == 3, msgs
        assert any("a-syntax.yaml:" in m and "not valid YAML" in m for m in msgs)
        assert any("b-dup.yaml" in m and "already registered" in m for m in msgs)
        assert any("c-bad-id.yaml" in m for m in msgs)
        assert gym.spec("hap_gym/MineT-v0").kwargs["env"] == str(folder / "d-mine.yaml")
    finally:
        gym.registry.pop("hap_gym/MineT-v0", None)


def test_import_survives_every_env_file_being_broken(tmp_path):
    """`import hap_gym` with an env folder of broken files (a copied package): warnings, no
    failure, and the generic id is still there."""
    import shutil

    pkg = tmp_path / "hap_gym"
    shutil.copytree(REPO / "hap_gym", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "x.yaml").write_text("name: [unclosed\n")
    for sub in ("agents", "assets"):
        (tmp_path / sub).symlink_to(REPO / sub)
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            "import gymnasium as g, hap_gym; print('hap_gym/Bookshelf-v0' in g.registry)",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "True"
    assert "x.yaml:" in r.stderr and "not valid YAML" in r.stderr and "EnvFileWarning" in r.stderr


# --- the API table: (id, call, exception type, message fragment) --------------------------------
def _bookshelf(**kw):
    from hap_gym.envs.bookshelf import BookshelfEnv

    return BookshelfEnv(**kw)


def _gym_make(env, **kw):
    import gymnasium as gym

    return gym.make(hap_gym.GENERIC_ID, env=str(env), **kw)


API_ROWS = [
    ("spec-yaml-syntax", lambda f: load_env_spec(f["syntax"]), SpecError, "syntax.yaml:"),
    ("spec-field-typo", lambda f: load_env_spec(f["typo"]), SpecError, "shelf.colour"),
    ("spec-unknown-name", lambda f: load_env_spec("no-such-env"), SpecError, "unknown env"),
    ("spec-missing-path", lambda f: load_env_spec(f["dir"] / "x.yaml"), SpecError, "no such"),
    ("spec-not-yaml", lambda f: load_env_spec(f["file"]), SpecError, ".yaml or .yml"),
    ("env-num-tasks-31", lambda f: _bookshelf(num_tasks=31), ValueError, "num_tasks"),
    ("env-num-tasks-0", lambda f: _bookshelf(num_tasks=0), ValueError, "1..30"),
    ("env-max-tasks-40", lambda f: _bookshelf(max_tasks=40), ValueError, "max_tasks"),
    ("env-num-above-max", lambda f: _bookshelf(num_tasks=9, max_tasks=8), ValueError, "1..8"),
    ("gym-make-path-tasks", lambda f: _gym_make(f["copy"], num_tasks=31), ValueError, "1..30"),
    ("gym-make-path-syntax", lambda f: _gym_make(f["syntax"]), SpecError, "syntax.yaml:"),
    ("make-env-typo", lambda f: hap_gym.make_env(f["typo"]), SpecError, "typo.yaml:"),
    ("poses-text", lambda f: load_user_poses(f["text"]), ValueError, "expected an .npy"),
    ("poses-npz-unnamed", lambda f: load_user_poses(f["npz_other"]), ValueError, "stuff"),
    ("poses-empty", lambda f: load_user_poses(f["empty"]), ValueError, "no poses"),
    ("poses-pickled", lambda f: load_user_poses(f["object"]), ValueError, "Python objects"),
    ("poses-not-rigid", lambda f: load_user_poses(f["skew"]), ValueError, "rigid"),
    ("set-no-equals", lambda f: parse_overrides(["epsilon"]), UsageError, "KEY=VALUE"),
    ("out-below-file", lambda f: output_path(f["file"] / "x.npy", "--out"), UsageError, "cannot"),
    ("agent-unknown", lambda f: _agent_config("nope"), ValueError, "unknown agent"),
    ("rollout-episodes-0", lambda f: _rollout(0), ValueError, "episodes"),
    ("record-episodes-0", lambda f: _record(f, episodes=0), ValueError, "episodes"),
    ("bench-step-episodes-0", lambda f: _bench("bench_step", UR5, episodes=0), ValueError, "ep"),
    ("bench-seq-tasks-31", lambda f: _bench("bench_sequence", UR5, [31], 1), ValueError, "1..30"),
    ("bench-seq-trials-0", lambda f: _bench("bench_sequence", UR5, [5], 0), ValueError, "trials"),
    ("bench-motion-pairs-0", lambda f: _bench("bench_motion", UR5, 0), ValueError, "pairs"),
    ("bench-kin-checks-0", lambda f: _bench("bench_kinematics", UR5, 0), ValueError, "checks"),
    ("bench-seed-neg", lambda f: _bench("bench_motion", UR5, 1, seed=-1), ValueError, "seed"),
]


def _agent_config(name):
    from hap_gym.agents import load_agent_config

    return load_agent_config(name)


def _rollout(episodes):
    from hap_gym.rollout import rollout

    return rollout(UR5, "hap", episodes, 2, 0)


def _record(files, **kw):
    from hap_gym.rollout import record_comparison

    return record_comparison(UR5, ["hap"], kw["episodes"], 2, 0, files["dir"] / "x.rrd")


def _bench(fn, *args, **kw):
    from hap_gym import bench

    return getattr(bench, fn)(*args, **kw)


@pytest.mark.parametrize(("rid", "call", "exc", "fragment"), API_ROWS, ids=[r[0] for r in API_ROWS])
def test_api_bad_input_raises(files, rid, call, exc, fragment):
    with pytest.raises(exc) as e:
        call(files)
    assert fragment in str(e.value)


def test_motion_typo_names_the_file(files):
    """A typo'd `motion:` key is a SpecError naming the file (needs the typed motion settings
    in config/spec.py; until they land the spec's `motion` is a free dict)."""
    if typing.get_origin(EnvSpec.model_fields["motion"].annotation) is dict:
        pytest.skip("motion settings are not a pydantic model in config/spec.py yet")
    with pytest.raises(SpecError, match="max_iteratons") as e:
        load_env_spec(files["motion_typo"])
    assert "motion.yaml:" in str(e.value)


# --- the env-dependent rows (an env, with a cached decomposition) ------------------------------
@pytest.fixture(scope="module")
def path_env(files):
    env = _gym_make(files["copy"], num_tasks=3, motion="fast")
    yield env
    env.close()


def test_gym_make_takes_an_env_path_and_rejects_bad_seeds(path_env, files):
    import gymnasium as gym

    u = path_env.unwrapped
    assert u.env_spec.source == str(files["copy"]) and u.max_tasks == 3
    with pytest.raises(gym.error.Error, match="[Ss]eed"):
        path_env.reset(seed=-1)
    with pytest.raises(ValueError, match="num_tasks"):
        path_env.reset(seed=0, options={"num_tasks": 4})
    obs, info = path_env.reset(seed=0)
    assert int(obs["pending"].sum()) == 3


def test_make_env_uses_the_registered_id_for_a_named_env(files):
    env = hap_gym.make_env(UR5, num_tasks=2, motion="fast")
    try:
        assert env.spec.id == "hap_gym/Bookshelf-UR5-v0"
    finally:
        env.close()


# --- files, caches and output ------------------------------------------------------------------
def test_npz_poses_by_default_name_and_by_given_name(files, tmp_path):
    P = load_user_poses(files["npz_named"])
    assert P.shape == (12, 4, 4)
    np.savez(tmp_path / "two.npz", a=P[:5], b=P)
    assert load_user_poses(f"{tmp_path / 'two.npz'}:a").shape == (5, 4, 4)


def test_unusable_cache_root_falls_back_with_a_warning(files, monkeypatch, tmp_path):
    import tempfile

    from hap_gym.util import paths

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the fallback goes in here
    monkeypatch.setenv("HAP_GYM_CACHE", str(files["file"] / "cache"))
    monkeypatch.setattr(paths, "_CACHE_ROOTS", {})
    with pytest.warns(UserWarning, match="a-file/cache is unusable"):
        root = paths.cache_root()
    assert root == paths.fallback_cache_root() and root.is_dir()
    monkeypatch.setattr(paths, "_CACHE_ROOTS", {})
    monkeypatch.setattr(paths, "fallback_cache_root", lambda: files["file"] / "fallback")
    with pytest.raises(paths.CacheRootError, match="set HAP_GYM_CACHE"):
        paths.cache_root()


def test_cli_with_an_unusable_cache_root_warns_in_one_line_and_works(files, tmp_path):
    out = tmp_path / "deep" / "er" / "lattice.npy"
    bad = str(files["file"] / "cache")
    r = _run(["poses", UR5, "--out", str(out)], HAP_GYM_CACHE=bad, TMPDIR=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    warns = [ln for ln in _lines(r.stderr) if "is unusable" in ln]
    assert len(warns) == 1 and "a-file/cache" in warns[0]
    assert np.load(out).shape == (1785, 4, 4)  # the parent folders were created


def test_json_never_holds_nan(capsys):
    from hap_gym.cli.output import emit

    emit({"a": math.nan, "b": [1.0, math.inf], "c": np.float64("nan"), "d": 2.5}, True)
    out = capsys.readouterr().out
    assert json.loads(out) == {"a": None, "b": [1.0, None], "c": None, "d": 2.5}
    assert "NaN" not in out and "Infinity" not in out


def test_help_lists_envs_agents_and_defaults_and_version():
    r = _run(["--help"])
    assert r.returncode == 0
    for name in ("bookshelf-ur5", "bookshelf-sawyer", "hap-noprior", "cluster-rtsp"):
        assert name in r.stdout
    text = " ".join(_run(["compare", "--help"]).stdout.split())  # argparse wraps lines
    assert "(default: its tasks.default_tasks)" in text and "(default: 0)" in text
    assert "(default: 3)" in text and "greedy" in text
    r = _run(["--version"])
    assert r.returncode == 0 and r.stdout.strip() == f"hap-gym {hap_gym.__version__}"


def test_viewer_command_is_runnable():
    import shlex

    from hap_gym.cli.inputs import viewer_command

    cmd = shlex.split(viewer_command(Path("runs/x.rrd")))
    assert cmd[-1] == "runs/x.rrd"
    exe = Path(cmd[0])
    assert exe.is_file() and os.access(exe, os.X_OK)
    if cmd[1:2] == ["-m"]:
        assert cmd[2] == "rerun"


# --- first runs --------------------------------------------------------------------------------
KERNEL_SCRIPT = """
import sys
if sys.argv[1] == "numba-first":
    import numba
import hap_gym
import numba

@numba.njit(cache=True)
def plus_one(x):
    return x + 1

print(plus_one(1))
"""


@pytest.mark.parametrize("order", ["hap_gym-first", "numba-first"])
def test_a_fresh_kernel_cache_announces_the_compile_once(tmp_path, order):
    """The first compile into a fresh cache directory prints one status line with an estimate;
    the next run, which loads from the cache, prints none."""
    script = tmp_path / "kernel.py"
    script.write_text(KERNEL_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(HAP_GYM_CACHE=str(tmp_path / "cache"), PYTHONPATH=str(REPO))

    def run() -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, str(script), order],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )

    first, second = run(), run()
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    lines = [ln for ln in first.stderr.splitlines() if "compiling numba kernels" in ln]
    assert len(lines) == 1 and "once" in lines[0] and " s" in lines[0], first.stderr
    assert "compiling" not in second.stderr


def _readme_python_snippets() -> list[str]:
    text = (REPO / "README.md").read_text()
    quick = text[text.index("## Quick start") : text.index("## What is here")]
    return [block.split("```", 1)[0] for block in quick.split("```python\n")[1:]]


@pytest.mark.parametrize("index", [0, 1], ids=["rollout", "trace"])
def test_readme_quick_start_snippets_run_from_an_empty_folder(tmp_path, index):
    """The Quick start's Python, run from an empty folder, as written but with 2 tasks instead
    of 10 (time): imports, paths (the trace's runs/ folder) and API names all hold."""
    snippets = _readme_python_snippets()
    assert len(snippets) == 2
    code = snippets[index]
    assert "num_tasks=10" in code
    (tmp_path / "snippet.py").write_text(code.replace("num_tasks=10", "num_tasks=2"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(REPO)  # this checkout's hap_gym, from a folder outside it
    r = subprocess.run(
        [sys.executable, "snippet.py"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    if index == 1:
        assert (tmp_path / "runs" / "hap.rrd").stat().st_size > 0
