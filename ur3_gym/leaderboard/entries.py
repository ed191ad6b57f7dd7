"""The board's entries: one agent's statistics on one table, the unit the board stores, adds and replaces.

``leaderboard.json``'s ``entries`` is a list of entries. An entry is a table row (``rows.table_row``: its label,
its kind, the statistics over all references, the hard ones and their two parts, the step times) with the fields
that say whose and where it is:

* ``agent``: a controller's spec, a learner's kind (``runs.agent_kind``, ``runs.student_kind``) or a submission's
  name; ``track``, ``env_id`` (the task), ``sim`` (the backend) and ``suite`` (``test`` or ``near-singular-test``)
  name its table. An entry's key is ``(agent, track, env_id, sim, suite)`` (``entry_key``); a learner with
  several seeds has two entries of one key, its chosen seed's and its seeds pooled (``kind`` tells them apart);
* ``source``: ``controller``, ``run`` or ``submission``;
* a run's entry: ``runs`` (the run folders' names it scores: the chosen seed's, or every seed pooled), ``seeds``
  and ``model`` (``{"path", "sha256"}``: the shipped file, the chosen seed's model); a submission's:
  ``submission`` (its ``submission.json``) and ``model`` where its spec names a file;
* ``versions``: the library versions it was scored with.

Scoring an agent replaces the entries of its key only (``merge_entries``); every other entry stays as stored, byte
for byte.
"""

from __future__ import annotations

import hashlib
import pathlib
from collections.abc import Iterable

from ur3_gym.names import portable_path

__all__ = ["ENTRIES_KEY", "NEAR_SUITE", "SOURCES", "SUITES", "TEST_SUITE", "entries_of", "entry_key", "make_entry",
           "merge_entries", "model_info", "spec_file", "suite_entries", "table_of"]  # fmt: skip

ENTRIES_KEY = "entries"  # leaderboard.json's list of entries
TEST_SUITE = "test"
NEAR_SUITE = "near-singular-test"
SUITES = (TEST_SUITE, NEAR_SUITE)  # in the order the board renders them
SOURCES = ("controller", "run", "submission")
_KEY_FIELDS = ("agent", "track", "env_id", "sim", "suite", "source")


def entry_key(entry: dict) -> tuple[str, str, str, str, str]:
    """An entry's key: (agent, track, task, backend, suite); a learner's chosen and pooled entries share it."""
    return entry["agent"], entry["track"], entry["env_id"], entry["sim"], entry["suite"]


def table_of(entry: dict) -> tuple[str, str, str, str]:
    """The table an entry stands in: (track, task, backend, suite)."""
    return entry["track"], entry["env_id"], entry["sim"], entry["suite"]


def entries_of(data: dict) -> list[dict]:
    """A stored board's entries.

    Raises:
        ValueError: A board of the layout before the entries (``rows`` and ``near_singular.json``): convert it
            once with ``ur3_gym.leaderboard.migration.migrate``.
    """
    if ENTRIES_KEY not in data and "rows" in data:
        raise ValueError("a leaderboard.json of rows, not entries: convert it once with "
                         "ur3_gym.leaderboard.migration.migrate(BoardPaths(...))")  # fmt: skip
    return data.get(ENTRIES_KEY, [])


def suite_entries(data: dict, suite: str = TEST_SUITE) -> list[dict]:
    """The board's entries of one suite, in the board's order."""
    return [e for e in entries_of(data) if e["suite"] == suite]


def make_entry(row: dict, suite: str, source: str, agent: str, **extra) -> dict:
    """An entry from a table row (with its ``track``, ``env_id`` and ``sim``): the key fields first, then the row's.

    Args:
        row: The row (``rows.table_row`` with its table's ``track``, ``env_id`` and ``sim``).
        suite: ``test`` or ``near-singular-test``.
        source: ``controller``, ``run`` or ``submission``.
        agent: The controller's spec, the learner's kind or the submission's name.
        **extra: More fields (``runs``, ``model``, ``submission``, ``versions``), after the row's.
    """
    if source not in SOURCES:
        raise ValueError(f"an entry's source: expected one of {SOURCES}, got {source!r}")
    head = {"agent": agent, "track": row["track"], "env_id": row["env_id"], "sim": row["sim"], "suite": suite,
            "source": source}  # fmt: skip
    body = {k: v for k, v in row.items() if k not in _KEY_FIELDS}
    return {**head, **body, **extra}


def merge_entries(stored: list[dict], new: Iterable[dict], by_kind: bool = False, order=None) -> list[dict]:
    """The stored entries with ``new`` in place of those of the same key; every other entry as it was.

    A new entry takes the place of the first stored entry it replaces; an entry of a new key goes after the last
    entry of its table, or (a new table) before the first table of a later task in ``order``, else at the end.

    Args:
        stored: The stored entries.
        new: The entries scored now.
        by_kind: Replace only the stored entries of the same key and ``kind`` (a rescore of one seed of each
            kind keeps the stored pooled entries); by default every stored entry of a new entry's key.
        order: The tasks' order (``ur3_gym.ENV_IDS``) for a new table's place; None: at the end.
    """
    new = list(new)

    def ident(e):
        return (*entry_key(e), e["kind"]) if by_kind else entry_key(e)

    replaced = {ident(e) for e in new}
    out: list[dict | None] = []
    slots: dict[tuple, int] = {}  # the place of each replaced key's first stored entry
    for e in stored:
        if ident(e) in replaced:
            slots.setdefault(ident(e), len(out))
            out.append(None)
        else:
            out.append(e)
    pending: dict[int, list[dict]] = {}
    rest = []
    for e in new:
        if ident(e) in slots:
            pending.setdefault(slots[ident(e)], []).append(e)
        else:
            rest.append(e)
    merged = []
    for i, e in enumerate(out):
        merged += pending.get(i, [])
        if e is not None:
            merged.append(e)
    for e in rest:
        _insert(merged, e, order)
    return merged


def _insert(entries: list[dict], entry: dict, order) -> None:
    """Put ``entry`` after the last entry of its table, or where its task's tables begin, or at the end."""
    at = [i for i, e in enumerate(entries) if table_of(e) == table_of(entry)]
    if at:
        entries.insert(at[-1] + 1, entry)
        return
    rank = {env_id: i for i, env_id in enumerate(order or ())}
    if entry["env_id"] in rank:
        mine = rank[entry["env_id"]]
        later = [i for i, e in enumerate(entries) if e["suite"] == entry["suite"]
                 and rank.get(e["env_id"], len(rank)) > mine]  # fmt: skip
        if later:
            entries.insert(later[0], entry)
            return
    entries.append(entry)


def model_info(path: str | pathlib.Path) -> dict:
    """A model file as an entry names it: its path (``names.portable_path``) and its SHA-256."""
    path = pathlib.Path(path)
    return {"path": portable_path(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def spec_file(spec: str) -> pathlib.Path | None:
    """The file a policy spec names (``onnx:FILE``, ``ppo:FILE.zip``) where it is one, else None."""
    _, _, rest = spec.partition(":")
    path = pathlib.Path(rest.split(":", 1)[0]) if rest else None
    return path if path is not None and path.suffix and path.is_file() else None
