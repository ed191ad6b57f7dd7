"""The observation layout shared by the environments and every controller.

A controller (classical or learned) reads only this vector; ``obs_slice(name)`` gives a field's slice.
"""

from __future__ import annotations

__all__ = ["OBS_LAYOUT", "OBS_SIZE", "obs_slice"]

# Observation layout: name -> (start, stop). Every controller (classical or learned) reads only this vector.
OBS_LAYOUT: dict[str, tuple[int, int]] = {}
for _name, _size in (
    ("q", 6),  # joint positions [rad]
    ("qd", 6),  # joint velocities [rad/s]
    ("position", 3),  # flange position [m], DH base frame
    ("quaternion", 4),  # flange orientation (w, x, y, z)
    ("desired_position", 3),  # reference position at the next control instant [m]
    ("desired_quaternion", 4),  # reference orientation at the next control instant (w, x, y, z)
    ("desired_linear_velocity", 3),  # mean reference velocity over the next control period [m/s]
    ("desired_angular_velocity", 3),  # mean reference angular velocity over the next control period [rad/s]
    ("position_error", 3),  # reference position now minus flange position [m]
    ("orientation_error", 3),  # quaternion error of the reference orientation now and the flange's
    ("phase", 1),  # time / duration of the reference, in [0, 1]
):
    _start = max((stop for _, stop in OBS_LAYOUT.values()), default=0)
    OBS_LAYOUT[_name] = (_start, _start + _size)
OBS_SIZE = max(stop for _, stop in OBS_LAYOUT.values())


def obs_slice(name: str) -> slice:
    """The slice of the observation vector that holds ``name`` (a key of ``OBS_LAYOUT``)."""
    if name not in OBS_LAYOUT:
        raise KeyError(f"observation has no field {name!r}; fields: {list(OBS_LAYOUT)}")
    return slice(*OBS_LAYOUT[name])
