"""Train a stable-baselines3 agent on a ur3_gym task; the work is in ``ur3_gym.training`` (``--help``)."""

import signal
import sys

# Before the slow imports: a shell without job control starts a background command with SIGINT ignored, and
# Python keeps an inherited SIG_IGN, so Ctrl-C / kill -INT would neither stop nor save the run.
signal.signal(signal.SIGINT, signal.default_int_handler)

from ur3_gym.training import main  # noqa: E402  (after the handler, on purpose)

if __name__ == "__main__":
    sys.exit(main())
