"""RobotModel: a fixed-base arm as MuJoCo and Pinocchio see the same model file.

    p, R = FK(q)                tool position (m) and orientation in the world frame
    J(q) = [J_p; J_w]           (6, n), LOCAL_WORLD_ALIGNED: pdot = J_p qdot, w = J_w qdot,
                                both in world axes at the tool origin (= mj_jacSite)
    g(q)                        generalised gravity (N m), M(q) qddot + C(q, qdot) qdot + g(q) = tau
    M(q)                        joint-space mass matrix (kg m^2) including rotor armature
    C(q, qdot)                  Coriolis matrix with Mdot = C + C^T, so Mdot - 2C is skew

Joint damping is not part of these terms: in MuJoCo it is a passive force
(qfrc_passive = -D_joint qdot), here exposed as ``RobotModel.damping``.
Build one with :func:`es_impedance.load_robot`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from .._validation import is_numeric, positive_float, positive_int, real_array
from ..exceptions import InvalidInputError
from .spec import RobotSpec


@dataclass(eq=False)
class RobotModel:
    """A fixed-base arm, as MuJoCo and Pinocchio see the same model file.

    Arrays are float64 in chain order (for YuMi: j1, j2, j7, j3, j4, j5, j6); angles in
    rad (m for a prismatic joint), velocities in rad/s, torques in N m. The methods share
    one ``pin_data``, so one RobotModel must not be used from several threads at once;
    each method returns fresh arrays. ``spec`` is the :class:`RobotSpec` it was loaded
    from; ``mj_spec()`` gives a fresh ``mujoco.MjSpec`` of exactly ``mj_model`` (the tool
    site, the torque motors, locked joints removed) for building scenes around the arm.
    ``mjcf_path`` is the model file (URDF or MJCF) the spec names.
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
    spec: RobotSpec | None = None
    #: the MjSpec that ``mj_model`` was compiled from (``mj_spec()`` hands out copies); None:
    #: re-read from ``mjcf_path``
    compiled_spec: mujoco.MjSpec | None = field(default=None, repr=False)
    #: whether this Pinocchio's crba already adds ``pin_model.armature`` to diag(M) (the loader
    #: measures it, :func:`es_impedance.robots.agreement.crba_adds_armature`); if not,
    #: :meth:`mass_matrix` adds it
    crba_has_armature: bool = field(default=True, repr=False)
    #: how q_home was chosen: "given (spec.home)", or the default's rule and numbers
    #: (:func:`es_impedance.robots.home.default_home`)
    home_source: str = field(default="given", repr=False)

    def __repr__(self) -> str:
        """One line: name, joint count, tool frame and model file (not the Pinocchio and
        MuJoCo models the dataclass would print)."""
        return (f"RobotModel(name={self.name!r}, nq={self.nq}, tool_frame={self.tool_frame!r}, "
                f"model={str(self.mjcf_path)!r})")

    @property
    def nq(self) -> int:
        return self.pin_model.nq

    @property
    def model_path(self) -> Path:
        """The model file (URDF or MJCF) this arm was loaded from."""
        return self.mjcf_path

    def mj_spec(self) -> mujoco.MjSpec:
        """A fresh, editable ``mujoco.MjSpec`` that compiles to ``mj_model`` (add a scene
        around the arm, then ``spec.compile()``)."""
        if self.compiled_spec is None:
            return mujoco.MjSpec.from_file(str(self.mjcf_path))
        return self.compiled_spec.copy()

    def make_mj_data(self, q=None) -> mujoco.MjData:
        """A fresh MjData at q (default q_home), zero velocity, kinematics computed."""
        data = mujoco.MjData(self.mj_model)
        data.qpos[:] = self.q_home if q is None else self.check_q(q)
        mujoco.mj_forward(self.mj_model, data)
        return data

    # ------------------------------------------------------------------ validation
    def check_q(self, q, name: str = "q") -> np.ndarray:
        """q as a float64 array of shape (nq,) with finite entries, or InvalidInputError.
        Real numbers only: complex (the imaginary part would be dropped), boolean and
        string arrays are refused (:func:`es_impedance._validation.real_array`)."""
        n = self.nq
        try:
            arr = real_array(q, name)
        except (TypeError, ValueError) as exc:  # InvalidInputError included: complex, bool, str
            got = (str(exc).split("got ", 1)[-1] if isinstance(exc, InvalidInputError) and "got " in str(exc)
                   else type(q).__name__)
            raise InvalidInputError(
                f"{name}: expected an array of {n} joint values (shape ({n},), real numbers) for {self.name}, "
                f"got {got}"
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
        J = pin.computeFrameJacobian(self.pin_model, self.pin_data, arr, self.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.array(J, dtype=np.float64).reshape(6, self.nq)  # Pinocchio gives (6,) for one joint

    def uncontrollable_directions(self, q=None, tol: float = 1e-8) -> np.ndarray:
        """(k, 6) orthonormal basis of the tool twists [v; w] (world axes; m/s, rad/s) that
        no joint velocity produces at q (default q_home): the left null space of J(q),
        k >= 6 - nq (more at a singular configuration). Empty (0, 6) when the tool's six
        Cartesian directions are all controllable."""
        J = self.jacobian(self.q_home if q is None else q)
        U, s, _ = np.linalg.svd(J)
        rank = int(np.sum(s > tol * max(1.0, float(s[0]))))
        return U[:, rank:].T.copy()

    @staticmethod
    def describe_twist(d) -> str:
        """Words for a unit twist direction [v; w]: "translation along (x, y, z)",
        "rotation about (x, y, z)" or the mixed "[v | w]"."""
        d = np.asarray(d, dtype=np.float64)
        v, w = d[:3], d[3:]
        fmt = lambda a: "(" + ", ".join(f"{x:+.2f}" for x in a) + ")"  # noqa: E731
        if np.linalg.norm(w) < 1e-6:
            return f"translation along {fmt(v / np.linalg.norm(v))}"
        if np.linalg.norm(v) < 1e-6:
            return f"rotation about {fmt(w / np.linalg.norm(w))}"
        return f"twist [v {fmt(v)} | w {fmt(w)}]"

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
        if not self.crba_has_armature:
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
