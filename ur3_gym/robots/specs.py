"""Robot descriptions: one ``RobotSpec`` per UR model, holding everything the simulator, the URDF and the tasks need.

The design behind it: ``docs/design.md``, section ``ur3_gym.robots.specs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ur3_gym import kinematics as kin

__all__ = [
    "RobotSpec",
    "Workspace",
    "UR3_SPEC",
    "ROBOTS",
    "DH_BASE_IN_BASE_LINK",
    "get_robot",
    "resolve_robot",
    "ros_link_to_dh",
]

# ROS puts base_link at Rz(pi) of the DH base (UR_FACTS.md); we follow it, so a pose in the DH base frame maps
# to the URDF/world frame as T_world = DH_BASE_IN_BASE_LINK @ T_dh. Rz(pi) is its own inverse.
DH_BASE_IN_BASE_LINK = np.diag([-1.0, -1.0, 1.0, 1.0])

_DEG = math.pi / 180.0
_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class Workspace:
    """The region random references are drawn from: a thick cylinder shell about the base axis (DH base frame).

    Attributes:
        radius: (min, max) distance of a point from the base z axis [m].
        height: (min, max) height of a point above the base [m].
    """

    radius: tuple[float, float]
    height: tuple[float, float]


# The UR3's workspace and nominal pose: every other model's are derived from them.
_UR3_WORKSPACE = Workspace(radius=(0.2, 0.4), height=(0.1, 0.4))
# Shoulder lifted, elbow up, wrist pointing down (official convention).
_HOME_Q = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)


@dataclass(frozen=True)
class RobotSpec:
    """Kinematic and physical description of a six-joint UR arm.

    Attributes:
        name: Model name, e.g. "UR3".
        dh: Official-convention DH table.
        masses: Link masses shoulder..wrist 3 [kg], length 6.
        base_mass: Mass of the base [kg].
        coms: Centre of mass of link i in DH frame i [m], 6 x 3 (links shoulder..wrist 3, frames 1..6).
        inertias: Inertia tensor of link i about its centre of mass, in the axes of DH frame i [kg m^2], 6 x 3 x 3.
        q_min: Lower joint position limits [rad], length 6.
        q_max: Upper joint position limits [rad], length 6.
        qd_max: Joint speed limits [rad/s], length 6.
        effort: Joint effort limits [Nm], length 6.
        link_radii: Radii of the joint housings shoulder..wrist 3 [m], length 6, for the URDF's shapes.
        base_radius: Radius of the base housing [m].
        home_q: The nominal configuration [rad] (official convention) whose IK branch the environments
            start from: shoulder lifted, elbow up, wrist pointing down.
        workspace: Where the random references of the tasks are drawn: the UR3's scaled by reach / UR3 reach,
            height included (measured from the base). On the UR5, UR5e, UR10, UR10e and UR16e its top outer
            corner (4-11 % of it) is out of reach with the tool pointing down; the tasks reject references
            that leave the reachable workspace.
        urdf_name: File name of the generated URDF in the ``ur3_gym.assets`` package; default
            ``"<name lower-case>.urdf"``.
    """

    name: str
    dh: kin.DHTable
    masses: tuple[float, ...]
    base_mass: float
    coms: tuple[tuple[float, float, float], ...]
    inertias: tuple[tuple[tuple[float, float, float], ...], ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    qd_max: tuple[float, ...]
    effort: tuple[float, ...]
    link_radii: tuple[float, ...]
    base_radius: float
    home_q: tuple[float, ...] = _HOME_Q
    workspace: Workspace = _UR3_WORKSPACE
    urdf_name: str = ""

    def __post_init__(self) -> None:
        """Check every per-joint field has six entries and every inertia is physical; name the URDF."""
        for field in ("masses", "q_min", "q_max", "qd_max", "effort", "link_radii", "home_q"):
            if len(getattr(self, field)) != 6:
                raise ValueError(f"RobotSpec.{field}: expected 6 values, got {len(getattr(self, field))}")
        if np.shape(self.coms) != (6, 3):
            raise ValueError(f"RobotSpec.coms: expected shape (6, 3), got {np.shape(self.coms)}")
        if np.shape(self.inertias) != (6, 3, 3):
            raise ValueError(f"RobotSpec.inertias: expected shape (6, 3, 3), got {np.shape(self.inertias)}")
        for i, inertia in enumerate(np.asarray(self.inertias, dtype=float)):
            _check_inertia(inertia, f"RobotSpec.inertias[{i}] ({self.name})")
        if not all(m > 0 for m in self.masses) or not self.base_mass > 0:
            raise ValueError(f"RobotSpec: expected positive masses, got {self.masses} and base {self.base_mass}")
        if not self.urdf_name:
            object.__setattr__(self, "urdf_name", f"{self.name.lower()}.urdf")

    @property
    def reach(self) -> float:
        """Upper arm plus forearm length |a2| + |a3| [m]: the scale the tasks' references are sized by."""
        return abs(self.dh.a[1]) + abs(self.dh.a[2])

    @property
    def home_q_array(self) -> np.ndarray:
        """Home configuration as a (6,) array [rad]."""
        return np.asarray(self.home_q, dtype=float)

    @property
    def urdf_path(self) -> str:
        """Path of the packaged URDF of this model."""
        from importlib import resources

        return str(resources.files("ur3_gym.assets").joinpath(self.urdf_name))

    @property
    def q_min_array(self) -> np.ndarray:
        """Lower joint limits as a (6,) array [rad]."""
        return np.asarray(self.q_min, dtype=float)

    @property
    def q_max_array(self) -> np.ndarray:
        """Upper joint limits as a (6,) array [rad]."""
        return np.asarray(self.q_max, dtype=float)

    @property
    def qd_max_array(self) -> np.ndarray:
        """Joint speed limits as a (6,) array [rad/s]."""
        return np.asarray(self.qd_max, dtype=float)


def _check_inertia(inertia: np.ndarray, name: str) -> None:
    """Raise unless ``inertia`` is symmetric with positive principal moments obeying the triangle inequality."""
    if not np.allclose(inertia, inertia.T, rtol=0, atol=1e-15):
        raise ValueError(f"{name}: expected a symmetric tensor, got {inertia.tolist()}")
    moments = np.linalg.eigvalsh(inertia)
    # A rigid body's principal moments satisfy I_a + I_b >= I_c (equality for a flat body); 1e-9 for the
    # rounding of the published figures.
    if moments.min() <= 0 or moments[0] + moments[1] < moments[2] - 1e-9:
        raise ValueError(f"{name}: expected a physical inertia tensor, got principal moments {moments.tolist()}")


# --------------------------------------------------------------------------------------------------
# Frame conversions
# --------------------------------------------------------------------------------------------------


def _exact(v: float) -> float:
    """``v`` snapped to the nearest integer when within 1e-15 of it: cos(pi/2) is 6e-17, not 0."""
    r = round(v)
    return float(r) if abs(v - r) < 1e-15 else v


def _rx(angle: float) -> np.ndarray:
    c, s = _exact(math.cos(angle)), _exact(math.sin(angle))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF roll-pitch-yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, with exact multiples of pi/2."""
    cr, sr = _exact(math.cos(roll)), _exact(math.sin(roll))
    cp, sp = _exact(math.cos(pitch)), _exact(math.sin(pitch))
    cy, sy = _exact(math.cos(yaw)), _exact(math.sin(yaw))
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def _tensor(ixx: float, ixy: float, ixz: float, iyy: float, iyz: float, izz: float) -> np.ndarray:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def ros_link_to_dh(dh: kin.DHTable, i: int, com, rpy, tensor) -> tuple[np.ndarray, np.ndarray]:
    """A link inertial as the ROS description publishes it, re-expressed in the DH frame of that link.

    ``DH frame i = ROS link i @ Tx(a_i) @ Rx(alpha_i)`` (module docstring), so a point maps as
    ``p_dh = Rx(alpha_i)^T (p_ros - a_i x)`` and the tensor as ``I_dh = Rx^T R_rpy I R_rpy^T Rx``.

    Args:
        dh: Official DH table of the arm.
        i: Link index, 0 (shoulder) .. 5 (wrist 3).
        com: Centre of mass in the ROS link frame [m], (3,).
        rpy: Roll, pitch, yaw of the frame the tensor is given in [rad], (3,).
        tensor: ``(ixx, ixy, ixz, iyy, iyz, izz)`` in that frame [kg m^2].

    Returns:
        ``(com_dh, inertia_dh)``: (3,) and (3, 3).
    """
    rx = _rx(dh.alpha[i])
    com_dh = rx.T @ (np.asarray(com, dtype=float) - np.array([dh.a[i], 0.0, 0.0]))
    r = rx.T @ _rpy(*rpy)
    return com_dh, r @ _tensor(*tensor) @ r.T


def _as_tuples(array: np.ndarray) -> tuple:
    """Nested tuples of Python floats (hashable, frozen), with -0.0 written as 0.0."""
    if array.ndim == 1:
        return tuple(float(v) + 0.0 for v in array)
    return tuple(_as_tuples(a) for a in array)


def _from_ros(dh: kin.DHTable, links) -> tuple[tuple, tuple]:
    """``coms`` and ``inertias`` fields from the six published (com, rpy, tensor) rows of the ROS description."""
    converted = [ros_link_to_dh(dh, i, *link) for i, link in enumerate(links)]
    return _as_tuples(np.array([c for c, _ in converted])), _as_tuples(np.array([t for _, t in converted]))


def _solid_cylinder_inertias(dh: kin.DHTable, masses, radii) -> tuple:
    """The UR3's inertias: solid cylinders of the link's mass and housing radius along its longer offset.

    The v0 environments' PyBullet dynamics were recorded with these; they are kept so that stored episodes
    replay. In URDF link i the cylinder runs along x if |a_i| > |d_i| (upper arm, forearm) else along z, with
    length ``max(|a_i|, |d_i|, 2 r_i)``; the tensor is then turned into DH frame i's axes (exact: Rx(alpha)
    is a signed permutation).
    """
    out = []
    for i in range(6):
        a, d, r, m = dh.a[i], dh.d[i], radii[i], masses[i]
        axis = np.array([1.0, 0, 0]) if abs(a) > abs(d) else np.array([0, 0, 1.0])
        length = max(abs(a), abs(d), 2 * r)
        uu = np.outer(axis, axis)
        link_tensor = m * (3 * r**2 + length**2) / 12.0 * (np.eye(3) - uu) + 0.5 * m * r**2 * uu
        rx = _rx(dh.alpha[i])
        out.append(rx.T @ link_tensor @ rx)
    return _as_tuples(np.array(out))


def _cylinder(ixx_iyy: float, izz: float) -> tuple[float, ...]:
    """A tensor the description gives as a cylinder approximation: ixx = iyy, no products."""
    return (ixx_iyy, 0.0, 0.0, ixx_iyy, 0.0, izz)


def _scaled_workspace(dh: kin.DHTable) -> Workspace:
    """The UR3's workspace scaled by reach / UR3 reach (height measured from the base, so scaled too)."""
    s = (abs(dh.a[1]) + abs(dh.a[2])) / (abs(kin.UR3.a[1]) + abs(kin.UR3.a[2]))
    ws = _UR3_WORKSPACE
    return Workspace(radius=(ws.radius[0] * s, ws.radius[1] * s), height=(ws.height[0] * s, ws.height[1] * s))


# Position limits (UR_FACTS.md section 3): +-360 deg, elbow +-180 deg (the ROS files' deliberate half range).
# Wrist 3 of the UR3 and UR3e has no limit on the real arm; it is kept at +-360 deg here, as on the other
# models, so every joint has a finite range the environments can normalise and check.
_Q_MAX = (360 * _DEG, 360 * _DEG, 180 * _DEG, 360 * _DEG, 360 * _DEG, 360 * _DEG)
_Q_MIN = tuple(-v for v in _Q_MAX)
# Speed limits [rad/s] (section 2): the three classes of joint speed in the UR manuals.
_SPEED_SMALL = (180 * _DEG,) * 3 + (360 * _DEG,) * 3  # UR3, UR3e
_SPEED_MEDIUM = (180 * _DEG,) * 6  # UR5, UR5e
_SPEED_LARGE = (120 * _DEG,) * 2 + (180 * _DEG,) * 4  # UR10, UR10e, UR16e

# Housing radii [m]: read off the UR3 dimension drawing (joint diameters ~90, ~75 and ~63 mm); no other
# model's are published, so they are the UR3's scaled by the footprint (base) radius ratio.
_UR3_LINK_RADII = (0.045, 0.045, 0.0375, 0.032, 0.032, 0.032)
_UR3_BASE_RADIUS = 0.064


def _radii(base_radius: float) -> tuple[float, ...]:
    return tuple(r * (base_radius / _UR3_BASE_RADIUS) for r in _UR3_LINK_RADII)


# UR3 (CB3): centres of mass as the CB3 table gives them, in the DH link frames (they agree with the ROS
# description's UR3 figures after conversion; tests/test_robots.py checks it).
_UR3_MASSES = (2.0, 3.42, 1.26, 0.8, 0.8, 0.35)
UR3_SPEC = RobotSpec(
    name="UR3",
    dh=kin.UR3,
    masses=_UR3_MASSES,
    base_mass=2.0,
    coms=(
        (0.0, -0.02, 0.0),
        (0.13, 0.0, 0.1157),
        (0.05, 0.0, 0.0238),
        (0.0, 0.0, 0.01),
        (0.0, 0.0, 0.01),
        (0.0, 0.0, -0.02),
    ),
    inertias=_solid_cylinder_inertias(kin.UR3, _UR3_MASSES, _UR3_LINK_RADII),
    q_min=_Q_MIN,
    q_max=_Q_MAX,
    qd_max=_SPEED_SMALL,
    effort=(56.0, 56.0, 28.0, 12.0, 12.0, 12.0),
    link_radii=_UR3_LINK_RADII,
    base_radius=_UR3_BASE_RADIUS,
)

_PI2 = 1.570796326794897  # pi/2 as the description's files write it

# The ROS description's inertials (UR_FACTS.md section 6), links shoulder..wrist 3, each
# (centre of mass in the ROS link frame [m], inertia frame roll-pitch-yaw [rad], (ixx, ixy, ixz, iyy, iyz, izz)).
_ROS_INERTIALS = {
    "ur3e": (
        ((0.0, 0.0, -0.02), (_PI2, 0, 0), (0.0027657, 0.0000096, -0.0000149, 0.0021501, 0.0001873, 0.0025626)),
        ((-0.11355, 0.0, 0.1157), (0, 0, 0), (0.0042623, -0.0000409, -0.0014960, 0.0460284, -0.0000129, 0.0448947)),
        ((-0.1632, 0.0, 0.0238), (0, 0, 0), (0.0010511, 0.0, -0.0000331, 0.0113396, 0.0000022, 0.0110895)),
        ((0.0, -0.01, 0.0), (_PI2, 0, 0), (0.0008174, -0.0000005, 0.0000021, 0.0006844, 0.0000617, 0.0005497)),
        ((0.0, 0.01, 0.0), (-_PI2, 0, 0), (0.0006059, -0.0000006, -0.0000006, 0.0005837, -0.0000271, 0.0003831)),
        ((0.0, 0.0, -0.02), (0, 0, 0), (0.0001080, -0.0000001, -0.0000001, 0.0001086, -0.0000002, 0.0001371)),
    ),
    "ur5": (
        ((0.0, -0.00193, -0.02561), (0, 0, 0), _cylinder(0.0149724, 0.01040625)),
        ((-0.2125, 0.0, 0.11336), (0, _PI2, 0), _cylinder(0.133886, 0.0151074)),
        ((-0.24225, 0.0, 0.0265), (0, _PI2, 0), _cylinder(0.0312168, 0.004095)),
        ((0.0, -0.01634, -0.0018), (0, 0, 0), _cylinder(0.00201389, 0.0021942)),
        ((0.0, 0.01634, -0.0018), (0, 0, 0), _cylinder(0.00183104, 0.0021942)),
        ((0.0, 0.0, -0.001159), (0, 0, 0), _cylinder(8.06248e-05, 0.000132117)),
    ),
    "ur5e": (
        ((0.0, -0.00193, -0.02561), (_PI2, 0, 0),
         (0.00700210, 0.00000073, -0.00001053, 0.00648091, 0.00049994, 0.00657286)),
        ((-0.2125, 0.0, 0.11336), (0, 0, 0),
         (0.01505885, -0.00005400, 0.00000563, 0.33388086, -0.00000181, 0.33247207)),
        ((-0.2422, 0.0, 0.0265), (0, 0, 0), (0.00399632, -0.00001365, 0.00137272, 0.07879254, -0.00000660, 0.07848510)),
        ((0.0, -0.01634, -0.0018), (_PI2, 0, 0),
         (0.00165491, -0.00000282, -0.00000438, 0.00135962, 0.00010157, 0.00126279)),
        ((0.0, 0.01634, -0.0018), (-_PI2, 0, 0),
         (0.00135617, -0.00000274, 0.00000444, 0.00127827, -0.00005048, 0.00096614)),
        ((0.0, 0.0, -0.001159), (0, 0, 0), (0.00018694, 0.00000006, -0.00000017, 0.00018908, -0.00000092, 0.00025756)),
    ),
    "ur10": (
        ((0.021, -0.027, 0.0), (_PI2, 0, 0), (0.03408, 0.00002, -0.00425, 0.03529, 0.00008, 0.02156)),
        ((-0.232, 0.0, 0.158), (0, 0, 0), (0.02814, 0.00005, -0.01561, 0.77068, 0.00002, 0.76943)),
        ((-0.3323, 0.0, 0.068), (0, 0, 0), (0.01014, 0.00008, 0.00916, 0.30928, 0.0, 0.30646)),
        ((0.0, -0.018, 0.007), (_PI2, 0, 0), (0.00296, -0.00001, 0.0, 0.00222, -0.00024, 0.00258)),
        ((0.0, 0.018, -0.007), (-_PI2, 0, 0), (0.00296, -0.00001, 0.0, 0.00222, -0.00024, 0.00258)),
        ((0.0, 0.0, -0.026), (0, 0, 0), (0.00040, 0.0, 0.0, 0.00041, 0.0, 0.00034)),
    ),
    "ur10e": (
        ((0.021, -0.027, 0.0), (_PI2, 0, 0), (0.03408, 0.00002, -0.00425, 0.03529, 0.00008, 0.02156)),
        ((-0.2327, 0.0, 0.158), (0, 0, 0), (0.02814, 0.00005, -0.01561, 0.77068, 0.00002, 0.76943)),
        ((-0.33155, 0.0, 0.068), (0, 0, 0), (0.01014, 0.00008, 0.00916, 0.30928, 0.0, 0.30646)),
        ((0.0, -0.018, 0.007), (_PI2, 0, 0), (0.00296, -0.00001, 0.0, 0.00222, -0.00024, 0.00258)),
        ((0.0, 0.018, -0.007), (-_PI2, 0, 0), (0.00296, -0.00001, 0.0, 0.00222, -0.00024, 0.00258)),
        ((0.0, 0.0, -0.026), (0, 0, 0), (0.00040, 0.0, 0.0, 0.00041, 0.0, 0.00034)),
    ),
    "ur16e": (
        ((0.0, -0.030, -0.016), (_PI2, 0, 0), (0.03351, 0.00002, -0.00001, 0.03374, 0.00374, 0.02100)),
        ((-0.1764, 0.0, 0.16), (0, 0, 0), (0.02796, -0.00010, -0.00720, 0.47558, 0.00003, 0.47635)),
        ((-0.166, 0.0, 0.065), (0, 0, 0), (0.01091, 0.00006, 0.01012, 0.12060, 0.00001, 0.11714)),
        ((0.0, -0.011, -0.009), (_PI2, 0, 0), (0.00609, -0.00001, 0.0, 0.00245, 0.00083, 0.00579)),
        ((0.0, 0.012, -0.018), (-_PI2, 0, 0), (0.00389, -0.00001, 0.0, 0.00219, -0.00045, 0.00363)),
        ((0.0, 0.0, -0.044), (0, 0, 0), (0.00117, 0.0, 0.0, 0.00118, 0.0, 0.00084)),
    ),
}  # fmt: skip


def _spec(name: str, dh: kin.DHTable, masses, base_mass, qd_max, effort, base_radius) -> RobotSpec:
    """A model other than the UR3: inertials from the ROS description, workspace scaled by reach."""
    coms, inertias = _from_ros(dh, _ROS_INERTIALS[name.lower()])
    return RobotSpec(
        name=name,
        dh=dh,
        masses=masses,
        base_mass=base_mass,
        coms=coms,
        inertias=inertias,
        q_min=_Q_MIN,
        q_max=_Q_MAX,
        qd_max=qd_max,
        effort=effort,
        link_radii=_radii(base_radius),
        base_radius=base_radius,
        workspace=_scaled_workspace(dh),
    )


# Masses (section 1), speed and effort limits (section 2). Base radii: half the catalogue footprint diameters
# (128, 149 and 190 mm), which UR_FACTS does not list: they only shape the drawn and colliding base.
UR3E_SPEC = _spec(
    "UR3e", kin.UR3E, (1.98, 3.4445, 1.437, 0.871, 0.805, 0.261), 2.0, _SPEED_SMALL, (54, 54, 28, 9, 9, 9), 0.064
)
UR5_SPEC = _spec(
    "UR5", kin.UR5, (3.7, 8.393, 2.33, 1.219, 1.219, 0.1879), 4.0, _SPEED_MEDIUM, (150, 150, 150, 28, 28, 28), 0.0745
)
UR5E_SPEC = _spec(
    "UR5e", kin.UR5E, (3.761, 8.058, 2.846, 1.37, 1.3, 0.365), 4.0, _SPEED_MEDIUM, (150, 150, 150, 28, 28, 28), 0.0745
)
UR10_SPEC = _spec(
    "UR10", kin.UR10, (7.1, 12.7, 4.27, 2.0, 2.0, 0.365), 4.0, _SPEED_LARGE, (330, 330, 150, 56, 56, 56), 0.095
)
# UR10e wrist efforts: mainline's 54 Nm (older copies of the file say 56).
UR10E_SPEC = _spec(
    "UR10e", kin.UR10E, (7.369, 13.051, 3.989, 2.1, 1.98, 0.615), 4.0, _SPEED_LARGE, (330, 330, 150, 54, 54, 54), 0.095
)
UR16E_SPEC = _spec(
    "UR16e", kin.UR16E, (7.369, 10.45, 4.321, 2.18, 2.033, 0.907), 4.0, _SPEED_LARGE, (330, 330, 150, 54, 54, 54), 0.095
)

ROBOTS: dict[str, RobotSpec] = {
    spec.name.lower(): spec for spec in (UR3_SPEC, UR3E_SPEC, UR5_SPEC, UR5E_SPEC, UR10_SPEC, UR10E_SPEC, UR16E_SPEC)
}


def get_robot(name: str) -> RobotSpec:
    """The robot description registered under ``name`` (a key of ``ROBOTS``, case-insensitive).

    Raises:
        ValueError: Unknown name; the message lists the models.
    """
    key = str(name).lower()
    if key not in ROBOTS:
        raise ValueError(f"robot: expected one of {sorted(ROBOTS)}, got {name!r}")
    return ROBOTS[key]


def resolve_robot(robot: str | RobotSpec) -> RobotSpec:
    """The robot description that a ``robot`` argument means: a model name or a ``RobotSpec``.

    Every ``robot=`` argument (environments, controllers, residual bases, suites) goes through this, so that it
    means one thing everywhere.

    Args:
        robot: A key of ``ROBOTS`` (case-insensitive, e.g. "ur5e") or a ``RobotSpec`` (returned as it is).

    Returns:
        The ``RobotSpec``.

    Raises:
        ValueError: Unknown model name; the message lists the models.
        TypeError: Neither a string nor a ``RobotSpec``.
    """
    if isinstance(robot, RobotSpec):
        return robot
    if isinstance(robot, str):
        return get_robot(robot)
    raise TypeError(
        f"robot: expected a model name (one of {sorted(ROBOTS)}) or a RobotSpec, got {type(robot).__name__} {robot!r}"
    )
