"""URDF of a UR arm, generated from its ``RobotSpec`` so that its geometry is the DH model exactly.

Frames: ``base_link`` is the root, the DH base sits at ``Rz(pi)`` of it (as in ROS). The frame of link i is DH
frame i-1 turned by ``Rz(q_i)``; so joint i+1 sits at ``Tz(d_i) Tx(a_i) Rx(alpha_i)`` of link i, and ``tool0``
at the same offset of link 6 is DH frame 6, the flange: ``T_base_link_tool0(q) = Rz(pi) @ fk(q)``.

Shapes are cylinders sized from the link dimensions and housing radii (UR light-blue joint housings, grey
links), authored here. Each link's inertial is its ``RobotSpec`` mass, centre of mass and inertia tensor, turned
from DH frame i into the link frame (``Tz(d_i) Tx(a_i) Rx(alpha_i)``).

One file per model of ``ur3_gym.robots.ROBOTS``, named by its ``urdf_name`` (``assets/ur3.urdf``,
``assets/ur3e.urdf``, ...). Regenerate them all with ``python -m ur3_gym.urdf`` (a test checks every packaged
file is up to date).
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from ur3_gym.robots import ROBOTS, UR3_SPEC, RobotSpec

__all__ = ["JOINT_NAMES", "LINK_NAMES", "ASSETS_DIR", "build_urdf", "write_all", "main"]

JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
LINK_NAMES = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
_JOINT_COLOUR = "0.40 0.70 0.90 1"  # UR light blue
_LINK_COLOUR = "0.72 0.74 0.76 1"  # UR grey
_COLLISION_SHRINK = 0.9  # collision shapes slightly inside the visuals: links that touch at rest do not collide


def _fmt(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _offset(dh, i: int) -> np.ndarray:
    """``Tz(d_i) Tx(a_i) Rx(alpha_i)`` as a 4x4 matrix (joint i+1's origin in link i, 0-based i)."""
    ca, sa = math.cos(dh.alpha[i]), math.sin(dh.alpha[i])
    return np.array([[1, 0, 0, dh.a[i]], [0, ca, -sa, 0], [0, sa, ca, dh.d[i]], [0, 0, 0, 1.0]])


def _cylinders(radius: float, a: float, d: float, alpha: float) -> list[tuple[str, str, float, float, str]]:
    """Cylinders (xyz, rpy, radius, length, colour) of one link: its tube and the housing of the next joint.

    In link i's frame the tube runs from the origin (on joint i's axis) to ``(a_i, 0, d_i)``, where joint
    i+1's housing sits along that joint's axis ``Rx(alpha_i) z``.
    """
    tube = 0.8 * radius
    shapes = [(_fmt([a, 0, d]), _fmt([alpha, 0, 0]), radius, 2.4 * radius, _JOINT_COLOUR)]
    if abs(d) > 1e-9:
        shapes.append((_fmt([0, 0, d / 2]), "0 0 0", tube, abs(d), _LINK_COLOUR))
    if abs(a) > 1e-9:
        shapes.append((_fmt([a / 2, 0, d]), _fmt([0, math.pi / 2, 0]), tube, abs(a), _LINK_COLOUR))
    return shapes


def _shape_xml(shapes, scale: float, kind: str) -> str:
    out = []
    for xyz, rpy, radius, length, colour in shapes:
        material = f'<material name="c{colour.replace(" ", "_")}"><color rgba="{colour}"/></material>'
        out.append(
            f"    <{kind}>\n"
            f'      <origin xyz="{xyz}" rpy="{rpy}"/>\n'
            f'      <geometry><cylinder radius="{radius * scale:.6g}" length="{length * scale:.6g}"/></geometry>\n'
            + (f"      {material}\n" if kind == "visual" else "")
            + f"    </{kind}>"
        )
    return "\n".join(out)


def _inertia(mass: float, radius: float, length: float, axis: np.ndarray) -> np.ndarray:
    """Inertia of a solid cylinder about its centre, its axis along ``axis``."""
    uu = np.outer(axis, axis)
    side = mass * (3 * radius**2 + length**2) / 12.0
    return side * (np.eye(3) - uu) + 0.5 * mass * radius**2 * uu


def _exact_rx(alpha: float) -> np.ndarray:
    """Rx(alpha) with exact 0 and +-1 for multiples of pi/2, so turning a tensor is a signed permutation."""
    c, s = math.cos(alpha), math.sin(alpha)
    c, s = (float(round(v)) if abs(v - round(v)) < 1e-15 else v for v in (c, s))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _inertial_xml(mass: float, com, inertia: np.ndarray) -> str:
    i = inertia + 0.0  # -0.0 -> 0.0: a product of inertia of exactly zero prints as "0"
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.6g}"/>\n'
        f'      <inertia ixx="{i[0, 0]:.6g}" ixy="{i[0, 1]:.6g}" ixz="{i[0, 2]:.6g}" '
        f'iyy="{i[1, 1]:.6g}" iyz="{i[1, 2]:.6g}" izz="{i[2, 2]:.6g}"/>\n'
        "    </inertial>"
    )


def _link_xml(name: str, mass: float, com, inertia: np.ndarray, shapes) -> str:
    """A link with its inertial, its visual shapes and slightly smaller collision shapes."""
    return (
        f'  <link name="{name}">\n{_inertial_xml(mass, com, inertia)}\n'
        f"{_shape_xml(shapes, 1.0, 'visual')}\n{_shape_xml(shapes, _COLLISION_SHRINK, 'collision')}\n"
        "  </link>"
    )


def build_urdf(spec: RobotSpec = UR3_SPEC) -> str:
    """The URDF text of a UR arm.

    Args:
        spec: Robot description (DH table, masses, centres of mass, limits, housing radii).

    Returns:
        The URDF document.
    """
    dh = spec.dh
    if any(abs(o) > 0 for o in dh.offset):
        raise ValueError(f"build_urdf: expected an official DH table without offsets, got offsets {dh.offset}")
    links, joints = [], []
    base_h = dh.d[0] * 0.6
    base_shapes = [(_fmt([0, 0, base_h / 2]), "0 0 0", spec.base_radius, base_h, _LINK_COLOUR)]
    base_inertia = _inertia(spec.base_mass, spec.base_radius, base_h, np.array([0, 0, 1.0]))
    links.append(_link_xml("base_link", spec.base_mass, [0, 0, base_h / 2], base_inertia, base_shapes))
    for i in range(6):
        a, d = dh.a[i], dh.d[i]
        offset = _offset(dh, i)
        com = (offset @ np.append(spec.coms[i], 1.0))[:3]  # DH frame i -> link frame
        rx = _exact_rx(dh.alpha[i])
        inertia = rx @ np.asarray(spec.inertias[i], dtype=float) @ rx.T  # DH frame i axes -> link frame axes
        shapes = _cylinders(spec.link_radii[i], a, d, dh.alpha[i])
        links.append(_link_xml(LINK_NAMES[i + 1], spec.masses[i], com, inertia, shapes))
        if i == 0:
            xyz, rpy = "0 0 0", _fmt([0, 0, math.pi])  # the DH base at Rz(pi) of base_link
        else:
            xyz, rpy = _fmt([dh.a[i - 1], 0, dh.d[i - 1]]), _fmt([dh.alpha[i - 1], 0, 0])
        joints.append(
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute">\n'
            f'    <parent link="{LINK_NAMES[i]}"/>\n    <child link="{LINK_NAMES[i + 1]}"/>\n'
            f'    <origin xyz="{xyz}" rpy="{rpy}"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{spec.q_min[i]:.17g}" upper="{spec.q_max[i]:.17g}" '
            f'effort="{spec.effort[i]:.6g}" velocity="{spec.qd_max[i]:.17g}"/>\n'
            f'    <dynamics damping="0.0" friction="0.0"/>\n'
            f"  </joint>"
        )
    joints.append(
        '  <joint name="flange_fixed_joint" type="fixed">\n'
        '    <parent link="wrist_3_link"/>\n    <child link="tool0"/>\n'
        f'    <origin xyz="{_fmt([dh.a[5], 0, dh.d[5]])}" rpy="{_fmt([dh.alpha[5], 0, 0])}"/>\n'
        "  </joint>"
    )
    # PyBullet gives a link without <inertial> 1 kg; the flange frame gets a negligible mass instead.
    links.append('  <link name="tool0">\n' + _inertial_xml(1e-6, [0, 0, 0], np.eye(3) * 1e-9) + "\n  </link>")
    header = (
        '<?xml version="1.0"?>\n'
        f"<!-- {spec.name} generated by ur3_gym.urdf from its DH table and published figures; do not edit. -->\n"
        f'<robot name="{spec.name.lower()}">\n'
    )
    return header + "\n".join(links + joints) + "\n</robot>\n"


# The packaged assets folder of a source checkout (the wheel maps it to ``ur3_gym.assets``).
ASSETS_DIR = pathlib.Path(__file__).resolve().parent.parent / "assets"


def write_all(directory: pathlib.Path = ASSETS_DIR) -> list[pathlib.Path]:
    """Write the URDF of every model of ``ROBOTS`` into ``directory``.

    Args:
        directory: Target folder; the source checkout's ``assets/`` by default.

    Returns:
        The paths written, in ``ROBOTS`` order.
    """
    paths = []
    for spec in ROBOTS.values():
        path = pathlib.Path(directory) / spec.urdf_name
        path.write_text(build_urdf(spec))
        paths.append(path)
    return paths


def main() -> None:
    """Regenerate ``assets/<model>.urdf`` for every model."""
    for path in write_all():
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
