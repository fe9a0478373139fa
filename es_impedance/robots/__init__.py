"""Robots as data: :class:`RobotSpec`, the loader, and our own model files.

    import es_impedance as es
    arm = es.load_robot("panda")                      # or "yumi_right", "yumi_left", "panda_hand"
    arm = es.load_robot("my_arm.urdf", tool_frame="tool0")     # a user's URDF or MJCF
    arm = es.load_robot(es.RobotSpec(name="ur", file="ur5e.urdf", tool_frame="tool0"))
    p, R = arm.forward_kinematics(arm.q_home)
    J = arm.jacobian(q); g = arm.gravity(q); M = arm.mass_matrix(q); C = arm.coriolis_matrix(q, qdot)
    q = arm.ik(p_target, R_target)

One model file is the single source for MuJoCo and Pinocchio; the loader checks that they
agree (:func:`check_agreement`).
"""

from .agreement import check_agreement
from .loader import load_robot, mjcf_path, resolve_spec
from .model import RobotModel
from .spec import BUILTIN_SPECS, RobotSpec, builtin_spec, robot_names

__all__ = ["BUILTIN_SPECS", "RobotModel", "RobotSpec", "builtin_spec", "check_agreement", "load_robot",
           "mjcf_path", "resolve_spec", "robot_names"]
