"""Where a board lives: its folder (``leaderboard.json`` and the evaluations), its shipped models, its RESULTS.md.

The package names no folder of a repository: the command line (``baselines/leaderboard.py``) passes its own
(``baselines/results/leaderboard``, ``baselines/models``, ``baselines/RESULTS.md``) as a ``BoardPaths``.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass

__all__ = ["BOARD_FILE", "BoardPaths", "read_board", "write_board"]

BOARD_FILE = "leaderboard.json"


@dataclass(frozen=True)
class BoardPaths:
    """The folders and the file a board reads and writes.

    Attributes:
        out: The board's folder: ``leaderboard.json``, ``engines.json``, ``near_singular.json`` and every
            evaluation (``<track folder>/<sim>/<task>/``).
        models: The shipped models' folder (``leaderboard/`` and ``near_singular/`` under it).
        results_md: The RESULTS.md whose generated sections (engines, near-singular) the board rewrites.
    """

    out: pathlib.Path
    models: pathlib.Path
    results_md: pathlib.Path

    @property
    def board_file(self) -> pathlib.Path:
        """The stored board, ``out / leaderboard.json``."""
        return self.out / BOARD_FILE


def read_board(out: pathlib.Path) -> dict:
    """The stored board of the folder ``out`` (``leaderboard.json``)."""
    return json.loads((out / BOARD_FILE).read_text())


def write_board(out: pathlib.Path, data: dict) -> pathlib.Path:
    """Write ``data`` as the folder's ``leaderboard.json`` (indented, one newline at the end); its path."""
    path = out / BOARD_FILE
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path
