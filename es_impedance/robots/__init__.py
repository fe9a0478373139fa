"""Our own robot models (MJCF shipped as package data) and their loader.

    from es_impedance.robots import load_robot
    arm = load_robot("yumi_right")           # or "yumi_left"
    p, R = arm.forward_kinematics(arm.q_home)
    J = arm.jacobian(q); g = arm.gravity(q); M = arm.mass_matrix(q); C = arm.coriolis_matrix(q, qdot)
    q = arm.ik(p_target, R_target)

One MJCF file per model is the single source for MuJoCo and Pinocchio.
"""

from .loader import RobotModel, load_robot, mjcf_path, robot_names

__all__ = ["RobotModel", "load_robot", "mjcf_path", "robot_names"]
