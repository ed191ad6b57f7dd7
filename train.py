"""Train a stable-baselines3 agent on a ur3_gym task; the work is in ``ur3_gym.training`` (``--help``)."""

import sys

from ur3_gym.training import main

if __name__ == "__main__":
    sys.exit(main())
