"""The line task: a straight segment at constant orientation."""

from __future__ import annotations

import math

import numpy as np

from ur3_gym.robots import RobotSpec
from ur3_gym.tasks import references as traj
from ur3_gym.tasks.base import Task, random_point, random_tool_orientation, reach_scale, scale_point

__all__ = ["LineTask", "BENCHMARK_LINE"]

_C91, _S91 = math.cos(math.radians(91.0)), math.sin(math.radians(91.0))
# The fixed line, for the UR3: 0.26 m along the base y axis at x = -0.28 m, z = 0.25 m, in 16 s (quintic
# timing), with the tool held horizontal along -y and tilted 1 degree down (orientation Rx(91 deg)). On the
# way the last joint's axis lines up with the shoulder axes to within 1 degree: the wrist singularity
# (sin q5 = 0), approached to |sin q5| = 0.0175, as the report's line passed through a singularity. The exact
# joint path stays (just) within the UR3 speed limits, so a perfect tracker exists; the Jacobian
# pseudo-inverse saturates the wrist speeds there. Other robots: positions x reach ratio, duration x speed ratio.
BENCHMARK_LINE = {
    "start": (-0.28, -0.32, 0.25),
    "end": (-0.28, -0.06, 0.25),
    "orientation": ((1.0, 0.0, 0.0), (0.0, _C91, -_S91), (0.0, _S91, _C91)),
    "duration": 16.0,
}


class LineTask(Task):
    """Track a straight line at constant orientation."""

    name = "line"
    env_name = "Line"
    default_duration = BENCHMARK_LINE["duration"]
    summary = "a straight line at constant orientation"
    benchmark_text = (
        "the fixed benchmark line (``ur3_gym.tasks.line.BENCHMARK_LINE``): on the UR3 0.26 m at constant "
        "orientation in 16 s, passing within 1 degree of the wrist singularity"
    )

    def fixed_reference(self, robot: RobotSpec, duration: float, timing: str) -> traj.LineReference:  # noqa: D102
        cfg = BENCHMARK_LINE
        return traj.LineReference(
            duration=duration,
            timing=timing,
            dh=robot.dh,
            start=scale_point(cfg["start"], robot),
            end=scale_point(cfg["end"], robot),
            orientation=np.array(cfg["orientation"]),
        )

    def random_candidate(self, rng, robot: RobotSpec, duration: float, timing: str) -> traj.LineReference:
        """A random line, 0.1 to 0.3 m long on the UR3 (x reach ratio), orientation held (unchecked)."""
        scale = reach_scale(robot)
        start = random_point(rng, robot)
        direction = rng.normal(size=3)
        end = start + scale * rng.uniform(0.1, 0.3) * direction / np.linalg.norm(direction)
        return traj.LineReference(
            duration=duration,
            timing=timing,
            dh=robot.dh,
            start=start,
            end=end,
            orientation=random_tool_orientation(rng),
        )
