"""Importing PyBullet without its ``pybullet build time ...`` banner on the process's stderr.

The PyBullet backend's per-process preparation (its registry entry's ``preparation``: ``ur3_gym.sim.prepare``),
and what the kinematic backend's renderer runs before it first imports PyBullet. No module outside
``ur3_gym.sim`` calls it: they prepare the backends through the registry.
"""

from __future__ import annotations

import importlib
import os
import sys

__all__ = ["import_pybullet_quietly"]


def import_pybullet_quietly() -> None:
    """Import PyBullet (through ``ur3_gym.sim.bullet``, its one importer) with fd 2 on the null device.

    PyBullet's C code writes ``pybullet build time ...`` to the process's stderr (fd 2, unbuffered) when it
    is imported; importing it once here, first, keeps that line out of a command's stderr. Later imports are
    free and print nothing; a call once PyBullet is imported returns at once.
    """
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        importlib.import_module("ur3_gym.sim.bullet")
    finally:
        os.dup2(saved, 2)
        os.close(saved)
