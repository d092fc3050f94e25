"""Shared fixtures: one world per env per test session (worlds are cheap, IK warm-up is not), and
the graphics probe of the tests that render in the Rerun viewer."""

from __future__ import annotations

import functools
import glob
import os
import queue
import shutil
import signal
import subprocess
import threading
import time

import pytest

# `hap-gym train` re-runs itself under the portable float pin by default (`util.float_pin`): its
# numba kernels are then compiled for a generic x86-64, a second kernel cache that a cold run
# would compile inside the tests. The tests train on the host's path; `tests/test_float_pin.py`
# runs the pin itself.
os.environ.setdefault("HAP_GYM_FLOAT_PATH", "host")

from hap_gym.config.spec import load_env_spec
from hap_gym.scene.world import World
from hap_gym.viz.screenshot import missing_requirements, rerun_executable

#: what the screenshot tests need on Debian (Mesa's software Vulkan and the X server for
#: `rerun --screenshot-to`); named in every skip so that a skip says how to run them
GRAPHICS_INSTALL = "apt-get install xvfb mesa-vulkan-drivers"
#: where the Vulkan loader looks for drivers (ICD manifests), besides $VK_ICD_FILENAMES
VULKAN_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
#: how long the probe's headless viewer may take to report its adapter (about 0.5 s idle)
PROBE_TIMEOUT_S = 60.0
#: the line the terminal summary starts with (`.ci/run` greps it)
SUMMARY_PREFIX = "hap-gym screenshot tests:"


@pytest.fixture(scope="session")
def ur5_world():
    w = World(load_env_spec("bookshelf-ur5"))
    yield w
    w.close()


@pytest.fixture(scope="session")
def sawyer_world():
    w = World(load_env_spec("bookshelf-sawyer"))
    yield w
    w.close()


# --- graphics -----------------------------------------------------------------------------------
def _vulkan_drivers() -> list[str]:
    """The Vulkan driver manifests the loader would find (any vendor: a GPU's or Mesa's)."""
    named = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if named:
        return [f for f in named.split(os.pathsep) if os.path.isfile(f)]
    return [f for d in VULKAN_ICD_DIRS for f in sorted(glob.glob(os.path.join(d, "*.json")))]


@functools.cache
def viewer_graphics_problem() -> str | None:
    """Why the Rerun viewer cannot render here, or None if it can. Probed once per process:
    without a Vulkan driver manifest there is nothing to try (no cost); with one, the headless
    viewer is started and its log read until it names its graphics adapter (0.1-0.5 s) or
    panics ("No graphics adapter was found ..."), then stopped."""
    exe = rerun_executable()
    if exe is None:
        return "no rerun viewer next to this Python or on PATH (pip install rerun-sdk)"
    if not _vulkan_drivers():
        return f"no Vulkan driver (no ICD manifest in {', '.join(VULKAN_ICD_DIRS)})"
    cmd = [str(exe), "--headless", "--renderer", "vulkan", "--port", "0", "--hide-welcome-screen"]
    env = {**os.environ, "RERUN_APP_ONLY": "true", "RUST_BACKTRACE": "0"}
    # its own process group: the venv's `rerun` is a Python wrapper that starts the viewer
    # binary as a child, which killing the wrapper alone would leave running
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True, errors="replace", env=env, start_new_session=True,
    )  # fmt: skip
    lines: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)  # the viewer closed its log: it exited

    threading.Thread(target=read, daemon=True).start()
    deadline = time.monotonic() + PROBE_TIMEOUT_S
    seen: list[str] = []
    try:
        while True:
            try:
                line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return f"the headless viewer named no graphics adapter in {PROBE_TIMEOUT_S:.0f} s"
            if line is None:
                panic = [s for s in seen if "panicked" in s or "adapter" in s]
                why = (panic or seen or ["no output"])[-1].strip()
                return f"the headless viewer exits at start: {why[:200]}"
            seen.append(line)
            if "wgpu adapter backend" in line or "Headless viewer running" in line:
                return None
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the wrapper and the viewer
        except ProcessLookupError:
            pass
        proc.wait()


@pytest.fixture(scope="session")
def viewer_graphics() -> None:
    """Skip unless the Rerun viewer finds a graphics adapter (`viewer_graphics_problem`)."""
    problem = viewer_graphics_problem()
    if problem is not None:
        pytest.skip(f"needs a Vulkan graphics adapter: {problem} (Debian: {GRAPHICS_INSTALL})")


@pytest.fixture(scope="session")
def xvfb_graphics(viewer_graphics) -> None:
    """`viewer_graphics`, and what `screenshot` checks before it starts (`xvfb-run` for the
    viewer's window, Mesa's lavapipe driver), and the `xauth` that xvfb-run calls."""
    missing = missing_requirements()
    if shutil.which("xauth") is None:  # xvfb-run's, a recommendation of Debian's xvfb
        missing.append("xauth")
    if missing:
        pytest.skip(f"needs {', '.join(missing)} (Debian: {GRAPHICS_INSTALL})")


#: the marker every test that uses `viewer_graphics` gets at collection: the summary finds those
#: tests from their reports' keywords, which pytest-xdist's workers send to the controller (the
#: controller collects nothing itself)
GRAPHICS_MARK = "viewer_graphics"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", f"{GRAPHICS_MARK}: needs the Rerun viewer's graphics")


def pytest_sessionstart(session: pytest.Session) -> None:
    """On a fresh kernel cache, compile every numba kernel first, one process per core
    (`hap_gym.precompile`): otherwise each xdist worker and each CLI subprocess of a test
    compiles the same kernels at once. Runs in the controller (or the one process), before the
    workers start; a warm cache skips it."""
    from hap_gym.util import numba_cache

    if hasattr(session.config, "workerinput") or not numba_cache.fresh:
        return
    from hap_gym.precompile import precompile

    try:
        line = f"hap-gym: compiled the numba kernels in {precompile():.0f} s (hap_gym.precompile)"
    except RuntimeError as e:  # the tests then compile what they need, and fail where it breaks
        line = f"hap-gym: hap_gym.precompile failed, the tests compile their kernels: {e}"
    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None:
        tr.write_line(line)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for it in items:
        if "viewer_graphics" in getattr(it, "fixturenames", ()):
            it.add_marker(GRAPHICS_MARK)


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:  # noqa: ANN001
    """One line saying whether the screenshot tests ran, so that a green run shows a skip."""
    reports = [
        (kind, rep)
        for kind in ("passed", "failed", "skipped", "error")
        for rep in terminalreporter.stats.get(kind, [])
        if GRAPHICS_MARK in getattr(rep, "keywords", {})
    ]
    names = list(dict.fromkeys(rep.nodeid for _, rep in reports))
    if not names:
        return
    outcome: dict[str, str] = {}
    reasons: list[str] = []
    for kind, rep in reports:
        if outcome.get(rep.nodeid) not in ("failed", "error"):
            outcome[rep.nodeid] = kind
        if kind == "skipped" and isinstance(rep.longrepr, tuple):
            reasons.append(str(rep.longrepr[2]).removeprefix("Skipped: "))
    skipped = [n for n in names if outcome.get(n) == "skipped"]
    ran = [n for n in names if outcome.get(n) in ("passed", "failed", "error")]
    counts = ", ".join(
        f"{k} {sum(v == k for v in outcome.values())}" for k in ("passed", "failed", "error")
    )
    if ran:
        terminalreporter.write_line(
            f"{SUMMARY_PREFIX} ran {len(ran)} of {len(names)} ({counts}): " + ", ".join(ran)
        )
    if skipped:
        why = "; ".join(dict.fromkeys(reasons)) or "no reason given"
        terminalreporter.write_line(
            f"{SUMMARY_PREFIX} skipped {len(skipped)} of {len(names)}: {why}"
        )
