"""The failures that the library raises and the command lines report, below both.

``ur3_gym.cliutil.run_command`` turns each expected failure into one ``error:`` line and an exit status; the
exceptions it knows beyond Python's own live here, at the bottom of the layers, so that the command-line layer
reads them without importing the policies (which raise them) and the policies without importing the command line.
"""

from __future__ import annotations

__all__ = ["PolicyFailure"]


class PolicyFailure(RuntimeError):
    """A user policy raised: its label and where (the exception it raised is the cause)."""
