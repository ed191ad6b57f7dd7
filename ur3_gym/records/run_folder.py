"""``RunFolder``: a ``train.py`` run folder, its files read (and written) in one place.

A run folder holds (``docs/design.md``, section ``ur3_gym.training``):

* ``config.yaml``: the run's settings as ``train`` resolved them when it started (an RL agent's: algorithm, env,
  env kwargs, seed, budget, hyperparameters, residual, ...; a student's: expert or dataset and its settings), and
  the library ``versions``; never rewritten once the run has started;
* ``status.json``: ``state`` (running, finished, interrupted or failed), ``timesteps``, the ``budget`` a resume
  extended, ``wall_time_s``, ...; rewritten as the run goes;
* ``command.txt``: the command line of the run's start, then of each resume;
* the models: ``final_model.zip``, ``best_model.zip`` (the one model selection chose) and ``checkpoints/``
  (``ALGO_STEPS_steps.zip``), with ``vecnormalize.pkl`` where the returns were normalised;
* the curves: ``eval/curve.csv`` (every model-selection evaluation), a student's ``rounds.csv`` (its rounds)
  and ``tb/progress.csv`` (SB3's CSV logger, the students'; the RL agents' logs are TensorBoard events in ``tb/``).

Reading needs pyyaml (the ``train`` extra) for ``config.yaml`` only, imported when it is first read; nothing here
imports torch or stable-baselines3.
"""

from __future__ import annotations

import csv
import datetime
import json
import pathlib

__all__ = ["RunFolder", "checkpoint_steps"]


def checkpoint_steps(path: str | pathlib.Path) -> int:
    """The step count in a checkpoint's name (``ppo_57344_steps.zip`` -> 57344)."""
    return int(pathlib.Path(path).stem.rsplit("_", 2)[-2])


def _yaml():
    try:
        import yaml
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('a run folder\'s config.yaml needs pyyaml: pip install "ur3-gym[train]"') from err
    return yaml


class RunFolder:
    """A ``train.py`` run folder: its config, status, models, curves and versions, and the writers of its files.

    Nothing is read on construction: a folder that is not a run (yet) is a ``RunFolder`` too, whose
    ``is_run`` is False and whose ``config`` raises. ``config`` is read once and kept (the file is the run's
    start and does not change); ``status`` is read at every access (a running run rewrites it).

    Args:
        path: The folder.

    Attributes:
        path: The folder, as given.
    """

    CONFIG = "config.yaml"
    STATUS = "status.json"
    COMMAND = "command.txt"

    def __init__(self, path: str | pathlib.Path) -> None:
        self.path = pathlib.Path(path)
        self._config: dict | None = None

    def __repr__(self) -> str:
        return f"RunFolder({str(self.path)!r})"

    @classmethod
    def of_model(cls, model_path: str | pathlib.Path) -> RunFolder:
        """The run folder a model file is in (whether it is a run is ``is_run``'s to say).

        The zip's own folder (``RUN/best_model.zip``), or for a checkpoint the one above ``checkpoints/``.
        """
        path = pathlib.Path(model_path)
        return cls(path.parent.parent if path.parent.name == "checkpoints" else path.parent)

    # ---------------------------------------------------------------------------------------------- the files

    @property
    def config_path(self) -> pathlib.Path:
        """``config.yaml``."""
        return self.path / self.CONFIG

    @property
    def status_path(self) -> pathlib.Path:
        """``status.json``."""
        return self.path / self.STATUS

    @property
    def command_path(self) -> pathlib.Path:
        """``command.txt``."""
        return self.path / self.COMMAND

    def is_run(self) -> bool:
        """Whether the folder holds a run's ``config.yaml`` or ``status.json`` (what ``--overwrite`` may replace)."""
        return self.config_path.is_file() or self.status_path.is_file()

    @property
    def config(self) -> dict:
        """The run's settings: ``config.yaml`` parsed (once; later reads give the same dict).

        Raises:
            ValueError: No ``config.yaml`` (not a ``train.py`` run folder), one that is not valid YAML, or one
                that holds no mapping of settings.
        """
        if self._config is None:
            yaml = _yaml()
            if not self.config_path.is_file():
                raise ValueError(f"{str(self.path)!r} is not a train.py run folder (no {self.CONFIG})")
            try:
                data = yaml.safe_load(self.config_path.read_text())
            except yaml.YAMLError as err:
                raise ValueError(f"{self.config_path} is not valid YAML: {err}") from None
            if not isinstance(data, dict):
                raise ValueError(f"{self.config_path} holds {type(data).__name__}, not the settings of a train.py "
                                 "run")  # fmt: skip
            self._config = data
        return self._config

    @property
    def status(self) -> dict:
        """``status.json``, read now.

        Raises:
            ValueError: No ``status.json``, or one that is not a JSON object.
        """
        if not self.status_path.is_file():
            raise ValueError(f"{str(self.path)!r} has no {self.STATUS} (not a train.py run folder, or not started)")
        try:
            data = json.loads(self.status_path.read_text())
        except ValueError as err:
            raise ValueError(f"{self.status_path} is not valid JSON: {err}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{self.status_path} holds {type(data).__name__}, not a run's status")
        return data

    @property
    def status_budget(self) -> int | None:
        """The total step budget that ``status.json`` records (a resume's ``--timesteps`` extends it), or None.

        None where it records none (a student's run, a run from before the key) or the folder has no readable
        status: ``config.yaml``'s ``timesteps`` is then the budget.
        """
        try:
            budget = self.status.get("budget")
        except (OSError, ValueError):  # no status (yet), or an unreadable one
            return None
        return None if budget is None else int(budget)

    @property
    def budget(self) -> int:
        """The run's total step budget: ``status.json``'s, else the ``timesteps`` it started with.

        A resume with ``--timesteps N`` extends the budget in ``status.json``; ``config.yaml`` keeps the budget the
        run started with.

        Raises:
            ValueError: Neither file gives one (a student's run has no step budget).
        """
        budget = self.status_budget
        if budget is not None:
            return budget
        if "timesteps" not in self.config:
            raise ValueError(f"{self.config_path} has no timesteps: the run has no step budget")
        return int(self.config["timesteps"])

    @property
    def versions(self) -> dict:
        """The library versions the run recorded when it started (``config.yaml``'s ``versions``); {} if none."""
        return dict(self.config.get("versions") or {})

    # --------------------------------------------------------------------------------------------- the models

    @property
    def final_model(self) -> pathlib.Path:
        """``final_model.zip``: the model at the end of the run (or where Ctrl-C stopped it)."""
        return self.path / "final_model.zip"

    @property
    def best_model(self) -> pathlib.Path:
        """``best_model.zip``: the model that model selection chose (the validation suite, or the fixed reference)."""
        return self.path / "best_model.zip"

    @property
    def checkpoints_path(self) -> pathlib.Path:
        """``checkpoints/``."""
        return self.path / "checkpoints"

    @property
    def checkpoints(self) -> list[pathlib.Path]:
        """The periodic checkpoints (``checkpoints/*_steps.zip``), from the fewest steps to the most."""
        return sorted(self.checkpoints_path.glob("*_steps.zip"), key=checkpoint_steps)

    @property
    def vecnormalize(self) -> pathlib.Path:
        """``vecnormalize.pkl``: the return normalisation's statistics beside ``final_model.zip``."""
        return self.path / "vecnormalize.pkl"

    # --------------------------------------------------------------------------------------------- the curves

    @property
    def curve_path(self) -> pathlib.Path:
        """``eval/curve.csv``: a row per model-selection evaluation."""
        return self.path / "eval" / "curve.csv"

    @property
    def rounds_path(self) -> pathlib.Path:
        """``rounds.csv``: a student's row per round (beta, labels, loss, validation median, seconds)."""
        return self.path / "rounds.csv"

    @property
    def progress_path(self) -> pathlib.Path:
        """``tb/progress.csv``: SB3's CSV log (a student's run writes one)."""
        return self.path / "tb" / "progress.csv"

    def read_curve(self) -> list[dict[str, str]]:
        """The rows of ``eval/curve.csv`` as ``csv.DictReader`` gives them (text values; old curves lack columns).

        Raises:
            ValueError: The run has no curve.
        """
        return self._read_csv(self.curve_path)

    def read_rounds(self) -> list[dict[str, str]]:
        """The rows of a student's ``rounds.csv``, as ``read_curve`` gives a curve's.

        Raises:
            ValueError: The run has no rounds (not a student's, or none finished).
        """
        return self._read_csv(self.rounds_path)

    def _read_csv(self, path: pathlib.Path) -> list[dict[str, str]]:
        if not path.is_file():
            raise ValueError(f"{str(self.path)!r} has no {path.relative_to(self.path)}")
        with path.open(newline="") as f:
            return list(csv.DictReader(f))

    # -------------------------------------------------------------------------------------------- the writers

    def write_config(self, settings: dict) -> None:
        """Write ``config.yaml`` (the keys in the order given); ``config`` then gives ``settings``."""
        self.path.mkdir(parents=True, exist_ok=True)
        self.config_path.write_text(_yaml().safe_dump(settings, sort_keys=False))
        self._config = None  # read back as the file holds it

    def write_status(self, state: str, *, timesteps: int, wall_time_s: float, error: str | None = None,
                     resumed_from: dict | None = None, budget: int | None = None) -> None:  # fmt: skip
        """Write ``status.json``: where the run stands now.

        Args:
            state: "running", "finished", "interrupted" or "failed".
            timesteps: The steps the model holds.
            wall_time_s: Seconds since this session started (rounded to 0.1 s).
            error: What failed or interrupted the run, or None.
            resumed_from: This session's start, ``{"model": path, "timesteps": n}``, or None for a new run.
            budget: The run's total budget now (``config.yaml``'s timesteps plus what each resume's
                ``--timesteps`` added), or None where it is ``config.yaml``'s.
        """
        status = {
            "state": state,
            "finished": state == "finished",
            "interrupted": state == "interrupted",
            "error": error,
            "timesteps": int(timesteps),
            "budget": None if budget is None else int(budget),
            "resumed_from": resumed_from,
            "wall_time_s": round(wall_time_s, 1),
            "updated": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        }
        self.path.mkdir(parents=True, exist_ok=True)
        self.status_path.write_text(json.dumps(status, indent=2) + "\n")

    def append_command(self, command: str) -> None:
        """Add a command line (and a newline) to ``command.txt``: the run's first, then each resume's."""
        with self.command_path.open("a") as f:
            f.write(command + "\n")
