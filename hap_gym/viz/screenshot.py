"""Render a trace in the Rerun viewer to a PNG, headless: the viewer under Xvfb with Mesa's
software Vulkan (Debian: `apt-get install xvfb mesa-vulkan-drivers`).

    python -m hap_gym.viz.screenshot runs/demo.rrd docs/trace.png [--size 1920x1080]
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys
from pathlib import Path

VULKAN_ICDS = "/usr/share/vulkan/icd.d/lvp_icd.*.json"  # Mesa's lavapipe (mesa-vulkan-drivers)


def rerun_executable() -> Path | None:
    """The `rerun` viewer next to this Python (the venv's), else the one on PATH."""
    exe = Path(sys.executable).with_name("rerun")
    if exe.exists():
        return exe
    found = shutil.which("rerun")
    return Path(found) if found else None


def missing_requirements() -> list[str]:
    """The packages a headless screenshot needs that this machine lacks (empty: none)."""
    missing = []
    if shutil.which("xvfb-run") is None:
        missing.append("xvfb (xvfb-run)")
    if not glob.glob(VULKAN_ICDS):
        missing.append("mesa-vulkan-drivers (lavapipe ICD)")
    if rerun_executable() is None:
        missing.append("rerun-sdk (the rerun viewer)")
    return missing


def screenshot(rrd: Path, out: Path, size: str = "1920x1080", timeout_s: float = 300.0) -> Path:
    """Open `rrd` in the viewer at `size` (logical points, scale factor 1) and save its first
    rendered frames to `out`."""
    missing = missing_requirements()
    if missing:
        raise RuntimeError(f"screenshot needs {', '.join(missing)}")
    rrd, out = Path(rrd), Path(out)
    if not rrd.is_file():
        raise FileNotFoundError(f"no trace at {rrd}")
    w, _, h = size.partition("x")
    if not (w.isdigit() and h.isdigit()):
        raise ValueError(f"size must be WIDTHxHEIGHT, got {size!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)
    cmd = [
        "xvfb-run",
        "-a",
        "-s",
        # the screen is twice the window: the pointer starts at its centre, off the window,
        # where it shows no hover tooltip
        f"-screen 0 {2 * int(w) + 64}x{2 * int(h) + 64}x24",
        str(rerun_executable()),
        "--renderer",
        "vulkan",
        "--window-size",
        size,
        "--screenshot-to",
        str(out),
        str(rrd),
    ]
    env = {**os.environ, "WINIT_X11_SCALE_FACTOR": "1"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0 or not out.is_file():
        tail = "\n".join((proc.stderr or proc.stdout).splitlines()[-5:])
        raise RuntimeError(f"rerun --screenshot-to failed (exit {proc.returncode}):\n{tail}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rrd", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--size", default="1920x1080", help="viewer window, logical points")
    args = p.parse_args(argv)
    print(screenshot(args.rrd, args.out, args.size))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
