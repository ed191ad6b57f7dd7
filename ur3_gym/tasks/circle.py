"""The circle task: one turn of a circle, the tool held at constant orientation."""

from __future__ import annotations

import math

import numpy as np

from ur3_gym.robots import RobotSpec
from ur3_gym.tasks import references as traj
from ur3_gym.tasks.base import Task, random_point, random_tool_orientation, reach_scale, scale_point

__all__ = ["CircleTask", "BENCHMARK_CIRCLE"]

# The fixed circle, for the UR3: radius 0.08 m in the horizontal plane z = 0.20 m about (-0.30, -0.10), one
# turn in 6 s, tool pointing down: well inside the workspace (|sin q5| = 1 and |sin q3| >= 0.7 all along).
# Other robots: centre and radius x reach ratio, duration x speed ratio.
BENCHMARK_CIRCLE = {
    "center": (-0.30, -0.10, 0.20),
    "radius": 0.08,
    "normal": (0.0, 0.0, 1.0),
    "duration": 6.0,
}


class CircleTask(Task):
    """Track one turn of a circle with the tool held at constant orientation."""

    name = "circle"
    env_name = "Circle"
    default_duration = BENCHMARK_CIRCLE["duration"]
    summary = "one turn of a circle, tool orientation held"
    benchmark_text = (
        "the fixed benchmark circle (``ur3_gym.tasks.circle.BENCHMARK_CIRCLE``): on the UR3 radius 0.08 m, "
        "horizontal, tool pointing down, well inside the workspace"
    )

    def fixed_reference(self, robot: RobotSpec, duration: float, timing: str) -> traj.CircleReference:  # noqa: D102
        cfg = BENCHMARK_CIRCLE
        return traj.CircleReference(
            duration=duration,
            timing=timing,
            dh=robot.dh,
            center=scale_point(cfg["center"], robot),
            radius=cfg["radius"] * reach_scale(robot),
            normal=np.array(cfg["normal"]),
            orientation=traj.TOOL_DOWN,
        )

    def random_candidate(self, rng, robot: RobotSpec, duration: float, timing: str) -> traj.CircleReference:
        """A random circle, radius 0.04 to 0.10 m on the UR3 (x reach ratio), orientation held (unchecked)."""
        scale = reach_scale(robot)
        normal = rng.normal(size=3)
        return traj.CircleReference(
            duration=duration,
            timing=timing,
            dh=robot.dh,
            center=random_point(rng, robot),
            radius=scale * rng.uniform(0.04, 0.10),
            normal=normal,
            start_angle=rng.uniform(-math.pi, math.pi),
            orientation=random_tool_orientation(rng),
        )
