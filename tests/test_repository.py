"""The tree is portable: nothing tracked points at one machine's folders.

A clone on another machine has none of this machine's folders, so a tracked symlink dangles there and a stored
absolute path names a folder that does not exist.
"""

import pathlib
import re
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent

# An absolute path into a home, work or temporary folder: one of the root's folders home, root, work, tmp, Users or
# var/folders (macOS's temporary folders), or a Windows C:\Users. A path such as "ur3_gym/tmp/x" is not absolute:
# the character before the slash must not belong to a path.
ABSOLUTE = re.compile(r"(?<![\w.~/-])(/(home|root|work|tmp|Users|var/folders)/[\w.-]+|[A-Za-z]:\\Users\\\w+)")


def _tracked() -> list[tuple[str, str]]:
    """``(mode, path)`` of every file git tracks."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-s"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [(line.split()[0], line.split("\t", 1)[1]) for line in out.splitlines()]


def test_no_tracked_symlink():
    links = [path for mode, path in _tracked() if mode == "120000"]
    assert not links, f"tracked symlinks (they dangle in another clone): {links}"


def test_no_tracked_text_file_holds_an_absolute_path():
    found = []
    for mode, path in _tracked():
        file = ROOT / path
        if mode == "120000" or not file.is_file():
            continue
        data = file.read_bytes()
        if b"\0" in data[:8192]:  # binary (PNG, zip, npz)
            continue
        text = data.decode("utf-8", errors="replace")
        found += [f"{path}: {m.group(0)}" for m in ABSOLUTE.finditer(text)]
    assert not found, "absolute paths of one machine in tracked files:\n" + "\n".join(found[:20])


def _root(*parts: str) -> str:
    """``/parts[0]/parts[1]/...``: the examples are joined here, so that this file holds no machine path itself."""
    return "/" + "/".join(parts)


@pytest.mark.parametrize(
    "text, absolute",
    [(_root("work", "wt", "runs", "a"), True), (_root("tmp", "x"), True), (f"see {_root('home', 'me', 'run')}", True),
     (f'"{_root("root", ".cache")}"', True), ("ur3_gym/tmp/x", False), ("runs/ablation/a", False),
     ("https://x.org/home/page", False), ("~/work/x", False)],
)  # fmt: skip
def test_the_absolute_path_pattern(text, absolute):
    assert bool(ABSOLUTE.search(text)) is absolute


def test_result_writers_store_paths_relative_to_where_they_run(tmp_path, monkeypatch):
    from ur3_gym.cliutil import portable_path

    monkeypatch.chdir(tmp_path)
    assert portable_path(tmp_path / "runs" / "a") == "runs/a"  # absolute, under the folder: made relative
    assert portable_path("runs/a") == "runs/a"
    outside = tmp_path.parent / "elsewhere"
    assert portable_path(outside) == str(outside)  # not under it: as given (the test above would then fail)
