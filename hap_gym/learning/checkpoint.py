"""Policy checkpoints that load without executing code.

A policy directory holds `weights.safetensors` (tensors only) and `manifest.json`: the env, the
policy kind, the network config, the env shape it was built for, hyperparameters, the training
command, the code version and evaluation figures. `check_compatible` refuses a checkpoint for
another env, another robot shape, or (flat MLP) another action/observation space, with a message
naming the mismatch. Optimizer state for resuming is flattened to tensors + JSON the same way.
An SB3 `.zip` is never read here: its `data` can unpickle code.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from hap_gym.util import float_pin

FORMAT = "hap-gym-policy/1"
WEIGHTS, MANIFEST = "weights.safetensors", "manifest.json"
KINDS = ("pointer", "mlp")


class CheckpointError(ValueError):
    """A policy directory that cannot be used (missing, malformed, or for another env)."""


def code_version() -> str:
    """`git describe --always --dirty` of the source checkout, else the package version."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        if out.returncode == 0 and out.stdout.strip():
            return f"git:{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"hap-gym {version('hap-gym')}"
    except PackageNotFoundError:
        return "unknown"


#: the environment variables that pick the CPU code paths of the run's arithmetic: MKL's and
#: torch's kernels, numba's compile target (the envs' kernels), numpy's SIMD dispatch
FLOAT_PATH_VARIABLES = (
    "MKL_CBWR",
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
    "NUMBA_CPU_NAME",
    "NUMBA_CPU_FEATURES",
    "NPY_DISABLE_CPU_FEATURES",
    "GLIBC_TUNABLES",
    "ONEDNN_MAX_CPU_ISA",
    "MKL_NUM_THREADS",
    "OMP_NUM_THREADS",
)


def float_path() -> dict[str, Any]:
    """What besides the code and the settings decides a training run's floating-point results:
    whether the run had the portable pin (`util.float_pin`; "host" otherwise), torch's version,
    the CPU capability its own kernels dispatch to, the variables that pin MKL's, torch's,
    numba's, numpy's and libm's code paths (None where unset: each then picks the CPU's widest
    path), numba's compile target, the numpy SIMD targets left on, the CPU and the versions of
    the packages the run computes with. The same command on another CPU path trains other
    weights (README: "Bit for bit, and on which CPU"); with this in the manifest a user can
    tell which path a run took."""
    cpu, flags = platform.processor() or platform.machine(), ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and cpu in ("", platform.machine()):
                cpu = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = value
    except OSError:
        pass
    widest = next((f for f in ("avx512f", "avx2", "avx") if f in flags.split()), None)
    import numba.core.config
    from llvmlite import binding
    from numpy._core._multiarray_umath import __cpu_features__

    return {
        "pin": "portable" if float_pin.is_pinned(os.environ) else "host",
        "torch": torch.__version__,
        "aten_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "mkl": bool(torch.backends.mkl.is_available()),
        "variables": {k: os.environ.get(k) for k in FLOAT_PATH_VARIABLES},
        "numba_cpu_name": numba.core.config.CPU_NAME or binding.get_host_cpu_name(),
        "numpy_dispatch_on": [
            t for t in float_pin.numpy_dispatch_targets() if __cpu_features__.get(t)
        ],
        "cpu": cpu,
        "cpu_widest_vector_flag": widest,
        "packages": package_versions(),
    }


#: the installed packages whose arithmetic a training run executes (no lockfile pins them: a
#: later install may resolve newer ones, whose kernels can differ by an ulp)
RUN_PACKAGES = (
    "numpy",
    "numba",
    "llvmlite",
    "scipy",
    "torch",
    "pybullet",
    "gymnasium",
    "stable-baselines3",
    "sb3-contrib",
)


def package_versions() -> dict[str, str | None]:
    """The installed version of each of `RUN_PACKAGES` (None if absent)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in RUN_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def env_shape(env) -> dict[str, Any]:
    """The env facts a checkpoint depends on (public attributes of the unwrapped env)."""
    u = env.unwrapped
    return {
        "env": u.env_spec.name,
        "dof": int(u.dof),
        "n_bases": int(u.n_bases),
        "max_tasks": int(u.max_tasks),
        "max_candidates": int(u.max_candidates),
        "n_actions": int(u.max_tasks * u.max_candidates + 1),
    }


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_policy(
    directory: str | Path, state: dict[str, torch.Tensor], manifest: dict[str, Any]
) -> Path:
    """Write weights + manifest (manifest gets format, weights file name and sha256)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if manifest.get("policy") not in KINDS:
        raise ValueError(f"manifest policy must be one of {KINDS}, got {manifest.get('policy')!r}")
    tensors = {k: v.detach().cpu().contiguous() for k, v in state.items()}
    tmp = d / (WEIGHTS + ".tmp")
    save_file(tensors, str(tmp))
    tmp.replace(d / WEIGHTS)
    man = {**manifest, "format": FORMAT, "weights": WEIGHTS, "sha256": _sha256(d / WEIGHTS)}
    tmp = d / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(man, indent=2, sort_keys=True) + "\n")
    tmp.replace(d / MANIFEST)
    return d


def read_manifest(directory: str | Path) -> dict[str, Any]:
    d = Path(directory)
    path = d / MANIFEST
    if not path.is_file():
        if any(d.glob("*.zip")):
            raise CheckpointError(
                f"{d}: no {MANIFEST}; hap-gym does not load SB3 .zip files (they can unpickle "
                "code): give a directory written by hap-gym train"
            )
        raise CheckpointError(f"{d}: no {MANIFEST} (not a hap-gym policy directory)")
    try:
        man = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{path}: not valid JSON ({e})") from None
    if man.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format must be {FORMAT!r}, got {man.get('format')!r}")
    for key in ("env", "policy", "net", "env_shape"):
        if key not in man:
            raise CheckpointError(f"{path}: missing field {key!r}")
    if man["policy"] not in KINDS:
        raise CheckpointError(f"{path}: policy: must be one of {KINDS}, got {man['policy']!r}")
    return man


def load_policy(directory: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(state dict, manifest); the weights' sha256 must match the manifest's."""
    d = Path(directory)
    man = read_manifest(d)
    w = d / man.get("weights", WEIGHTS)
    if not w.is_file():
        raise CheckpointError(f"{d}: weights file {w.name} missing")
    if man.get("sha256") and _sha256(w) != man["sha256"]:
        raise CheckpointError(f"{w}: sha256 differs from the manifest's (file changed or corrupt)")
    return load_file(str(w)), man


def check_compatible(manifest: dict[str, Any], env, where: str = "policy") -> None:
    """Refuse a checkpoint built for another env or shape (message names the field)."""
    have = env_shape(env)
    want = manifest["env_shape"]
    if manifest["env"] != have["env"]:
        raise CheckpointError(
            f"{where}: trained on env {manifest['env']!r}, but this env is {have['env']!r}"
        )
    keys = ["dof", "n_bases", "max_candidates"]
    if manifest["policy"] == "mlp":
        keys += ["max_tasks", "n_actions"]  # a flat MLP's layers are sized by the action space
    for k in keys:
        if want.get(k) != have[k]:
            raise CheckpointError(
                f"{where}: built for {k} = {want.get(k)}, but this env has {k} = {have[k]}"
                + (
                    f" (action space {want.get('n_actions')} vs {have['n_actions']} actions)"
                    if k in ("max_tasks", "n_actions")
                    else ""
                )
            )


def optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """An optimizer's state as flat tensors + JSON meta (for `restore_optimizer`)."""
    sd = opt.state_dict()
    tensors, meta = {}, {"param_groups": sd["param_groups"], "state": {}}
    for pid, st in sd["state"].items():
        keys = {}
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{pid}.{k}"] = v.detach().cpu().contiguous()
                keys[k] = "tensor"
            else:
                keys[k] = v
        meta["state"][str(pid)] = keys
    return tensors, meta


def restore_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict):
    state = {}
    for pid, keys in meta["state"].items():
        state[int(pid)] = {
            k: (tensors[f"{pid}.{k}"] if v == "tensor" else v) for k, v in keys.items()
        }
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
