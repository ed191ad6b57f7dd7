"""Evaluate the classical controllers and trained agents; see ``ur3_gym.evaluation`` and ``--help``.

With no arguments: every built-in controller on every registered task, both backends, fixed references,
written to ``results/evaluation/``.
"""

import sys

from ur3_gym.evaluation import main

if __name__ == "__main__":
    sys.exit(main())
