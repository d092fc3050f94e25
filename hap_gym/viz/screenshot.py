"""Render a trace in the Rerun viewer to a PNG, headless: the viewer under Xvfb with Mesa's
software Vulkan (Debian: `apt-get install xvfb mesa-vulkan-drivers`).

    python -m hap_gym.viz.screenshot runs/demo.rrd docs/trace.png [--size 1920x1080]
    python -m hap_gym.viz.screenshot runs/demo.rrd docs/scene.png --scene bookshelf-ur5:hap

`--scene ENV:ROOT` replaces the trace's blueprint by one 3D view of ROOT and its legend.
The PNG has the viewer's pixel density (2 pixels per point under Xvfb); `--width` resizes it.

`rerun --screenshot-to` shows the first frames, at the start of the default timeline (the
blueprint cannot place the time cursor). `--at SECONDS` instead drives a headless viewer
through the SDK's (experimental) `rerun.Viewer`: open the trace, move the cursor of
`--timeline` (default `episode 0`) to SECONDS, save the screenshot.
"""

from __future__ import annotations

import argparse
import glob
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


def screenshot(
    rrd: Path,
    out: Path,
    size: str = "1920x1080",
    blueprint: Path | None = None,
    width: int | None = None,
    timeout_s: float = 300.0,
) -> Path:
    """Open `rrd` (and a `.rbl` blueprint, if given) in the viewer at `size` (logical points)
    and save its first rendered frames to `out`, resized to `width` pixels if given."""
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
        # the window takes 2 pixels per point: on a screen 4x its points the pointer starts at
        # the screen's centre, off the window, where it shows no hover tooltip
        f"-screen 0 {4 * int(w) + 64}x{4 * int(h) + 64}x24",
        str(rerun_executable()),
        "--renderer",
        "vulkan",
        "--window-size",
        size,
        "--screenshot-to",
        str(out),
        str(rrd),
        *([str(blueprint)] if blueprint is not None else []),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0 or not out.is_file():
        tail = "\n".join((proc.stderr or proc.stdout).splitlines()[-5:])
        raise RuntimeError(f"rerun --screenshot-to failed (exit {proc.returncode}):\n{tail}")
    if width is not None:
        from PIL import Image

        img = Image.open(out)
        img.resize((width, round(img.height * width / img.width)), Image.LANCZOS).save(out)
    return out


def screenshot_at(
    rrd: Path,
    out: Path,
    seconds: float,
    timeline: str = "episode 0",
    size: str = "1920x1080",
    width: int | None = None,
    settle_s: float = 2.0,
) -> Path:
    """Like `screenshot`, with the time cursor of `timeline` at `seconds`: a headless viewer
    (no X server needed) driven through `rerun.Viewer`."""
    import socket
    import time

    import rerun as rr

    exe = rerun_executable()
    if exe is None:
        raise RuntimeError("screenshot needs rerun-sdk (the rerun viewer)")
    rrd, out = Path(rrd).resolve(), Path(out).resolve()
    if not rrd.is_file():
        raise FileNotFoundError(f"no trace at {rrd}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)
    with socket.socket() as sock:  # a free port for the viewer's server
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    viewer = rr.Viewer.spawn(
        headless=True,
        port=port,
        executable_path=str(exe),
        extra_args=["--renderer", "vulkan", "--window-size", size],
    )
    try:
        viewer.open(str(rrd))
        time.sleep(settle_s)  # the blueprint and data arrive after open() returns
        viewer.set_time(timeline, duration=float(seconds), play_state="paused")
        time.sleep(settle_s)
        viewer.save_screenshot(str(out))
    finally:
        viewer.quit()
    if not out.is_file():
        raise RuntimeError(f"the viewer saved no screenshot to {out}")
    if width is not None:
        from PIL import Image

        img = Image.open(out)
        img.resize((width, round(img.height * width / img.width)), Image.LANCZOS).save(out)
    return out


def scene_blueprint_file(rrd: Path, env: str, root: str, out: Path) -> Path:
    """A `.rbl` holding `scene_blueprint` for env spec `env` and entity root `root` of the
    trace `rrd` (its subspace count read from the trace's subspace annotation context)."""
    from rerun.chunk import RrdReader

    from hap_gym.config.spec import load_env_spec
    from hap_gym.viz.blueprint import scene_blueprint

    n_classes = None
    for ch in RrdReader(rrd).store().stream():
        batch = ch.to_record_batch()
        if ch.entity_path == f"/{root}/tasks/subspace" and "AnnotationContext:context" in (
            batch.schema.names
        ):
            (ctx,) = batch.column("AnnotationContext:context").to_pylist()[-1:]
            n_classes = len(ctx[0] if ctx and isinstance(ctx[0], list) else ctx)
    if n_classes is None:
        raise ValueError(f"{rrd}: no entity root /{root} with task subspaces")
    scene_blueprint(root, load_env_spec(env), n_classes - 1).save("hap-gym", str(out))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rrd", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--size", default="1920x1080", help="viewer window, logical points")
    p.add_argument("--width", type=int, help="resize the PNG to this many pixels wide")
    p.add_argument("--scene", metavar="ENV:ROOT", help="only ROOT's 3D view and legend")
    p.add_argument("--at", type=float, metavar="SECONDS", help="time cursor (headless viewer)")
    p.add_argument("--timeline", default="episode 0", help="the timeline --at refers to")
    args = p.parse_args(argv)
    if args.at is not None:
        if args.scene:
            p.error("--at and --scene cannot be combined")
        print(screenshot_at(args.rrd, args.out, args.at, args.timeline, args.size, args.width))
        return 0
    blueprint = None
    if args.scene:
        env, sep, root = args.scene.partition(":")
        if not (sep and env and root):
            p.error(f"--scene must be ENV:ROOT, got {args.scene!r}")
        blueprint = scene_blueprint_file(args.rrd, env, root, args.out.with_suffix(".rbl"))
    try:
        print(screenshot(args.rrd, args.out, args.size, blueprint, args.width))
    finally:
        if blueprint is not None:
            blueprint.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
