"""The real arm's imperfections: calibration error, sensor noise, command delay, speed-loop lag, position control.

The package's API is re-exported here (``realism.Realism``, ``realism.PRESETS``, ``realism.CommandPipeline``,
...); each name has one home among its modules:

- ``settings``: ``Realism``, its ``PRESETS``, ``resolve_realism`` and ``parse_realism``;
- ``draws``: an episode's random draws (``draw_episode``), ``perturbed_table`` and ``measure_joints``;
- ``pipeline``: the command pipeline, ``CommandPipeline`` and ``OneEnvPipeline``.

The design behind it: ``docs/design.md``, section ``ur3_gym.realism``.
"""

from ur3_gym.realism.draws import (
    EpisodeArrays,
    EpisodeDraws,
    draw_episode,
    draw_episode_arrays,
    measure_joints,
    perturbed_table,
)
from ur3_gym.realism.pipeline import CommandPipeline, OneEnvPipeline
from ur3_gym.realism.settings import CONTROL_MODES, DYNAMICS_FIELDS, PRESETS, Realism, parse_realism, resolve_realism

__all__ = [
    "CONTROL_MODES",
    "PRESETS",
    "DYNAMICS_FIELDS",
    "Realism",
    "EpisodeDraws",
    "EpisodeArrays",
    "CommandPipeline",
    "OneEnvPipeline",
    "resolve_realism",
    "parse_realism",
    "draw_episode",
    "draw_episode_arrays",
    "perturbed_table",
    "measure_joints",
]
