"""The command line of ``ur3-gym-export``: a model zip as an ONNX or TorchScript file (``policies.exported``)."""

from __future__ import annotations

from ur3_gym.cliutil import ArgumentParser, run_command
from ur3_gym.policies.exported import FORMATS, export_model

__all__ = ["build_parser", "main"]


def build_parser() -> ArgumentParser:
    """The command-line interface of ``ur3-gym-export``."""
    p = ArgumentParser(
        prog="ur3-gym-export",
        description="Export a model saved by train.py (PPO, SAC, TD3, residual agents, BC and DAgger students) as "
        "a policy file that loads without pickle: evaluate.py --policy onnx:OUT.onnx or torchscript:OUT.pt.",
        epilog="Loading the zip runs its pickled parts: export only model files you trust. The exported file is "
        "data: its network, and as metadata the policy io, a residual agent's base and scale, a student's frames.",
    )
    p.add_argument("model", metavar="MODEL.zip", help="a model saved by train.py")
    p.add_argument("out", metavar="OUT", help=f"the file to write; its suffix picks the format ({', '.join(FORMATS)})")
    return p


def _run(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    out = export_model(args.model, args.out)
    kind = FORMATS[out.suffix]
    print(f"wrote {out}; score it with: python baselines/evaluate.py --policy {kind}:{out} ...")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: one ``error: ...`` line and a non-zero status on failure."""
    return run_command(lambda: _run(argv))
