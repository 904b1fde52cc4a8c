"""Provenance of a run or a sweep: the code's git commit and the versions it ran with."""

from __future__ import annotations

import functools
import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path

_VERSION_PACKAGES = (
    "online-gpis",
    "numpy",
    "scipy",
    "torch",
    "gpytorch",
    "pytorch-mppi",
    "pybullet",
    "mujoco",
    "dm-control",
    "ray",
)


@functools.cache
def git_sha() -> str | None:
    """The commit of the code this process runs (``-dirty`` when its tracked files differed from
    it): read once, at the first call, and kept, since a process keeps the modules it imported
    while the checkout may move on under it (a long in-process sweep while the code is edited)."""
    return _read_git_sha()


def _read_git_sha() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10
        )
        if sha.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict[str, str | None]:
    """Python, platform and installed versions of the packages a run depends on."""
    v: dict[str, str | None] = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in _VERSION_PACKAGES:
        try:
            v[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            v[pkg] = None
    return v


