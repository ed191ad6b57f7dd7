"""The tables a tracking core holds per env: the reference tables (``TableBank``) and the realism draws.

``TableBank`` keeps the fixed reference and each env's own, ``EpisodeTables`` the per-step draws of the realism
terms (joint noise, delay jitter, tracker noise), both grown to the longest episode; ``rows_at`` reads one row of
each env's table.
"""

from __future__ import annotations

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.env import laws as tracking
from ur3_gym.realism import EpisodeArrays

__all__ = ["EpisodeTables", "TableBank", "rows_at"]


def rows_at(table: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Row k[i] of env i's table (N, length, d), (N, d): a take on the flat view, cheaper than two index arrays."""
    n, length = table.shape[:2]
    return np.take(table.reshape(n * length, -1), np.arange(n) * length + k, axis=0)


class TableBank:
    """Reference tables of a batch: slot 0 holds the fixed reference, slot i + 1 env i's own (random or user).

    Positions, quaternions and twists only (13 float64 an instant, what a step reads); the start pose is read
    from the table being written, not kept.
    """

    def __init__(self, fixed: tracking.ReferenceTable) -> None:
        self.fixed = fixed
        self.p, self.Q, self.twist = fixed.p[None], fixed.Q[None], fixed.twist[None]

    @property
    def length(self) -> int:
        """Instants per slot."""
        return self.p.shape[1]

    def ensure(self, n_slots: int, length: int) -> None:
        """Grow to ``n_slots`` slots of ``length`` instants each (new room filled with the fixed table)."""
        if self.p.shape[0] >= n_slots and self.length >= length:
            return
        old_slots, old_len = self.p.shape[:2]  # read before the loop replaces p
        slots, new_len = max(n_slots, old_slots), max(length, old_len)
        for name, width in (("p", 3), ("Q", 4), ("twist", 6)):
            grown = np.zeros((slots, new_len, width))
            grown[:] = np.pad(getattr(self.fixed, name), ((0, new_len - len(self.fixed.p)), (0, 0)), mode="edge")
            grown[:old_slots, :old_len] = getattr(self, name)
            setattr(self, name, grown)

    def write(self, slot: int, table: tracking.ReferenceTable) -> None:
        """Put ``table`` in ``slot``."""
        n = len(table.p)
        self.ensure(slot + 1, n)
        self.p[slot, :n], self.Q[slot, :n], self.twist[slot, :n] = table.p, table.Q, table.twist

    def write_many(self, slots: np.ndarray, table: tracking.ReferenceTable) -> None:
        """Put the tables of a batch (``tracking.tabulate_references``: (B, n + 1, ...) arrays) in ``slots`` (B,)."""
        n = table.p.shape[1]
        self.ensure(int(slots.max()) + 1, n)
        self.p[slots, :n], self.Q[slots, :n], self.twist[slots, :n] = table.p, table.Q, table.twist

    def pose(self, slot: int, k: int) -> np.ndarray:
        """The desired pose (4, 4) of ``slot`` at instant k."""
        T = np.eye(4)
        T[:3, :3] = kin.rotation_from_quaternion(self.Q[slot, k])
        T[:3, 3] = self.p[slot, k]
        return T

    @property
    def nbytes(self) -> int:
        """Memory held by the tables [bytes]."""
        return self.p.nbytes + self.Q.nbytes + self.twist.nbytes


class EpisodeTables:
    """The per-step realism draws of N envs, (N, length, ...) arrays grown to the longest episode."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.joint_noise: np.ndarray | None = None
        self.delay_jitter: np.ndarray | None = None
        self.pose_noise: np.ndarray | None = None

    def write(self, i: int, draws: EpisodeArrays) -> None:
        """Put env i's draws of an episode in its row, growing the tables to their length."""
        for name in ("joint_noise", "delay_jitter", "pose_noise"):
            table = getattr(draws, name)
            if table is None:
                continue
            held = getattr(self, name)
            if held is None or held.shape[1] < len(table):
                grown = np.zeros((self.n, len(table), *table.shape[1:]))
                if held is not None:
                    grown[:, : held.shape[1]] = held
                setattr(self, name, grown)
                held = grown
            held[i, : len(table)] = table

    def get_state(self) -> dict:
        """A copy of the tables, for ``set_state``."""
        return {k: None if getattr(self, k) is None else getattr(self, k).copy()
                for k in ("joint_noise", "delay_jitter", "pose_noise")}

    def set_state(self, state: dict) -> None:
        """Restore ``get_state()``."""
        for key, value in state.items():
            setattr(self, key, None if value is None else value.copy())
