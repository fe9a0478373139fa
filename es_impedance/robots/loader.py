"""Load our own robot models: one MJCF file feeds both MuJoCo and Pinocchio.

``load_robot(name)`` parses ``<name>.xml`` (shipped in this package) twice, with
``mujoco.MjModel.from_xml_path`` and ``pinocchio.buildModelFromMJCF``, and returns a
:class:`RobotModel` with the kinematics and dynamics an arm controller needs:

    p, R = FK(q)                tool-site position (m) and orientation in the world frame
    J(q) = [J_p; J_w]           (6, n), LOCAL_WORLD_ALIGNED: pdot = J_p qdot, w = J_w qdot,
                                both in world axes at the tool-site origin (= mj_jacSite)
    g(q)                        generalised gravity (N m), M(q) qddot + C(q, qdot) qdot + g(q) = tau
    M(q)                        joint-space mass matrix (kg m^2) including rotor armature
    C(q, qdot)                  Coriolis matrix with Mdot = C + C^T, so Mdot - 2C is skew

Joint damping is not part of these terms: in MuJoCo it is a passive force
(qfrc_passive = -D_joint qdot), here exposed as ``RobotModel.damping``.

Pinocchio 4.1.0's MJCF parser drops the pose of a first jointless body under
<worldbody>; our files therefore hang the robot from an identity-pose root body, and
``load_robot`` checks MuJoCo against Pinocchio at two configurations before returning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from .._validation import positive_float, positive_int
from .._validation import is_numeric
from ..exceptions import ESImpedanceError, InvalidInputError

NQ = 7


@dataclass(frozen=True)
class _Spec:
    file: str
    side: str  # "r" | "l"
    q_home: tuple[float, ...]


# q_home (rad, chain order j1, j2, j7, j3, j4, j5, j6) was found once, offline, with
# RobotModel.ik (damped least squares): the tool at p = (0.38, -0.20, 0.25) m in the base
# frame (in front of the torso, 0.25 m above the base plane, right arm at y < 0) with the
# gripper pointing straight down, R = diag(1, -1, -1). Among IK solutions from 800
# seeded random starts (4 targets x 5 tool yaws x 40), the best-conditioned one with every
# joint >= 15 % of its range from a limit was refined by a hill climb in the self-motion
# (perturb, re-solve IK, keep if min(sigma_min(J), limit margin) grows). Result: sigma_min
# of the 6x7 Jacobian 0.175, every joint >= 17.5 % of its range from its limits, elbow
# out to the side (y = -0.38 m, z = 0.41 m). The left home solves the mirrored pose
# (y -> -y, R -> P R P, P = diag(1, -1, 1)) from the mirrored right home
# (-q1, q2, -q7, q3, -q4, q5, -q6). Rounded to 1e-6 rad (tool within 1e-6 m of the
# target); tests/test_robots.py checks limits, height, conditioning and no crossing.
_ROBOTS: dict[str, _Spec] = {
    "yumi_right": _Spec(
        "yumi_right.xml", "r", (0.976775, -1.321392, -1.148298, 0.772986, -2.111951, 1.281373, -2.264037)
    ),
    "yumi_left": _Spec(
        "yumi_left.xml", "l", (-0.980413, -1.320855, 1.148393, 0.772911, 2.111701, 1.28071, 2.263741)
    ),
}

# YuMi joint numbers in chain order (YuMi's joint 7 sits between joints 2 and 3).
_CHAIN = ("1", "2", "7", "3", "4", "5", "6")


def robot_names() -> tuple[str, ...]:
    """Names accepted by :func:`load_robot`."""
    return tuple(sorted(_ROBOTS))


def mjcf_path(name: str) -> Path:
    """Path of the shipped MJCF file of robot ``name``."""
    spec = _spec(name)
    return Path(str(resources.files(__package__).joinpath(spec.file)))


def _spec(name) -> _Spec:
    if not isinstance(name, str) or name not in _ROBOTS:
        raise InvalidInputError(
            f"name: expected one of the known robots {', '.join(repr(n) for n in robot_names())}, got {name!r}"
        )
    return _ROBOTS[name]


@dataclass(eq=False)
class RobotModel:
    """A fixed-base arm, as MuJoCo and Pinocchio see the same MJCF file.

    Arrays are float64 in chain order (for YuMi: j1, j2, j7, j3, j4, j5, j6); angles in
    rad, velocities in rad/s, torques in N m. The methods share one ``pin_data``, so one
    RobotModel must not be used from several threads at once; each method returns fresh
    arrays.
    """

    name: str
    mjcf_path: Path
    pin_model: pin.Model
    pin_data: pin.Data
    mj_model: mujoco.MjModel
    joint_names: tuple[str, ...]
    tool_frame: str  # Pinocchio frame name == MuJoCo site name of the end effector
    tool_frame_id: int  # Pinocchio frame id
    tool_site_id: int  # MuJoCo site id
    lower: np.ndarray  # joint position limits (rad)
    upper: np.ndarray
    velocity_limit: np.ndarray  # |qdot| bound (rad/s)
    torque_lower: np.ndarray  # actuator ctrlrange (N m)
    torque_upper: np.ndarray
    damping: np.ndarray  # viscous joint damping (N m s/rad), passive in MuJoCo
    armature: np.ndarray  # rotor inertia added to diag(M) (kg m^2)
    q_home: np.ndarray
    _crba_has_armature: bool = field(default=True, repr=False)

    @property
    def nq(self) -> int:
        return self.pin_model.nq

    def make_mj_data(self, q=None) -> mujoco.MjData:
        """A fresh MjData at q (default q_home), zero velocity, kinematics computed."""
        data = mujoco.MjData(self.mj_model)
        data.qpos[:] = self.q_home if q is None else self.check_q(q)
        mujoco.mj_forward(self.mj_model, data)
        return data

    # ------------------------------------------------------------------ validation
    def check_q(self, q, name: str = "q") -> np.ndarray:
        """q as a float64 array of shape (nq,) with finite entries, or InvalidInputError."""
        n = self.nq
        try:
            arr = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidInputError(
                f"{name}: expected an array of {n} joint values (shape ({n},)) for {self.name}, "
                f"got {type(q).__name__}"
            ) from None
        if arr.shape != (n,):
            raise InvalidInputError(
                f"{name}: expected shape ({n},) (one value per joint of {self.name}: "
                f"{', '.join(self.joint_names)}), got shape {arr.shape}"
            )
        if not np.isfinite(arr).all():
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise InvalidInputError(
                f"{name}: expected finite values, got {arr[i]} at index {i} ({self.joint_names[i]})"
            )
        return arr

    def within_limits(self, q, tol: float = 0.0) -> bool:
        """True when lower - tol <= q <= upper + tol for every joint."""
        arr = self.check_q(q)
        return bool(np.all(arr >= self.lower - tol) and np.all(arr <= self.upper + tol))

    # ------------------------------------------------------------------ kinematics
    def forward_kinematics(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Tool-site pose in the world frame: position p (3,) in m, rotation R (3, 3)
        whose columns are the tool axes in world coordinates."""
        arr = self.check_q(q)
        pin.framesForwardKinematics(self.pin_model, self.pin_data, arr)
        oMf = self.pin_data.oMf[self.tool_frame_id]
        return oMf.translation.copy(), oMf.rotation.copy()

    def jacobian(self, q) -> np.ndarray:
        """(6, nq) tool-site Jacobian [J_p; J_w], LOCAL_WORLD_ALIGNED (world axes at the
        site origin): linear velocity J_p qdot (m/s), angular velocity J_w qdot (rad/s)."""
        arr = self.check_q(q)
        return pin.computeFrameJacobian(
            self.pin_model, self.pin_data, arr, self.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    # ------------------------------------------------------------------ dynamics
    def gravity(self, q) -> np.ndarray:
        """g(q) (nq,) in N m: the torque that holds the arm still against gravity
        (= rnea(q, 0, 0) = MuJoCo qfrc_bias at zero velocity)."""
        arr = self.check_q(q)
        return pin.computeGeneralizedGravity(self.pin_model, self.pin_data, arr).copy()

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (nq, nq) in kg m^2, symmetric, rotor armature on the diagonal
        (= MuJoCo mj_fullM)."""
        arr = self.check_q(q)
        upper = pin.crba(self.pin_model, self.pin_data, arr)
        mass = np.triu(upper) + np.triu(upper, 1).T
        if not self._crba_has_armature:
            mass[np.diag_indices_from(mass)] += self.armature
        return mass

    def coriolis_matrix(self, q, qdot) -> np.ndarray:
        """C(q, qdot) (nq, nq) with C qdot the Coriolis and centrifugal torques and
        Mdot = C + C^T (so qdot^T (Mdot - 2C) qdot = 0); pin.computeCoriolisMatrix."""
        arr = self.check_q(q)
        vel = self.check_q(qdot, "qdot")
        return pin.computeCoriolisMatrix(self.pin_model, self.pin_data, arr, vel).copy()

    # ------------------------------------------------------------------ inverse kinematics
    def ik(
        self,
        p_target,
        R_target=None,
        q0=None,
        *,
        tol: float = 1e-8,
        max_iter: int = 300,
        damping: float = 1e-3,
        restarts: int = 8,
        seed: int = 0,
    ) -> np.ndarray:
        """Joint angles within limits that put the tool at p_target (and R_target).

        Damped least squares: with e = [p* - p; log(R* R^T)] (the orientation rows only
        when R_target is given), dq = J^T (J J^T + damping^2 I)^-1 e, q <- clip(q + dq)
        to the joint limits. Starts from q0 (default q_home), then from ``restarts``
        seeded random configurations. Converged when |e| <= tol (m, rad).

        Raises InvalidInputError when the target is malformed, or when no start
        converges (the message gives the smallest residual: the target is out of reach
        or unreachable within the joint limits).
        """
        p_star = np.asarray(p_target, dtype=np.float64) if is_numeric(p_target) else None
        if p_star is None or p_star.shape != (3,) or not np.isfinite(p_star).all():
            raise InvalidInputError(f"p_target: expected a finite position of shape (3,) in m, got {p_target!r}")
        R_star = None
        if R_target is not None:
            R_star = np.asarray(R_target, dtype=np.float64) if is_numeric(R_target) else None
            if (
                R_star is None
                or R_star.shape != (3, 3)
                or not np.isfinite(R_star).all()
                or np.abs(R_star.T @ R_star - np.eye(3)).max() > 1e-6
                or np.linalg.det(R_star) < 0.0
            ):
                raise InvalidInputError(
                    f"R_target: expected a rotation matrix (3, 3) (orthonormal, det +1), got {R_target!r}"
                )
        tol = positive_float(tol, "tol")
        max_iter = positive_int(max_iter, "max_iter")
        damping = positive_float(damping, "damping", allow_zero=True)
        if isinstance(restarts, bool) or not isinstance(restarts, (int, np.integer)) or restarts < 0:
            raise InvalidInputError(f"restarts: expected an integer >= 0, got {restarts!r}")
        starts = [self.q_home if q0 is None else self.check_q(q0, "q0")]
        rng = np.random.default_rng(seed)
        starts += [rng.uniform(self.lower, self.upper) for _ in range(restarts)]
        rows = slice(0, 6) if R_star is not None else slice(0, 3)
        best = (np.inf, None)
        for start in starts:
            q = np.clip(start, self.lower, self.upper)
            for _ in range(max_iter):
                p, R = self.forward_kinematics(q)
                err = p_star - p
                if R_star is not None:
                    err = np.concatenate([err, pin.log3(R_star @ R.T)])
                norm = float(np.linalg.norm(err))
                if norm <= tol:
                    return q
                J = self.jacobian(q)[rows]
                dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), err)
                q = np.clip(q + dq, self.lower, self.upper)
            if norm < best[0]:
                best = (norm, q)
        raise InvalidInputError(
            f"p_target/R_target: inverse kinematics of {self.name} did not converge from "
            f"{len(starts)} starts (best residual {best[0]:.3g} > tol {tol:g}); the target "
            f"p = {p_star.tolist()} is out of reach or not reachable within the joint limits"
        )


def load_robot(name: str) -> RobotModel:
    """Load one of our robot models by name ("yumi_right", "yumi_left").

    Returns a new :class:`RobotModel` (its own Pinocchio data) on every call.
    Raises InvalidInputError for an unknown name, listing the known ones.
    """
    spec = _spec(name)
    path = mjcf_path(name)
    mj_model = mujoco.MjModel.from_xml_path(str(path))
    pin_model = pin.buildModelFromMJCF(str(path))
    if pin_model.nq != NQ or mj_model.nq != NQ:
        raise ESImpedanceError(f"{path}: expected {NQ} joints, MuJoCo has {mj_model.nq}, Pinocchio {pin_model.nq}")

    s = spec.side
    joint_names = tuple(f"yumi_joint_{j}_{s}" for j in _CHAIN)
    if tuple(pin_model.names[1:]) != joint_names:
        raise ESImpedanceError(f"{path}: Pinocchio joint order {tuple(pin_model.names[1:])} != {joint_names}")
    if tuple(mj_model.joint(i).name for i in range(mj_model.njnt)) != joint_names:
        raise ESImpedanceError(f"{path}: MuJoCo joint order differs from {joint_names}")

    # Joint-indexed data read from the MuJoCo compile of the file (the reference).
    dof = [mj_model.joint(j).dofadr[0] for j in joint_names]
    lower = mj_model.jnt_range[:, 0].copy()
    upper = mj_model.jnt_range[:, 1].copy()
    damping = mj_model.dof_damping[dof].copy()
    armature = mj_model.dof_armature[dof].copy()
    torque = np.zeros((NQ, 2))
    for a in range(mj_model.nu):
        torque[mj_model.actuator_trnid[a, 0]] = mj_model.actuator_ctrlrange[a]
    vel = mj_model.numeric("max_joint_velocity").data.copy()

    # Pinocchio reads range, damping and armature itself (pin 4.1.0); set whatever a
    # parser version may have missed so the two models carry the same numbers.
    pin_model.lowerPositionLimit = lower.copy()
    pin_model.upperPositionLimit = upper.copy()
    pin_model.armature = armature.copy()
    pin_model.damping = damping.copy()
    pin_model.velocityLimit = vel.copy()
    # Pinocchio holds one symmetric bound per joint; the exact (asymmetric for j7)
    # actuator range is RobotModel.torque_lower / torque_upper.
    pin_model.effortLimit = np.abs(torque).max(axis=1)

    tool = f"yumi_tool_{s}"
    if not pin_model.existFrame(tool):
        raise ESImpedanceError(f"{path}: Pinocchio has no frame {tool!r} (MJCF site)")
    robot = RobotModel(
        name=name,
        mjcf_path=path,
        pin_model=pin_model,
        pin_data=pin_model.createData(),
        mj_model=mj_model,
        joint_names=joint_names,
        tool_frame=tool,
        tool_frame_id=int(pin_model.getFrameId(tool)),
        tool_site_id=int(mj_model.site(tool).id),
        lower=lower,
        upper=upper,
        velocity_limit=vel,
        torque_lower=torque[:, 0].copy(),
        torque_upper=torque[:, 1].copy(),
        damping=damping,
        armature=armature,
        q_home=np.array(spec.q_home, dtype=np.float64),
    )
    for arr in (robot.lower, robot.upper, robot.velocity_limit, robot.torque_lower,
                robot.torque_upper, robot.damping, robot.armature, robot.q_home):
        arr.flags.writeable = False
    _check_against_mujoco(robot)
    return robot


def _check_against_mujoco(robot: RobotModel) -> None:
    """Detect whether crba adds the armature, then compare the tool pose and the mass
    matrix with MuJoCo at two configurations; raise if the parsers disagree."""
    pm, pd = robot.pin_model, robot.pin_data
    q = 0.5 * (robot.lower + robot.upper) + 0.3 * (robot.upper - robot.lower) * np.sin(np.arange(NQ) + 1.0)
    with_arm = pin.crba(pm, pd, q).copy()
    saved = pm.armature.copy()
    pm.armature = np.zeros(NQ)
    without = pin.crba(pm, pd, q).copy()
    pm.armature = saved
    robot._crba_has_armature = bool(np.allclose(np.diag(with_arm - without), saved, atol=1e-12))

    data = mujoco.MjData(robot.mj_model)
    full = np.zeros((NQ, NQ))
    for qq in (robot.q_home, q):
        data.qpos[:] = qq
        mujoco.mj_forward(robot.mj_model, data)
        mujoco.mj_fullM(robot.mj_model, data, full)
        p, R = robot.forward_kinematics(qq)
        err = max(
            np.abs(p - data.site_xpos[robot.tool_site_id]).max(),
            np.abs(R - data.site_xmat[robot.tool_site_id].reshape(3, 3)).max(),
            np.abs(robot.mass_matrix(qq) - full).max(),
        )
        if not err <= 1e-9:
            raise ESImpedanceError(
                f"{robot.mjcf_path}: Pinocchio and MuJoCo disagree by {err:.3g} at q = {qq.tolist()} "
                "(a parser quirk such as a posed jointless root body?)"
            )
