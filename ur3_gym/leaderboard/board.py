"""Where a board lives: its folder (``leaderboard.json`` and the evaluations), its shipped models, its renderings.

The package names no folder of a repository: the command line (``baselines/leaderboard.py``) passes its own
(``baselines/results/leaderboard``, ``baselines/models``, ``baselines/RESULTS.md``, ``README.md``) as a
``BoardPaths``.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass

from ur3_gym.leaderboard.entries import TEST_SUITE
from ur3_gym.leaderboard.tracks import get_track

__all__ = ["BOARD_FILE", "NEAR_FOLDER", "BoardPaths", "read_board", "table_folder", "write_board"]

BOARD_FILE = "leaderboard.json"
NEAR_FOLDER = "near_singular"  # the near-singular suite's evaluations (<board>/near_singular/<track>/<task>/)


@dataclass(frozen=True)
class BoardPaths:
    """The folders and the file a board reads and writes.

    Attributes:
        out: The board's folder: ``leaderboard.json``, ``engines.json``, the kept runs' ``curves/`` and every
            evaluation (``table_folder``).
        models: The shipped models' folder (``leaderboard/`` and ``near_singular/`` under it).
        results_md: The RESULTS.md whose generated sections (the leaderboard, engines, near-singular, submissions)
            the board rewrites.
        readme: The README whose headline table the board rewrites (None: none).
    """

    out: pathlib.Path
    models: pathlib.Path
    results_md: pathlib.Path
    readme: pathlib.Path | None = None

    @property
    def board_file(self) -> pathlib.Path:
        """The stored board, ``out / leaderboard.json``."""
        return self.out / BOARD_FILE


def table_folder(out: pathlib.Path, track: str, sim: str, env_id: str, suite: str = TEST_SUITE) -> pathlib.Path:
    """The evaluation of one table under the board's folder ``out``: its controllers' and scored agents' episodes.

    The test suite's ``<track folder>/<sim>/<task>/``, the near-singular suite's ``near_singular/<track>/<task>/``
    (the main backend's); an agent added alone has its own under it (``adding.ENTRIES``).
    """
    if suite == TEST_SUITE:
        return out / get_track(track).folder / sim / env_id
    return out / NEAR_FOLDER / get_track(track).name / env_id


def read_board(out: pathlib.Path) -> dict:
    """The stored board of the folder ``out`` (``leaderboard.json``)."""
    return json.loads((out / BOARD_FILE).read_text())


def write_board(out: pathlib.Path, data: dict) -> pathlib.Path:
    """Write ``data`` as the folder's ``leaderboard.json`` (indented, one newline at the end); its path."""
    path = out / BOARD_FILE
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path
