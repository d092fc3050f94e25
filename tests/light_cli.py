"""Run `hap_gym.cli.main(argv)` in a fresh interpreter and report which heavy modules it imported:
commands that only read saved files must not load the simulator or the training stack."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("pybullet", "torch", "hap_gym.runner")


def run_fresh(argv: list[str]) -> tuple[int, list[str], str]:
    """(exit code, the heavy modules imported, stdout before the probe's own line)."""
    probe = (
        "import sys; from hap_gym.cli import main; "
        f"code = main({argv!r}); "
        f"heavy = sorted(m for m in {HEAVY!r} if m in sys.modules); "
        "print('HEAVY', heavy, code)"
    )
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "pybullet build time" not in run.stdout + run.stderr
    *out, last = run.stdout.splitlines()
    tag, rest = last.split(" ", 1)
    assert tag == "HEAVY", last
    heavy_text, code = rest.rsplit(" ", 1)
    heavy = [h.strip(" '") for h in heavy_text.strip("[]").split(",") if h.strip(" '")]
    return int(code), heavy, "\n".join(out) + ("\n" if out else "")
