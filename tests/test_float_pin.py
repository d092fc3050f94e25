"""The portable float pin (`util.float_pin`): the variables it sets, the process it runs
`hap-gym train` in, and that each library in that process takes the portable path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hap_gym.util import float_pin

ENV = "bookshelf-ur5"
LOADER = Path("/lib64/ld-linux-x86-64.so.2")


def test_the_pin_sets_every_variable_and_keeps_other_tunables():
    env = float_pin.pinned_environ(
        {"GLIBC_TUNABLES": "glibc.malloc.check=3:glibc.cpu.hwcaps=-AVX", "KEEP": "1"}
    )
    assert env["GLIBC_TUNABLES"] == "glibc.malloc.check=3:" + float_pin.GLIBC_HWCAPS
    assert env["KEEP"] == "1" and env["MKL_CBWR"] == "COMPATIBLE"
    assert env["ATEN_CPU_CAPABILITY"] == "default" and env["NUMBA_CPU_NAME"] == "generic"
    assert env["NPY_DISABLE_CPU_FEATURES"].split() == float_pin.numpy_dispatch_targets()
    assert float_pin.is_pinned(env) and not float_pin.is_pinned({})
    for key in [*float_pin.PORTABLE, "NPY_DISABLE_CPU_FEATURES", "GLIBC_TUNABLES"]:
        broken = dict(env, **{key: "x"})
        assert not float_pin.is_pinned(broken), key
    assert float_pin.default_choice({}) == "portable"
    assert float_pin.default_choice({"HAP_GYM_FLOAT_PATH": "host"}) == "host"
    with pytest.raises(ValueError, match=r"\$HAP_GYM_FLOAT_PATH='avx'"):
        float_pin.default_choice({"HAP_GYM_FLOAT_PATH": "avx"})


CHILD = """
import json
import numba
import numpy as np
from hap_gym.learning.checkpoint import float_path

@numba.njit(cache=False)
def total(x):
    s = 0.0
    for v in x:
        s += v
    return s

total(np.ones(3))
print(json.dumps(float_path()))
"""


def test_a_pinned_process_takes_the_portable_path_in_every_library():
    """Under the pin, torch's kernels run at the default capability, numba compiles for a
    generic x86-64, numpy dispatches to none of its SIMD targets, and glibc's loader sees
    no AVX2/AVX-512 (its hwcaps subdirectories above x86-64-v2 are off)."""
    env = float_pin.pinned_environ(os.environ)
    out = subprocess.run(
        [sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["pin"] == "portable"
    assert got["aten_cpu_capability"] == "DEFAULT"
    assert got["numba_cpu_name"] == "generic"
    assert got["numpy_dispatch_on"] == []
    assert got["variables"]["MKL_CBWR"] == "COMPATIBLE"
    assert float_pin.GLIBC_HWCAPS in got["variables"]["GLIBC_TUNABLES"].split(":")
    if not LOADER.exists():
        return
    diag = subprocess.run(
        [str(LOADER), "--list-diagnostics"], env=env, capture_output=True, text=True
    ).stdout
    fields = dict(line.split("=", 1) for line in diag.splitlines() if "=" in line)
    subdirs = fields.get("dl_hwcaps_subdirs", "").strip('"').split(":")
    if "x86-64-v2" in subdirs:  # bit i of the mask is subdirs[i]: only x86-64-v2 may be on
        active = int(fields["dl_hwcaps_subdirs_active"], 16)
        assert active & ~(1 << subdirs.index("x86-64-v2")) == 0, diag


def test_train_runs_itself_under_the_pin_unless_told_host(tmp_path, monkeypatch, capsys):
    """`hap-gym train` (default --float-path portable) runs the same command again in a pinned
    process and returns its status; `--float-path host` trains in this process; a bad
    $HAP_GYM_FLOAT_PATH is a usage error naming it."""
    import hap_gym.cli.train as cli_train
    import hap_gym.training.train as training
    from hap_gym.cli import main

    calls: list[list[str]] = []
    monkeypatch.setattr(
        cli_train.float_pin, "run_pinned", lambda argv, drop=(): calls.append([*argv, *drop]) or 7
    )
    import hap_gym.precompile

    compiled: list[int] = []  # the pinned run's first-run compile (not in this test's budget)
    monkeypatch.setattr(hap_gym.precompile, "precompile_if_fresh", lambda: compiled.append(1))
    trained: list[str] = []
    monkeypatch.setattr(training, "train", lambda s, out, **kw: trained.append(kw["command"]))
    argv = ["train", ENV, "--tasks", "2", "--timesteps", "64", "--out", str(tmp_path / "o")]
    assert main([*argv, "--float-path", "portable"]) == 7
    # the host's kernel folder (exported by this process's numba_cache) is not passed on
    assert calls == [
        [sys.executable, "-m", "hap_gym", *argv, "--float-path", "portable", "NUMBA_CACHE_DIR"]
    ]
    assert trained == []
    monkeypatch.setenv("HAP_GYM_FLOAT_PATH", "portable")
    assert main(argv) == 7 and len(calls) == 2
    for k, v in float_pin.pinned_environ(os.environ).items():  # already pinned: no new process
        monkeypatch.setenv(k, v)
    assert main(argv) == 0 and len(calls) == 2 and len(trained) == 1 and compiled == [1]
    monkeypatch.setenv("HAP_GYM_FLOAT_PATH", "host")
    monkeypatch.delenv("MKL_CBWR")
    assert main(argv) == 0 and len(calls) == 2 and len(trained) == 2 and compiled == [1]
    monkeypatch.setenv("HAP_GYM_FLOAT_PATH", "avx")
    capsys.readouterr()
    assert main(argv) == 2
    assert "$HAP_GYM_FLOAT_PATH='avx'" in capsys.readouterr().err
