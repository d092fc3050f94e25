"""Keep PyBullet's C-level banners ("pybullet build time", "argv[0]=") off stdout, which carries
JSON for the CLI."""

from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def c_stdout_to_stderr():
    """Redirect file descriptor 1 to stderr for the duration (C printf included)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
