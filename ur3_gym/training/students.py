"""``train.py --algo bc|dagger``: an imitation student trained into a run folder, as ``train`` trains an agent.

The design behind it: ``docs/design.md``, section ``ur3_gym.training.students``.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import shlex
import sys
import time
import warnings

import gymnasium as gym
import torch
from stable_baselines3.common.logger import configure

from ur3_gym.imitation.adaptation import PARAMETER_NAMES, InformedStudentPolicy
from ur3_gym.imitation.learners import DAggerConfig, FitConfig, LabelCollector, dagger, fit
from ur3_gym.imitation.teachers import PRIVILEGED_TEACHERS, expert_env_options, make_expert
from ur3_gym.names import check_env_id, check_env_kwargs, resolved_env_kwargs, versions
from ur3_gym.policies.algorithms import ACTIVATIONS, IMITATION_ALGORITHMS
from ur3_gym.policies.specs import TRAINED_ON_ATTRIBUTE, env_conditions
from ur3_gym.policies.students import (
    IMITATION_ATTRIBUTE,
    StudentArchitecture,
    kinematic_scale,
    make_student,
    nominal_kinematics,
    normalisation,
    student_policy,
)
from ur3_gym.records import RunFolder
from ur3_gym.sim import BATCHED_BACKEND, backend
from ur3_gym.suites import SUITE_SIZES, VALIDATION_SUITES
from ur3_gym.threads import set_torch_threads
from ur3_gym.training.callbacks import ValidationSuiteEval
from ur3_gym.training.run import prepare_run_dir, write_status

__all__ = ["ImitationSettings", "RunOptions", "run_imitation", "settings_from_args", "train_imitation"]


@dataclasses.dataclass
class ImitationSettings:
    """The settings of an imitation run (``train.py`` flags of the same names).

    Attributes:
        n_envs: Envs of the native vector env that collects the labels.
        rounds: Rounds of collection and refit (BC from an expert: rounds of the expert's episodes).
        steps_per_round: Control steps of every env per round; None: the task's episode length.
        beta_decay: DAgger's ``beta_i = beta_decay ** i`` (BC: 1).
        action_noise: Gaussian noise on the executed actions while collecting (not on the labels).
        takeover: Position error [m] above which the expert drives a row while collecting (None: never).
        fit_steps: Gradient steps after each round.
        batch_size: Samples per gradient step.
        learning_rate: Adam's rate at the start of each fit (cosine decay to ``final_learning_rate``).
        final_learning_rate: The rate at the end of each fit.
        huber: The regression's Huber threshold [action units] (0: mean squared error).
        net_arch: Hidden widths of the policy's MLP.
        activation: Its activation (``ur3_gym.policies.algorithms.ACTIVATIONS``).
        frame_stack: Observations the student reads at once.
        command_history: Past executed actions the student reads beside them (its memory of the commands still
            in flight: ``ur3_gym.policies.io.History``).
        validation_size: Validation references of the model selection (None: 100, or all of a smaller suite).
        validation_suite: The held-out suite of the model selection: "validation" or "near-singular-validation".
        kinematic_features: The student reads each frame's nominal steps beside the observation
            (``ur3_gym.policies.students.StudentFeatures``: the nominal model's damped least-squares joint steps
            to the next desired pose and of the desired twist), scaled by their deviation over the first
            labels' inputs. Without them, near the wrist singularity a student does not learn its teacher's
            ``J^-1 e`` and drifts off the path.
        dataset: BC only: a Minari dataset id (``ur3_gym.imitation.datasets``) to learn from instead of an
            expert's labels.
        adaptation_weight: The weight of the adaptation target beside the imitation loss (RMA's adaptation
            module as an auxiliary target): an adaptation head on the student's trunk is fitted to the episode's
            hidden parameters (``ur3_gym.imitation.adaptation.hidden_parameters``: the calibration draw's DH
            deviations and the delay, as the privileged teacher reads them) by mean squared error times this
            weight; the action never reads the head. 0: off. Needs a student with memory (``frame_stack`` > 1
            or ``command_history`` > 0) and a privileged teacher.
        privileged_inputs: The student is given the episode's true parameters (the same vector) as extra
            inputs: the upper bound of what inferring them can give. It acts only where the env's truth is read
            (``ur3_gym.imitation.adaptation.informed_student``): a ceiling, not an entry of the learner track.
            Needs a privileged teacher.
    """

    n_envs: int = 128
    rounds: int = 10
    steps_per_round: int | None = None
    beta_decay: float = 0.5
    action_noise: float = 0.005
    takeover: float | None = 0.003
    fit_steps: int = 8000
    batch_size: int = 256
    learning_rate: float = 3e-3
    final_learning_rate: float = 1e-5
    huber: float = 0.01
    net_arch: tuple[int, ...] = (256, 256)
    activation: str = "silu"
    frame_stack: int = 1
    command_history: int = 0
    validation_size: int | None = None
    validation_suite: str = "validation"
    kinematic_features: bool = True
    dataset: str | None = None
    adaptation_weight: float = 0.0
    privileged_inputs: bool = False

    def check(self) -> None:
        """Raise ValueError naming the first bad setting."""
        self._check_adaptation()
        if self.validation_suite not in VALIDATION_SUITES:
            raise ValueError(f"--validation-suite: expected one of {list(VALIDATION_SUITES)}, got "
                             f"{self.validation_suite!r}")  # fmt: skip
        limit = SUITE_SIZES[self.validation_suite]
        if self.validation_size is not None and not 1 <= self.validation_size <= limit:
            raise ValueError(f"--validation-size: expected 1..{limit} (the references of {self.validation_suite}), "
                             f"got {self.validation_size}")  # fmt: skip
        for name in ("n_envs", "rounds", "fit_steps", "batch_size", "frame_stack"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"--{name.replace('_', '-')}: expected an integer >= 1, got {getattr(self, name)}")
        if int(self.command_history) != self.command_history or self.command_history < 0:
            raise ValueError(f"--command-history: expected an integer >= 0, got {self.command_history}")
        if self.steps_per_round is not None and self.steps_per_round < 1:
            raise ValueError(f"--steps-per-round: expected an integer >= 1, got {self.steps_per_round}")
        if not 0.0 <= self.beta_decay <= 1.0:
            raise ValueError(f"--beta-decay: expected a number in [0, 1], got {self.beta_decay}")
        if self.action_noise < 0:
            raise ValueError(f"--action-noise: expected a number >= 0, got {self.action_noise}")
        if self.takeover is not None and not self.takeover > 0:
            raise ValueError(f"--takeover: expected a position error > 0 [m], got {self.takeover}")
        if self.huber < 0:
            raise ValueError(f"--huber: expected a number >= 0, got {self.huber}")
        if not (self.learning_rate > 0 and self.final_learning_rate > 0):
            raise ValueError("--learning-rate, --final-learning-rate: expected positive numbers")
        if not self.net_arch or any(int(w) < 1 for w in self.net_arch):
            raise ValueError(f"--net-arch: expected widths >= 1, got {self.net_arch}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"--activation: expected one of {list(ACTIVATIONS)}, got {self.activation!r}")


    def _check_adaptation(self) -> None:
        if not self.adaptation_weight >= 0:
            raise ValueError(f"--adaptation-weight: expected a number >= 0, got {self.adaptation_weight}")
        if self.adaptation_weight > 0 and self.frame_stack == 1 and self.command_history == 0:
            raise ValueError("--adaptation-weight: the adaptation target is inferred from the student's memory; give "
                             "it one (--frame-stack 2 and/or --command-history 2)")  # fmt: skip
        if self.adaptation_weight > 0 and self.privileged_inputs:
            raise ValueError("--adaptation-weight with --privileged-inputs: a student given the true parameters has "
                             "nothing to infer; use one or the other")  # fmt: skip


def settings_from_args(args) -> ImitationSettings:
    """The settings of parsed ``train.py`` arguments (``--n-envs`` included)."""
    fields = {f.name for f in dataclasses.fields(ImitationSettings)}
    values = {k: v for k, v in vars(args).items() if k in fields and v is not None}
    if values.get("takeover") == 0:
        values["takeover"] = None
    if "net_arch" in values:
        values["net_arch"] = tuple(values["net_arch"])
    return ImitationSettings(**values)


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How a run folder is written (``train_imitation``).

    Attributes:
        overwrite: Replace an earlier run in the folder.
        command: The command line to record (default this process's).
    """

    overwrite: bool = False
    command: str | None = None


def run_imitation(args, env_kwargs: dict, seed: int, out: pathlib.Path, command: str) -> pathlib.Path:
    """``train.py --algo bc|dagger``: the parsed arguments' run (``train_imitation``).

    The flags a student does not use (``--timesteps``, ``--vec``, ``--residual``, ...) are refused before, by
    ``train.py``'s table of which flags each algorithm takes.
    """
    return train_imitation(args.algo, args.env, out, expert=args.expert, seed=seed, env_kwargs=env_kwargs,
                           settings=settings_from_args(args), run=RunOptions(args.overwrite, command))  # fmt: skip


def _versions() -> dict:
    return versions(("stable-baselines3", "gymnasium", "torch"))


def _log(text: str) -> None:
    print(text, flush=True)


class _Rounds:
    """After each round: ``rounds.csv``, the validation suite (``eval/curve.csv``, ``best_model.zip``), a line."""

    def __init__(self, model, run_dir: pathlib.Path, selection: ValidationSuiteEval, started: float) -> None:
        self.model, self.run_dir, self.selection, self.started = model, run_dir, selection, started
        self.path = run_dir / "rounds.csv"
        self.labels = 0
        selection.init_callback(model)  # SB3's callback API: its model and logger are the student's

    def __call__(self, i: int, record: dict) -> None:
        self.labels = self.model.num_timesteps = self.selection.num_timesteps = int(record["samples"])
        scores = self.selection.evaluate()
        record = {**record, "validation_median_rms_position_error_m": scores["rms_position_error_m"],
                  "wall_time_s": time.time() - self.started}  # fmt: skip
        new = not self.path.exists()
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(record))
            if new:
                writer.writeheader()
            writer.writerow(record)
        write_status(self.run_dir, "running", self.started, self.model)
        _log(f"round {i}: validation median RMS {scores['rms_position_error_m'] * 1e3:.4g} mm "
             f"(best {self.selection.best * 1e3:.4g} mm), {time.time() - self.started:.0f} s")  # fmt: skip


def _selection(env_id: str, env_kwargs: dict, s: ImitationSettings, run_dir: pathlib.Path):
    """The held-out model selection of a student (its frames kept per row), on a native vector env."""
    size = s.validation_size or min(100, SUITE_SIZES[s.validation_suite])
    # The suite's references are passed at every reset: the training distribution is not the selection's.
    kwargs = {**env_kwargs, "reference_distribution": "task"}
    eval_env = gym.make(env_id, **{**kwargs, "randomize": False})
    vector_env = gym.make_vec(env_id, num_envs=size, vectorization_mode="vector_entry_point",
                              **{**kwargs, "randomize": True})  # fmt: skip
    def policy(model):  # a student given the true parameters reads them from the env it acts in
        return InformedStudentPolicy(model, vector_env) if model.privileged_inputs else student_policy(model)

    selection = ValidationSuiteEval(eval_env, run_dir, 1, size, policy, vector_env,
                                    suite_name=s.validation_suite)  # fmt: skip
    return selection, [eval_env, vector_env]


def train_imitation(
    algo: str,
    env_id: str,
    out: str | pathlib.Path,
    expert: str | None = None,
    seed: int = 0,
    env_kwargs: dict | None = None,
    settings: ImitationSettings | None = None,
    run: RunOptions | None = None,
) -> pathlib.Path:
    """Train a BC or DAgger student into the run folder ``out``; return the path of ``final_model.zip``.

    Args:
        algo: "bc" or "dagger".
        env_id: The task.
        out: Run folder (new or empty, or an earlier run folder with ``overwrite``).
        expert: The labeller's spec (``teachers.make_expert``); required for DAgger, or BC without a dataset
            (``settings.dataset``).
        seed: Seed of the network, the minibatches and the envs: env i of the collection is seeded
            ``seed * n_envs + i``, so that two seeds' runs never share an env stream.
        env_kwargs: ``gym.make`` arguments; the kinematic backend (the native vector env) and
            ``randomize=True`` (the task's random references) unless given.
        settings: The run's settings (default ``ImitationSettings()``; BC from an expert uses ``beta_decay=1``).
        run: How the folder is written (``RunOptions``: overwrite an earlier run, the command line to record).

    Returns:
        Path of ``final_model.zip``.

    Raises:
        ValueError: A bad input (algorithm, env, expert, dataset, settings, folder), or the adaptation target or
            the true parameters asked of a teacher that does not read them.

    Warns:
        HeldOutDataWarning: The dataset holds episodes of a test suite, or of the validation suite the run chooses
            its model on (``imitation.datasets.held_out_note``); config.yaml keeps the line as ``dataset_held_out``.
    """
    if algo not in IMITATION_ALGORITHMS:
        raise ValueError(f"algo {algo!r}: expected one of {list(IMITATION_ALGORITHMS)}")
    check_env_id(env_id)
    settings = dataclasses.replace(settings or ImitationSettings())
    if algo == "bc":
        settings.beta_decay = 1.0  # the expert acts in every round
    settings.check()
    run = run or RunOptions()
    dataset = settings.dataset
    if (expert is None) == (dataset is None) or (dataset is not None and algo != "bc"):
        raise ValueError("--expert SPEC (bc, dagger) or --dataset ID (bc only): expected exactly one")
    if (settings.adaptation_weight > 0 or settings.privileged_inputs) and (
            expert is None or expert.partition(":")[0] not in PRIVILEGED_TEACHERS):  # fmt: skip
        flag = "--adaptation-weight" if settings.adaptation_weight > 0 else "--privileged-inputs"
        raise ValueError(f"{flag}: the episode's hidden parameters are what a privileged teacher reads (its true arm); "
                         f"expected --expert {'|'.join(PRIVILEGED_TEACHERS)}[:...], got "
                         f"{'--dataset ' + dataset if expert is None else expert!r}")  # fmt: skip
    env_kwargs = {"sim": BATCHED_BACKEND, "randomize": True, **dict(env_kwargs or {})}
    if not backend(env_kwargs["sim"]).batched:
        raise ValueError(f"--algo bc/dagger: the students train on the native vector env of the {BATCHED_BACKEND} "
                         f"backend (--sim {BATCHED_BACKEND})")  # fmt: skip
    record = held_out = None
    if dataset is not None:
        import minari

        from ur3_gym.imitation.datasets import HeldOutDataWarning, dataset_record, held_out_note

        data = minari.load_dataset(dataset)
        record = dataset_record(data)
        if record["env_id"] != env_id:
            raise ValueError(f"--dataset {dataset}: episodes of {record['env_id']}, not of --env {env_id}")
        # Allowed (a study may want it), but never silent: the run's config.yaml keeps the line too.
        held_out = held_out_note(dataset, record, settings.validation_suite)
        if held_out is not None:
            warnings.warn(held_out, HeldOutDataWarning, stacklevel=2)
    else:
        # The env the expert needs (the MPC's preview), unless given: the student then reads what its teacher reads.
        needed = expert_env_options(expert)
        given, wanted = int(env_kwargs.get("preview_steps", 0)), int(needed.get("preview_steps", 0))
        if "preview_steps" in env_kwargs and given < wanted:
            raise ValueError(f"--env-kwargs preview_steps={given}: expert {expert!r} reads {wanted} previewed poses; "
                             f"give preview_steps >= {wanted} or leave it out")  # fmt: skip
        env_kwargs = {**needed, **env_kwargs}
    check_env_kwargs(env_id, env_kwargs)
    set_torch_threads()
    run_dir = pathlib.Path(out)
    prepare_run_dir(run_dir, run.overwrite)
    run_dir.mkdir(parents=True, exist_ok=True)
    started = time.time()
    write_status(run_dir, "running", started)
    resolved = {
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "seed": seed,
        "expert": expert,
        "dataset": dataset,
        "dataset_record": record,
        "dataset_held_out": held_out,  # None, or the warning: the dataset holds a held-out suite's episodes
        "imitation": {**dataclasses.asdict(settings), "net_arch": list(settings.net_arch)},
        "model_selection": "validation",
        "torch_threads": torch.get_num_threads(),
        "versions": _versions(),
    }
    RunFolder(run_dir).write_config(resolved)
    (run_dir / "command.txt").write_text((run.command or shlex.join([sys.executable, *sys.argv])) + "\n")
    built: dict = {}
    try:
        _train(_Job(algo, env_id, env_kwargs, expert, seed, settings, run_dir, started), built)
    except KeyboardInterrupt:
        write_status(run_dir, "interrupted", started, built.get("model"), "interrupted (Ctrl-C / SIGINT)")
        raise
    except BaseException as err:
        write_status(run_dir, "failed", started, built.get("model"), f"{type(err).__name__}: {err}")
        raise
    write_status(run_dir, "finished", started, built["model"])
    return run_dir / "final_model.zip"


@dataclasses.dataclass
class _Job:
    """What ``_train`` trains: the run's resolved inputs and its folder."""

    algo: str
    env_id: str
    env_kwargs: dict
    expert: str | None
    seed: int
    settings: ImitationSettings
    run_dir: pathlib.Path
    started: float

    @property
    def parameters(self) -> str:
        """``LabelCollector``'s ``parameters``: the hidden parameters as targets, as inputs, or neither."""
        s = self.settings
        return "input" if s.privileged_inputs else "target" if s.adaptation_weight > 0 else "none"


def _train(job: _Job, built: dict) -> None:
    s, seed, run_dir = job.settings, job.seed, job.run_dir
    selection, owned = _selection(job.env_id, job.env_kwargs, s, run_dir)
    trained = env_conditions(resolved_env_kwargs(job.env_id, job.env_kwargs))  # saved in the model: a copy still says
    preview = int(job.env_kwargs.get("preview_steps", 0))  # each frame the student reads holds the previewed poses
    try:
        fit_config = FitConfig(s.fit_steps, s.batch_size, s.learning_rate, s.final_learning_rate, s.huber,
                               s.adaptation_weight)  # fmt: skip
        if s.dataset is not None:
            import minari

            from ur3_gym.imitation.datasets import transitions

            X, Y = transitions(minari.load_dataset(s.dataset), s.frame_stack, s.command_history)
            normal = _input_scaling(X, s, preview, owned[0].unwrapped)
            model = built["model"] = _student(job, normal, {"dataset": s.dataset}, trained, preview)
            rounds = _Rounds(model, run_dir, selection, job.started)
            _log(f"bc on {s.dataset}: {len(X):,} labels")
            loss = fit(model, X, Y, fit_config, seed)
            rounds(0, {"round": 0, "beta": 1.0, "samples": len(X), "loss": loss})
        else:
            venv = gym.make_vec(job.env_id, num_envs=s.n_envs, vectorization_mode="vector_entry_point",
                                autoreset_mode="SameStep", **job.env_kwargs)  # fmt: skip
            owned.append(venv)
            steps = s.steps_per_round or int(venv.unwrapped.episode_steps.max())
            # The scaling from a first look at the expert's own episodes; round 0 then collects them afresh.
            memory = {"frame_stack": s.frame_stack, "command_history": s.command_history,
                      "parameters": job.parameters}  # fmt: skip
            first = LabelCollector(venv, make_expert(job.expert, venv), seed=seed * s.n_envs, **memory)
            X0, _, _ = first.collect(steps)
            collector = LabelCollector(venv, make_expert(job.expert, venv), seed=seed * s.n_envs, **memory)
            normal = _input_scaling(X0, s, preview, venv.unwrapped)
            model = built["model"] = _student(job, normal, {"expert": job.expert}, trained, preview)
            config = DAggerConfig(s.rounds, steps, s.beta_decay, s.action_noise, s.takeover, fit_config)
            _log(f"{job.algo} of {job.expert} on {job.env_id}: {s.rounds} rounds of {steps} steps x {s.n_envs} envs, "
                 f"{s.fit_steps} gradient steps a round")  # fmt: skip
            if job.parameters != "none":
                _log(f"hidden parameters ({len(PARAMETER_NAMES)}) as {job.parameters}s of the student"
                     + (f", adaptation weight {s.adaptation_weight:g}" if s.adaptation_weight > 0 else ""))
            dagger(collector, model, config, seed, _Rounds(model, run_dir, selection, job.started), _log)
        model.save(run_dir / "final_model.zip")
    finally:
        for env in owned:
            env.close()


def _input_scaling(X, s: ImitationSettings, preview: int, env) -> tuple:
    """``(mean, scale, kinematics)`` of a student's first inputs ``X``: ``normalisation``'s, and its nominal steps'.

    ``kinematics`` is the env's nominal robot and control period with the steps' ``kinematic_scale``, or None
    without ``kinematic_features``. The true parameters at the end of a student given them
    (``privileged_inputs``) are normalised already (offset 0, scale 1).
    """
    extra = len(PARAMETER_NAMES) if s.privileged_inputs else 0
    X = X[:, : X.shape[1] - extra]
    mean, scale = normalisation(X, commands=s.command_history, preview_steps=preview)
    mean, scale = mean + [0.0] * extra, scale + [1.0] * extra
    if not s.kinematic_features:
        return mean, scale, None
    kinematics = nominal_kinematics(env.robot, env.dt)
    kinematics["scale"] = kinematic_scale(X, kinematics, s.command_history, preview)
    return mean, scale, kinematics


def _student(job: _Job, normal: tuple, source: dict, trained: dict, preview: int):
    s = job.settings
    mean, scale, kinematics = normal  # _input_scaling's
    architecture = StudentArchitecture(
        frame_stack=s.frame_stack, net_arch=tuple(s.net_arch), activation=s.activation,
        command_history=s.command_history, preview_steps=preview, kinematics=kinematics,
        hidden_parameters=len(PARAMETER_NAMES) if s.adaptation_weight > 0 else 0,
        privileged_inputs=len(PARAMETER_NAMES) if s.privileged_inputs else 0,
    )  # fmt: skip
    model = make_student(job.algo, architecture, mean, scale, s.learning_rate, job.seed)
    getattr(model, IMITATION_ATTRIBUTE).update(source)
    if job.parameters != "none":  # how the student met the hidden parameters: the model's record of it
        getattr(model, IMITATION_ATTRIBUTE)["adaptation"] = {
            "weight": s.adaptation_weight, "privileged_inputs": s.privileged_inputs,
            "parameters": list(PARAMETER_NAMES),
            "normalisation": "DH deviation less dh_error, over the realism's dh_error_std; the delay placed in "
                             "[action_delay, action_delay + action_delay_jitter] as [-1, 1]",
        }  # fmt: skip
    setattr(model, TRAINED_ON_ATTRIBUTE, trained)
    model.set_logger(configure(str(job.run_dir / "tb"), ["csv"]))
    model.num_timesteps = 0
    return model
