"""Policies as data: a trained model exported to ONNX or TorchScript, and loaded back without pickle.

A model zip (``train.py``'s) is partly a pickle: loading it can run any code it holds. ``export_model`` writes
the model's deterministic network (what it observes -> its action in [-1, 1], as ``model.predict(obs,
deterministic=True)`` gives it) to an ONNX file (``.onnx``, run by onnxruntime) or a TorchScript file (``.pt``,
run by ``torch.jit.load``), with what the network does not hold as JSON metadata (key ``ur3_gym``): the policy
io (preview steps, features, action scale), a residual agent's base controller and scale, a student's frame
stack, and the robot, backend and realism of the run it was trained in (``trained_on``, where it is in one).
``load_network`` reads such a file back: a ``Network`` with ``predict``, which ``policies.specs`` wraps exactly as
it wraps the zip's model, so the exported policy acts as the zip does (to float32 rounding).
"""

from __future__ import annotations

import contextlib
import json
import pathlib
import warnings

import numpy as np

__all__ = ["FORMATS", "METADATA_KEY", "Network", "export_model", "load_network"]

METADATA_KEY = "ur3_gym"
FORMATS = {".onnx": "onnx", ".pt": "torchscript"}
_VERSION = 1


@contextlib.contextmanager
def _torchscript_api():
    """Torch's own notices that its TorchScript functions are deprecated (torch 2.13) silenced, no other warning.

    TorchScript is the file format of ``.pt`` exports (loaded without pickle, as the docs promise): the notices
    say nothing about the model, and a warning from the trace itself (a ``TracerWarning``) still shows.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"`torch\.jit\.\w+` is deprecated", DeprecationWarning)
        yield


def _deterministic_module(model):
    """A ``torch.nn.Module``: the model's observation (as it observes it) -> its deterministic action."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy = model.policy
    low, high = model.action_space.low, model.action_space.high
    if not (np.all(low == -1.0) and np.all(high == 1.0)):
        raise ValueError(f"export: the model's action space is [{low}, {high}], expected [-1, 1] (the envs')")

    class Deterministic(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.policy = policy

        def forward(self, observation):
            p = self.policy
            if isinstance(p, ActorCriticPolicy):  # PPO, BC, DAgger: the Gaussian's mean, clipped as predict does
                features = p.extract_features(observation, p.pi_features_extractor)
                return torch.clamp(p.action_net(p.mlp_extractor.forward_actor(features)), -1.0, 1.0)
            actor = p.actor
            if hasattr(actor, "get_action_dist_params"):  # SAC: the squashed Gaussian's mode
                mean, _, _ = actor.get_action_dist_params(observation)
                squashed = torch.tanh(mean)
            else:
                squashed = actor(observation)  # TD3: a deterministic actor, squashed by its last tanh
            # SB3's predict maps a squashed action to the space, low + (a + 1) (high - low) / 2: in [-1, 1] that is
            # a, up to the rounding of those float32 operations, which the same operations here reproduce.
            return -1.0 + (0.5 * (squashed + 1.0) * 2.0)

    return Deterministic().eval()


def _metadata(model, path: pathlib.Path) -> dict:
    from ur3_gym.policies.algorithms import saved_algorithm
    from ur3_gym.policies.metadata import IMITATION_KEY, IO_ATTRIBUTE, RESIDUAL_ATTRIBUTE, model_trained_on

    student = getattr(model, IMITATION_KEY, None)
    return {
        "format": _VERSION,
        "algorithm": saved_algorithm(path),
        "source": path.name,
        "observation_size": int(model.observation_space.shape[0]),
        "policy_io": getattr(model, IO_ATTRIBUTE, None),
        "residual": getattr(model, RESIDUAL_ATTRIBUTE, None),
        "frame_stack": int(model.frame_stack) if student is not None else None,
        "command_history": int(student.get("command_history", 0)) if student is not None else None,
        # The robot, backend and realism of the zip's train.py run (None outside one): the file leaves the run's
        # config.yaml behind, and the evaluation still says when it is scored under others.
        "trained_on": model_trained_on(path),
    }


def export_model(model_path: str | pathlib.Path, out: str | pathlib.Path) -> pathlib.Path:
    """Write the model zip ``model_path`` (PPO, SAC, TD3, a residual agent, a student) as ONNX or TorchScript.

    The format is ``out``'s suffix: ``.onnx`` (needs onnx) or ``.pt``. The network takes a float32 batch
    ``(N, observation_size)`` of what the model observes (its features, or a student's stacked frames) and
    gives ``(N, 6)`` actions; the metadata (``METADATA_KEY``) says how an env's observation becomes that.

    Returns:
        ``out``.

    Raises:
        ValueError: Not a model zip of this project, another suffix, or an action space that is not [-1, 1].
        ImportError: onnx missing for an ``.onnx`` file (names the extra).
    """
    import torch

    from ur3_gym.policies.algorithms import algorithm_class, saved_algorithm

    model_path, out = pathlib.Path(model_path), pathlib.Path(out)
    if out.suffix not in FORMATS:
        raise ValueError(f"export: {str(out)!r}: expected a file name ending in {' or '.join(FORMATS)}")
    if not model_path.is_file():
        raise ValueError(f"export: model file {str(model_path)!r} does not exist")
    algo = saved_algorithm(model_path)
    if algo is None:
        raise ValueError(f"export: {str(model_path)!r} names no algorithm of ur3_gym (was it saved by train.py?)")
    model = algorithm_class(algo).load(model_path, device="cpu")
    module = _deterministic_module(model)
    example = torch.zeros((1, model.observation_space.shape[0]), dtype=torch.float32)
    meta = json.dumps(_metadata(model, model_path))
    out.parent.mkdir(parents=True, exist_ok=True)
    if FORMATS[out.suffix] == "torchscript":
        with torch.no_grad(), _torchscript_api():
            traced = torch.jit.trace(module, example)
            torch.jit.save(traced, str(out), _extra_files={METADATA_KEY: meta})
        return out
    try:
        import onnx
    except ImportError as err:
        raise ImportError('export to ONNX needs onnx: pip install "ur3-gym[onnx]"') from err
    with warnings.catch_warnings():  # the TorchScript-based exporter: no onnxscript needed, one fixed graph
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (example,), str(out), input_names=["observation"], output_names=["action"],
                          dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}}, dynamo=False)  # fmt: skip
    graph = onnx.load(str(out))
    entry = graph.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, meta
    onnx.save(graph, str(out))
    return out


class Network:
    """An exported network as a model with SB3's ``predict`` (what ``policies.specs`` wraps like a zip's model).

    Attributes:
        path: The file.
        metadata: Its ``ur3_gym`` metadata (``export_model``), or {} for a file exported elsewhere.
        observation_space: A Box of the network's input size (for the shape checks).
        frame_stack: A student's frame stack (``policies.students.student_policy`` reads it), else 1.
        command_history: A student's past actions (read likewise), else 0.
    """

    def __init__(self, path: pathlib.Path, run, input_size: int, metadata: dict) -> None:
        import gymnasium as gym

        self.path, self._run, self.metadata = path, run, metadata
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (input_size,), np.float32)
        self.frame_stack = int(metadata.get("frame_stack") or 1)
        self.command_history = int(metadata.get("command_history") or 0)
        # The batched evaluation sets this (``batched.row_exact``): a batch is then run one row at a time, the
        # single observation's arithmetic, so that its records are the per-episode path's.
        self.one_row_at_a_time = False

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Actions (N, 6) of a batch, or (6,) of one observation (float32, clipped to [-1, 1] by the network)."""
        obs = np.asarray(observation, dtype=np.float32)
        batch = np.ascontiguousarray(obs.reshape(-1, obs.shape[-1]))
        if self.one_row_at_a_time and len(batch) > 1:
            action = np.concatenate([np.asarray(self._run(batch[i : i + 1]), np.float32) for i in range(len(batch))])
        else:
            action = np.asarray(self._run(batch), dtype=np.float32).reshape(len(batch), -1)
        return (action[0] if obs.ndim == 1 else action), state

    def __repr__(self) -> str:
        return f"Network({str(self.path)!r})"


def load_network(path: str | pathlib.Path, kind: str) -> Network:
    """Load an ONNX (``kind`` "onnx", through onnxruntime) or TorchScript ("torchscript") policy file; no pickle.

    Raises:
        ValueError: No such file, or not a policy network of one input (N, d) and one output (N, 6).
        ImportError: onnxruntime missing for ONNX (names the extra).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"policy {kind}:{path}: no such file")
    if kind == "onnx":
        try:
            import onnxruntime
        except ImportError as err:
            raise ImportError('onnx: policies need onnxruntime: pip install "ur3-gym[onnx]"') from err
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1  # one small MLP: threads only add latency
        try:
            session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own exception types for a file it cannot read
            raise ValueError(f"policy onnx:{path}: not an ONNX model onnxruntime can run ({err})") from None
        inputs, outputs = session.get_inputs(), session.get_outputs()
        if len(inputs) != 1 or len(outputs) < 1 or len(inputs[0].shape) != 2 or not isinstance(inputs[0].shape[1], int):
            raise ValueError(f"policy onnx:{path}: expected one input of shape (N, d), got "
                             f"{[(i.name, i.shape) for i in inputs]}")  # fmt: skip
        name, size = inputs[0].name, inputs[0].shape[1]
        meta = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)

        def run(batch):
            return session.run(None, {name: batch})[0]

    else:
        import torch

        extra = {METADATA_KEY: ""}
        try:
            with _torchscript_api():
                module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        except (RuntimeError, ValueError) as err:
            raise ValueError(f"policy torchscript:{path}: not a TorchScript file ({err})") from None
        module.eval()
        meta = extra[METADATA_KEY] or None
        size = json.loads(meta)["observation_size"] if meta else _torchscript_input_size(module, path)

        def run(batch):
            with torch.no_grad():
                return module(torch.from_numpy(batch)).numpy()

    metadata = json.loads(meta) if meta else {}
    return Network(path, run, int(size), metadata)


def _torchscript_input_size(module, path) -> int:
    """The input width of a TorchScript module exported elsewhere: its first linear layer's."""
    for _, parameter in module.named_parameters():
        if parameter.ndim == 2:
            return int(parameter.shape[1])
    raise ValueError(f"policy torchscript:{path}: cannot tell its input size (no metadata, no linear layer)")
