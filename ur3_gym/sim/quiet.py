"""Importing PyBullet without its ``pybullet build time ...`` banner on the process's stderr.

A library module: the training VecEnv's subprocess workers call it as well as the command-line tools
(``ur3_gym.cliutil`` re-exports it and builds ``quiet_native_stdout`` on it).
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
    free and print nothing. Call it in every process that builds PyBullet envs (SubprocVecEnv workers too).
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
