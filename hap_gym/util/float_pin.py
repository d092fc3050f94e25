"""The portable floating-point path: the environment under which `hap-gym train` runs by default,
so that one command trains the same weights on any x86-64 CPU.

A PPO run is chaotic: one ulp of difference anywhere (a GEMM's summation order, an `exp`'s last
bit, a vectorised reduction) samples another action some time later, and the run diverges. Each
of the run's arithmetic libraries picks its code path from the CPU it runs on, so the same
command trained other weights on another machine (README: "Bit for bit, and on which CPU"). The
pin takes every one of them down to a path that every x86-64 CPU runs the same way:

- MKL (torch's GEMMs): `MKL_CBWR=COMPATIBLE`, MKL's conditional numerical reproducibility
  mode that gives the same results on Intel and AMD CPUs; one MKL/OpenMP thread.
- torch's own kernels: `ATEN_CPU_CAPABILITY=default` (no AVX2/AVX-512 variants); oneDNN at SSE4.1.
- numba (the envs' kernels): `NUMBA_CPU_NAME=generic`, so LLVM emits no CPU-specific
  instructions (no FMA contraction, no wider vector reductions); its cache keeps these kernels
  beside the host's.
- numpy: every dispatched SIMD target off (`NPY_DISABLE_CPU_FEATURES`), so only its compiled
  baseline runs.
- glibc's libm (`exp`, `log`, `pow`, `sin`, ... as numba, torch's default kernels and PyBullet
  call them): `GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,...` masks the features its ifunc
  variants are chosen by, so the SSE2 variants run. The loader reads it at start-up, which is why
  the pin needs a new process (`run_pinned`) rather than setting variables in this one.

`float_path` in a policy manifest records the pin and what each library reports.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Mapping, Sequence

#: the glibc CPU features whose ifunc variants (libm's FMA/AVX2 `exp`, `log`, `pow`, `sin`, ...)
#: the pin masks
GLIBC_MASKED = ("AVX2", "FMA", "FMA4", "AVX512F", "AVX512VL", "AVX512BW", "AVX512DQ")
GLIBC_HWCAPS = "glibc.cpu.hwcaps=" + ",".join("-" + f for f in GLIBC_MASKED)

#: the variables the pin sets, with their values (numpy's list is filled in by `pinned_environ`
#: from the installed numpy's dispatch targets)
PORTABLE: dict[str, str] = {
    "MKL_CBWR": "COMPATIBLE",
    "MKL_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "ATEN_CPU_CAPABILITY": "default",
    "ONEDNN_MAX_CPU_ISA": "SSE41",
    "NUMBA_CPU_NAME": "generic",
    "NUMBA_CPU_FEATURES": "",
}
#: what `--float-path` accepts: the pin (default) or the CPU's own widest paths
CHOICES = ("portable", "host")
#: the variable that sets `--float-path`'s default (the test suite sets "host")
DEFAULT_VARIABLE = "HAP_GYM_FLOAT_PATH"


def numpy_dispatch_targets() -> list[str]:
    """The SIMD targets the installed numpy dispatches to above its baseline (all of them, not
    only this CPU's: disabling one the CPU lacks is a no-op)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__

    return list(__cpu_dispatch__)


def _tunables(current: str | None) -> str:
    """`GLIBC_TUNABLES` with the pin's hwcaps entry in place of any other (other tunables kept)."""
    kept = [t for t in (current or "").split(":") if t and not t.startswith("glibc.cpu.hwcaps=")]
    return ":".join([*kept, GLIBC_HWCAPS])


def pinned_environ(environ: Mapping[str, str]) -> dict[str, str]:
    """`environ` with the portable pin's variables set."""
    env = dict(environ)
    env.update(PORTABLE)
    env["NPY_DISABLE_CPU_FEATURES"] = " ".join(numpy_dispatch_targets())
    env["GLIBC_TUNABLES"] = _tunables(environ.get("GLIBC_TUNABLES"))
    return env


def is_pinned(environ: Mapping[str, str]) -> bool:
    """Whether `environ` (a process's environment as it started) carries the whole pin."""
    want = pinned_environ(environ)
    keys = (*PORTABLE, "NPY_DISABLE_CPU_FEATURES")
    return all(environ.get(k) == want[k] for k in keys) and GLIBC_HWCAPS in (
        environ.get("GLIBC_TUNABLES") or ""
    ).split(":")


def default_choice(environ: Mapping[str, str] = os.environ) -> str:
    """`--float-path`'s default: `$HAP_GYM_FLOAT_PATH` if set (checked), else "portable"."""
    value = environ.get(DEFAULT_VARIABLE) or "portable"
    if value not in CHOICES:
        raise ValueError(f"${DEFAULT_VARIABLE}={value!r}: expected one of {', '.join(CHOICES)}")
    return value


def run_pinned(argv: Sequence[str], drop: Sequence[str] = ()) -> int:
    """Run `argv` in a new process under the pin, without the variables `drop` (stdin, stdout
    and stderr shared with this one); returns its exit status (128 + the signal's number if a
    signal ended it)."""
    env = {k: v for k, v in pinned_environ(os.environ).items() if k not in drop}
    try:
        rc = subprocess.call(list(argv), env=env)
    except KeyboardInterrupt:
        return 130
    return 128 - rc if rc < 0 else rc
