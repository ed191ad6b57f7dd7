"""URDF of a UR arm, generated from its ``RobotSpec`` so that its geometry is the DH model exactly.

The design behind it: ``docs/design.md``, section ``ur3_gym.robots.urdf``.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from ur3_gym.robots import ROBOTS, UR3_SPEC, RobotSpec

__all__ = ["JOINT_NAMES", "LINK_NAMES", "ASSETS_DIR", "build_urdf", "same_geometry", "write_all", "main"]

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


def _rz(theta: float) -> np.ndarray:
    """Rz(theta) as a 4x4 matrix."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _offset(dh, i: int) -> np.ndarray:
    """``Rz(offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` as a 4x4 matrix (joint i+1's origin in link i, 0-based i)."""
    ca, sa = math.cos(dh.alpha[i]), math.sin(dh.alpha[i])
    T = np.array([[1, 0, 0, dh.a[i]], [0, ca, -sa, 0], [0, sa, ca, dh.d[i]], [0, 0, 0, 1.0]])
    # No product with Rz(0): the nominal tables' files stay byte for byte what they were before offsets existed.
    return T if dh.offset[i] == 0 else _rz(dh.offset[i]) @ T


def _origin(a: float, d: float, alpha: float, offset: float) -> tuple[str, str]:
    """URDF ``xyz`` and ``rpy`` of ``Rz(offset) Tz(d) Tx(a) Rx(alpha)`` (URDF rpy is ``Rz(yaw) Ry(pitch) Rx(roll)``)."""
    if offset == 0:  # the nominal tables' text, unchanged
        return _fmt([a, 0, d]), _fmt([alpha, 0, 0])
    return _fmt([a * math.cos(offset), a * math.sin(offset), d]), _fmt([alpha, 0, offset])


def _cylinders(radius: float, a: float, d: float, alpha: float, offset: float = 0.0):
    """Cylinders (xyz, rpy, radius, length, colour) of one link: its tube and the housing of the next joint.

    In link i's frame the tube runs from the origin (on joint i's axis) along z to ``d_i`` and then along
    ``Rz(offset_i) x`` by ``a_i``, to where joint i+1's housing sits along that joint's axis
    ``Rz(offset_i) Rx(alpha_i) z``.
    """
    tube = 0.8 * radius
    shapes = [(*_origin(a, d, alpha, offset), radius, 2.4 * radius, _JOINT_COLOUR)]
    if abs(d) > 1e-9:
        shapes.append((_fmt([0, 0, d / 2]), "0 0 0", tube, abs(d), _LINK_COLOUR))
    if abs(a) > 1e-9:
        # A cylinder's axis is its z: Ry(pi/2) lays it along x, Rz(offset) turns it with the link's offset.
        xyz, _ = _origin(a / 2, d, 0.0, offset)
        rpy = _fmt([0, math.pi / 2, 0]) if offset == 0 else _fmt([0, math.pi / 2, offset])
        shapes.append((xyz, rpy, tube, abs(a), _LINK_COLOUR))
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


def _table_text(dh) -> str:
    """The four columns of a DH table, for a generated file's header comment."""
    return "; ".join(f"{name}=({_fmt(getattr(dh, name))})" for name in ("a", "d", "alpha", "offset"))


def _link_xml(name: str, mass: float, com, inertia: np.ndarray, shapes) -> str:
    """A link with its inertial, its visual shapes and slightly smaller collision shapes."""
    return (
        f'  <link name="{name}">\n{_inertial_xml(mass, com, inertia)}\n'
        f"{_shape_xml(shapes, 1.0, 'visual')}\n{_shape_xml(shapes, _COLLISION_SHRINK, 'collision')}\n"
        "  </link>"
    )


def same_geometry(a, b) -> bool:
    """Whether two DH tables have the same four columns (``DHTable`` equality also compares their names)."""
    return all(getattr(a, c) == getattr(b, c) for c in ("d", "a", "alpha", "offset"))


def _payload_inertial(mass: float, com) -> str:
    """``tool0``'s inertial: a point mass at ``com`` (flange frame), or PyBullet's placeholder for none."""
    if mass == 0:
        # PyBullet gives a link without <inertial> 1 kg; the flange frame gets a negligible mass instead.
        return _inertial_xml(1e-6, [0, 0, 0], np.eye(3) * 1e-9)
    # A point mass, as UR's own payload setting (mass and centre of gravity). Its tensor is not quite zero, which
    # no rigid body has (RobotSpec refuses it too); 1e-9 kg m^2 is negligible next to wrist 3's ~2e-4 kg m^2.
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.17g}"/>\n'
        '      <inertia ixx="1e-09" ixy="0" ixz="0" iyy="1e-09" iyz="0" izz="1e-09"/>\n'
        "    </inertial>"
    )


def build_urdf(spec: RobotSpec = UR3_SPEC, dh=None, payload_mass: float = 0.0, payload_com=(0.0, 0.0, 0.0)) -> str:
    """The URDF text of a UR arm.

    Args:
        spec: Robot description (DH table, masses, centres of mass, limits, housing radii).
        dh: The standard-DH table of the arm's geometry (``ur3_gym.kinematics.DHTable``: any lengths, twists
            and joint offsets); default ``spec.dh``. The links' masses, centres of mass and inertias stay the
            spec's, attached to the DH frames of this table.
        payload_mass: Mass of a payload rigidly attached at the flange [kg]; 0 for none.
        payload_com: Its centre of mass in the flange frame (``tool0``, DH frame 6) [m].

    Returns:
        The URDF document; ``build_urdf(spec)`` is the packaged file of the model.

    Raises:
        ValueError: A negative or non-finite payload mass, or a centre of mass that is not 3 finite numbers.
    """
    nominal = dh is None or same_geometry(dh, spec.dh)
    dh = spec.dh if dh is None else dh
    payload_com = np.asarray(payload_com, dtype=float)
    if not (math.isfinite(payload_mass) and payload_mass >= 0):
        raise ValueError(f"build_urdf: payload_mass: expected a finite mass >= 0 kg, got {payload_mass}")
    if payload_com.shape != (3,) or not np.isfinite(payload_com).all():
        raise ValueError(f"build_urdf: payload_com: expected 3 finite numbers [m], got {payload_com.tolist()}")
    links, joints = [], []
    base_h = dh.d[0] * 0.6
    base_shapes = [(_fmt([0, 0, base_h / 2]), "0 0 0", spec.base_radius, base_h, _LINK_COLOUR)]
    base_inertia = _inertia(spec.base_mass, spec.base_radius, base_h, np.array([0, 0, 1.0]))
    links.append(_link_xml("base_link", spec.base_mass, [0, 0, base_h / 2], base_inertia, base_shapes))
    for i in range(6):
        a, d = dh.a[i], dh.d[i]
        offset = _offset(dh, i)
        com = (offset @ np.append(spec.coms[i], 1.0))[:3]  # DH frame i -> link frame
        rot = _exact_rx(dh.alpha[i])
        if dh.offset[i] != 0:
            rot = _rz(dh.offset[i])[:3, :3] @ rot
        inertia = rot @ np.asarray(spec.inertias[i], dtype=float) @ rot.T  # DH frame i axes -> link frame axes
        shapes = _cylinders(spec.link_radii[i], a, d, dh.alpha[i], dh.offset[i])
        links.append(_link_xml(LINK_NAMES[i + 1], spec.masses[i], com, inertia, shapes))
        if i == 0:
            xyz, rpy = "0 0 0", _fmt([0, 0, math.pi])  # the DH base at Rz(pi) of base_link
        else:
            xyz, rpy = _origin(dh.a[i - 1], dh.d[i - 1], dh.alpha[i - 1], dh.offset[i - 1])
        joints.append(
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute">\n'
            f'    <parent link="{LINK_NAMES[i]}"/>\n    <child link="{LINK_NAMES[i + 1]}"/>\n'
            f'    <origin xyz="{xyz}" rpy="{rpy}"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{spec.q_min[i]:.17g}" upper="{spec.q_max[i]:.17g}" '
            f'effort="{spec.effort[i]:.6g}" velocity="{spec.qd_max[i]:.17g}"/>\n'
            f'    <dynamics damping="0.0" friction="0.0"/>\n'
            f"  </joint>"
        )
    xyz, rpy = _origin(dh.a[5], dh.d[5], dh.alpha[5], dh.offset[5])
    joints.append(
        '  <joint name="flange_fixed_joint" type="fixed">\n'
        '    <parent link="wrist_3_link"/>\n    <child link="tool0"/>\n'
        f'    <origin xyz="{xyz}" rpy="{rpy}"/>\n'
        "  </joint>"
    )
    links.append('  <link name="tool0">\n' + _payload_inertial(float(payload_mass), payload_com) + "\n  </link>")
    source = "its DH table" if nominal else f"the DH table {_table_text(dh)}"
    if payload_mass > 0:
        source += f", a {payload_mass:g} kg payload at {_fmt(payload_com)} m in tool0"
    header = (
        '<?xml version="1.0"?>\n'
        f"<!-- {spec.name} generated by ur3_gym.robots.urdf from {source} and published figures; do not edit. -->\n"
        f'<robot name="{spec.name.lower()}">\n'
    )
    return header + "\n".join(links + joints) + "\n</robot>\n"


# The packaged assets folder of a source checkout (the wheel maps it to ``ur3_gym.assets``).
ASSETS_DIR = pathlib.Path(__file__).resolve().parents[2] / "assets"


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
