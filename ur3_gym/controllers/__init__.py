"""Classical controllers of the UR3 kinematics report, as policies with SB3's ``predict``, and their registry.

The package's API is re-exported here (``controllers.make``, ``controllers.BUILTIN_CONTROLLERS``,
``controllers.MPC``, ...); each name has one home among its modules:

- ``base``: the ``Controller`` base class and ``is_stateless``;
- ``clik``: the inverse-kinematics laws (analytic IK, CLIK, adaptive DLS, its Smith predictor) and ``jacobians``;
- ``estimator``: ``WithEstimator``, a controller fed a Kalman filter, and the default pipeline model;
- ``predictive``: the ``MPC`` controller;
- ``registry``: ``BUILTIN_CONTROLLERS``, ``register``, the plugins, ``Choice``;
- ``specs``: ``parse_controller_spec``, ``make``, ``required_env_options`` and ``check_robot``.

The design behind it: ``docs/design.md``, section ``ur3_gym.controllers``.
"""

from ur3_gym.controllers.base import CONTROL_MODES, Controller, is_stateless
from ur3_gym.controllers.clik import (
    CLIK,
    CLIK_METHODS,
    AdaptiveDLS,
    AnalyticIK,
    DelayCompensatedCLIK,
    adaptive_dls_velocities,
    jacobians,
)
from ur3_gym.controllers.estimator import ESTIMATORS, TYPICAL_DELAY, TYPICAL_LAG, WithEstimator
from ur3_gym.controllers.predictive import MPC, MPCSettings
from ur3_gym.controllers.registry import (
    BUILTIN_CONTROLLERS,
    PLUGIN_GROUP,
    BuiltinController,
    Choice,
    controller_spec_forms,
    load_plugins,
    register,
)
from ur3_gym.controllers.specs import ControllerSpec, check_robot, make, parse_controller_spec, required_env_options

__all__ = [
    "BUILTIN_CONTROLLERS",
    "CLIK",
    "CLIK_METHODS",
    "CONTROL_MODES",
    "AdaptiveDLS",
    "AnalyticIK",
    "BuiltinController",
    "Choice",
    "DelayCompensatedCLIK",
    "Controller",
    "ControllerSpec",
    "ESTIMATORS",
    "MPC",
    "MPCSettings",
    "PLUGIN_GROUP",
    "TYPICAL_DELAY",
    "TYPICAL_LAG",
    "WithEstimator",
    "adaptive_dls_velocities",
    "jacobians",
    "check_robot",
    "controller_spec_forms",
    "is_stateless",
    "load_plugins",
    "register",
    "make",
    "parse_controller_spec",
    "required_env_options",
]
