"""Every extra installs what its documented use imports.

For each extra of ``pyproject.toml``, the modules that its guide's commands and blocks import, lazily ones
included (Minari's default HDF5 format imports h5py only when a dataset is written): installed with the extra, they
import. An extra counts as installed when every requirement it names is (its distributions at versions it allows,
their own extras' requirements too); without it a test is skipped, except under CI (``CI`` set, where ``.ci/run``
installs every extra), where a missing one is a failure.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import pathlib
import re

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement

ROOT = pathlib.Path(__file__).resolve().parent.parent
CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
PROJECT = "ur3-gym"

# What each extra's documented use imports (the guide or page that uses it in the comment).
MODULES = {
    "train": ["stable_baselines3", "torch", "tensorboard", "tqdm", "rich", "yaml"],  # guides/training.md
    "plot": ["matplotlib.pyplot"],  # evaluate.py's plots
    "stats": ["scipy.stats"],  # the suites' bootstrap intervals
    "sweep": ["ray", "ray.tune", "stable_baselines3"],  # guides/scaling.md, baselines/sweep.py
    "dev": ["pytest", "ruff", "build", "pytest_benchmark", "hypothesis"],  # the README's test command
    "zoo": ["rl_zoo3", "rl_zoo3.train"],  # guides/training.md, "RL Baselines3 Zoo"
    "video": ["moviepy", "imageio_ffmpeg"],  # Gymnasium's RecordVideo
    "onnx": ["onnx", "onnxruntime"],  # guides/own_agent.md: ur3-gym-export, onnx: specs
    "datasets": ["minari", "minari.data_collector", "h5py", "jax", "stable_baselines3"],  # guides/imitation.md
    "clients": ["skrl", "torchrl", "tianshou", "minari", "h5py", "moviepy"],  # guides/vector.md, test_clients.py
    "mujoco": ["mujoco"],  # sim="mujoco"
    "mpc": ["osqp", "scipy.sparse"],  # the mpc controller (docs/controllers.md)
    "docs": ["sphinx", "furo", "myst_parser", "sphinx-mathjax-offline"],  # README, "Documentation" (conf.py spelling)
}


def _extras() -> dict[str, list[str]]:
    """The project's extras and their requirement strings, from pyproject.toml (else the installed metadata)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10: the installed metadata says the same after an install
        extras: dict[str, list[str]] = {}
        for text in importlib.metadata.requires(PROJECT) or []:
            requirement = Requirement(text)
            for extra in re.findall(r'extra\s*==\s*"([^"]+)"', str(requirement.marker or "")):
                extras.setdefault(extra, []).append(str(Requirement(text.split(";")[0])))
        return extras
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return data["project"]["optional-dependencies"]


def _missing(requirement: Requirement, extras: dict[str, list[str]], seen: set[str]) -> list[str]:
    """What of ``requirement`` is not installed (the distribution, a version it refuses, its extras' needs)."""
    name = requirement.name.lower().replace("_", "-")
    if name == PROJECT:  # one extra of ours naming others: theirs
        return [m for extra in requirement.extras for m in _missing_extra(extra, extras, seen)]
    if requirement.marker is not None and not requirement.marker.evaluate():
        return []
    try:
        version = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return [str(requirement)]
    if requirement.specifier and not requirement.specifier.contains(version, prereleases=True):
        return [f"{requirement} ({version} installed)"]
    missing = []
    for text in importlib.metadata.requires(name) or []:
        nested = Requirement(text)
        for extra in requirement.extras:
            marker = nested.marker
            if marker is not None and "extra" in str(marker) and marker.evaluate({**default_environment(),
                                                                                  "extra": extra}):
                missing += _missing(Requirement(text.split(";")[0]), extras, seen)
    return missing


def _missing_extra(extra: str, extras: dict[str, list[str]], seen: set[str] | None = None) -> list[str]:
    seen = set() if seen is None else seen
    if extra in seen:
        return []
    seen.add(extra)
    return [m for text in extras[extra] for m in _missing(Requirement(text), extras, seen)]


def test_every_extra_has_its_modules_listed():
    extras = _extras()
    listed = set(MODULES) | {"all"}
    assert set(extras) == listed, f"extras without modules here: {set(extras) - listed}; gone: {listed - set(extras)}"
    named = {extra for text in extras["all"] for extra in Requirement(text).extras}
    assert named <= set(MODULES), f"'all' names extras that do not exist: {named - set(MODULES)}"


@pytest.mark.parametrize("extra", sorted(MODULES))
def test_an_installed_extra_imports_what_its_guide_uses(extra):
    missing = _missing_extra(extra, _extras())
    if missing:
        if CI:
            pytest.fail(f"CI installs every extra; {extra!r} lacks {missing}")
        pytest.skip(f"the {extra} extra is not installed ({missing[:3]}): pip install -e \".[{extra}]\"")
    for module in MODULES[extra]:
        try:
            importlib.import_module(module)
        except ImportError as err:
            pytest.fail(f"the {extra} extra is installed but {module!r} does not import: {err}")


def test_the_datasets_extra_writes_minaris_default_format():
    """The imitation guide's block writes an HDF5 dataset: the extra must bring h5py, not only minari[create]."""
    extras = _extras()
    (minari,) = [Requirement(text) for text in extras["datasets"] if Requirement(text).name == "minari"]
    assert {"create", "hdf5"} <= minari.extras, minari

