r"""A policy written in plain torch, saved as TorchScript and ONNX files, and scored from the files (no pickle).

The policy here imitates the damped-least-squares CLIK for a few hundred gradient steps on random observations
of the native vector env: a stand-in for any network a user trains elsewhere. Run::

    python examples/torch_policy_file.py --out policies/
    python baselines/evaluate.py --env UR3LineTracking-v0 --sim kinematic --suite test \\
        --policy torchscript:policies/policy.pt --policy onnx:policies/policy.onnx --out results/files

A file written elsewhere works the same if its network maps a float32 batch (N, 39) to (N, 6) actions.
"""

from __future__ import annotations

import argparse
import pathlib
import warnings

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import ur3_gym  # noqa: F401
from ur3_gym import controllers

ENV_ID = "UR3LineTracking-v0"


def fit_policy(steps: int = 300, seed: int = 0) -> nn.Module:
    """An MLP fitted to the DLS CLIK's actions on observations of random references (its own states)."""
    torch.manual_seed(seed)
    venv = gym.make_vec(ENV_ID, num_envs=64, vectorization_mode="vector_entry_point", sim="kinematic", randomize=True)
    teacher = controllers.make("clik-dls", venv)
    obs, _ = venv.reset(seed=seed)
    xs, ys = [], []
    for _ in range(40):
        action = teacher.predict(obs)[0]
        xs.append(obs.copy())
        ys.append(action)
        obs, *_ = venv.step(action)
    venv.close()
    x, y = torch.as_tensor(np.concatenate(xs)), torch.as_tensor(np.concatenate(ys))
    scale = x.std(dim=0).clamp_min(1e-3)
    net = nn.Sequential(nn.Linear(39, 64), nn.Tanh(), nn.Linear(64, 6), nn.Tanh())
    model = nn.Sequential(Normalise(x.mean(dim=0), scale), net)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(steps):
        loss = ((model(x) - y) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return model.eval()


class Normalise(nn.Module):
    """``(x - mean) / scale``, inside the network so that the files carry it."""

    def __init__(self, mean: torch.Tensor, scale: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("mean", mean)
        self.register_buffer("scale", scale)

    def forward(self, x):  # noqa: D102
        return (x - self.mean) / self.scale


def save(model: nn.Module, folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """The model as ``folder/policy.pt`` (TorchScript) and ``folder/policy.onnx`` (needs onnx)."""
    folder.mkdir(parents=True, exist_ok=True)
    example = torch.zeros(1, 39)
    script, onnx_file = folder / "policy.pt", folder / "policy.onnx"
    torch.jit.save(torch.jit.trace(model, example), str(script))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript-based exporter's deprecation notice
        torch.onnx.export(model, (example,), str(onnx_file), input_names=["observation"], output_names=["action"],
                          dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}}, dynamo=False)  # fmt: skip
    return script, onnx_file


def load_module(env, path: str = "policies/policy.pt") -> nn.Module:
    """A ``python:`` factory that hands ur3_gym the torch module itself (``...:load_module:path=FILE``)."""
    return torch.jit.load(path, map_location="cpu").eval()


def main() -> None:  # noqa: D103
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("policies"))
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    print("wrote", *save(fit_policy(args.steps), args.out))


if __name__ == "__main__":
    main()
