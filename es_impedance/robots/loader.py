"""Load an arm from a built-in name, a :class:`RobotSpec` or a URDF / MJCF path.

``load_robot(robot, **overrides)`` reads the model file twice, with MuJoCo
(``mujoco.MjSpec.from_file``: MJCF natively, URDF compiled by MuJoCo) and with Pinocchio
(``buildModelFromMJCF`` / ``buildModelFromUrdf``), reduces both to the arm's joints,
adds the tool frame, and returns a :class:`RobotModel`. The steps, each refusing with a
:class:`~es_impedance.exceptions.RobotModelError` (a ValueError) that names what is wrong:

1. the file parses in both (the parser's own message is kept);
2. no floating base (a free joint: MJCF ``<freejoint>``, URDF ``type="floating"``);
3. the tool frame exists (MJCF site or body, URDF link), its offset pose is applied;
4. the arm joints (``spec.joints``, default: every joint on the path from the root to
   the tool) exist, move the tool, come in chain order and are 1-DOF revolute or
   prismatic joints with position limits; every other joint is locked at 0;
5. every arm joint moves some mass (a URDF link without ``<inertial>`` weighs nothing);
6. torque and speed limits come from the spec, else the file (MJCF torque motors'
   ``ctrlrange``, a joint's ``actuatorfrcrange`` or an actuator's ``forcerange``, and
   ``<numeric name="max_joint_velocity">``; URDF ``<limit effort velocity>``), else the
   load fails naming the keyword to pass;
7. Pinocchio and MuJoCo agree on the tool pose, the tool Jacobian, gravity and the mass
   matrix at q_home and 3 seeded configurations (:func:`check_agreement`); the first
   disagreement is named. This is what catches parser quirks such as Pinocchio 4.1.0
   dropping the pose of a first jointless MJCF body (wrap the robot in an identity-pose
   root body);
8. a joint whose effective inertia at home is too light for damping sampled at 1 kHz
   (:mod:`.inertia`: no rotor armature in the file) gets one
   :class:`~es_impedance.exceptions.SampledDataWarning` naming ``armature=``.

The MuJoCo model gets one direct torque motor per arm joint (gear 1, ctrlrange the torque
limits; a file's own motors are kept when they are exactly that) and, for a URDF, the
project's physics defaults (1 ms step, implicitfast; fixed links kept as bodies; inertia
only from ``<inertial>``, as Pinocchio reads it; geoms contype 1, conaffinity 0: the arm
does not collide with itself but with the default geoms of a scene).

Why one module of this length: it is the loading steps above, in order, one function
each (the actuator and limit rules are in :mod:`.actuators`, the MuJoCo/Pinocchio
agreement in :mod:`.agreement`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from ..exceptions import InvalidInputError, RobotModelError
from .actuators import per_joint, set_motors, torque_limits, velocity_limits
from .agreement import check_agreement, crba_adds_armature
from .home import SINGULAR_RATIO, conditioning, default_home, generic_rank
from .inertia import user_stacklevel, warn_light_joints
from .model import RobotModel
from .spec import BUILTIN_SPECS, PACKAGE_PREFIX, RobotSpec, builtin_spec, robot_names

_log = logging.getLogger(__name__)
_FILE_SUFFIXES = (".urdf", ".xml", ".mjcf")
_ONE_DOF = {
    "JointModelRX": "revolute", "JointModelRY": "revolute", "JointModelRZ": "revolute",
    "JointModelRevoluteUnaligned": "revolute",
    "JointModelPX": "prismatic", "JointModelPY": "prismatic", "JointModelPZ": "prismatic",
    "JointModelPrismaticUnaligned": "prismatic",
}
_CONTINUOUS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")


def mjcf_path(name: str) -> Path:
    """Path of the shipped model file of the built-in robot ``name``."""
    return builtin_spec(name).path()


def resolve_spec(robot, **overrides) -> RobotSpec:
    """The :class:`RobotSpec` that ``load_robot(robot, **overrides)`` loads."""
    if isinstance(robot, RobotSpec):
        spec = robot
    elif isinstance(robot, str) and robot in BUILTIN_SPECS:
        spec = BUILTIN_SPECS[robot]
    elif isinstance(robot, (str, os.PathLike)) and Path(robot).suffix.lower() == ".json":
        path = Path(robot).expanduser()
        if not path.is_file():
            raise InvalidInputError(f"robot: no such RobotSpec file {str(robot)!r}")
        spec = RobotSpec.from_json(path.read_text())
        if not spec.file.startswith(PACKAGE_PREFIX) and not Path(spec.file).expanduser().is_absolute():
            # a relative model file is relative to the spec file, not to the working directory
            spec = dataclasses.replace(spec, file=str((path.parent / spec.file).resolve()))
    elif isinstance(robot, (str, os.PathLike)) and Path(robot).suffix.lower() in _FILE_SUFFIXES:
        path = Path(robot).expanduser()
        if not path.is_file():
            raise InvalidInputError(f"robot: no such model file {str(robot)!r}")
        spec = RobotSpec(name=path.stem, file=str(path.resolve()))
    else:
        spec = builtin_spec(robot)  # raises, listing the known names
    if overrides:
        known = {f.name for f in dataclasses.fields(RobotSpec)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise InvalidInputError(f"load_robot: unknown keyword(s) {unknown}; RobotSpec fields: {sorted(known)}")
        spec = dataclasses.replace(spec, **overrides)
    return spec


def load_robot(robot, **overrides) -> RobotModel:
    """Load an arm: ``robot`` is a built-in name (``robot_names()``: "yumi_right",
    "yumi_left", "panda", "panda_hand"), a :class:`RobotSpec`, the path of a URDF /
    MJCF file, or of a ``.json`` file holding a RobotSpec (``spec.to_json()``); ``overrides`` replace fields of the spec (``tool_frame="tool0"``,
    ``joints=[...]``, ``home=[...]``, ``torque_limit=...``; see :class:`RobotSpec`).

    Returns a new :class:`RobotModel` (its own Pinocchio data) on every call. Raises
    InvalidInputError for an unknown name or a bad field, RobotModelError when the file
    cannot serve as a fixed-base arm or the two parsers disagree (see the module doc).
    """
    return _build(resolve_spec(robot, **overrides))


# ---------------------------------------------------------------------------- building
def _build(spec: RobotSpec) -> RobotModel:
    path = spec.path()
    if not path.is_file():
        raise RobotModelError(f"file: no such model file {str(path)!r} (robot {spec.name!r})")
    fmt = spec.file_format()
    where = f"{path} (robot {spec.name!r})"
    try:
        full = pin.buildModelFromUrdf(str(path)) if fmt == "urdf" else pin.buildModelFromMJCF(str(path))
    except Exception as exc:  # the parsers raise bare RuntimeError / ValueError
        raise RobotModelError(f"{where}: Pinocchio cannot read this {fmt.upper()} file: {exc}") from None
    try:
        mjs = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise RobotModelError(f"{where}: MuJoCo cannot read this {fmt.upper()} file: {exc}") from None
    if fmt == "urdf":
        mjs.compiler.fusestatic = False  # keep fixed links (flange, tool0) as bodies
        mjs.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        mjs.option.timestep = 0.001
        mjs.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        for geom in mjs.geoms:  # as our models: no self-collision, contact with scene geoms
            geom.contype, geom.conaffinity = 1, 0

    _refuse_floating_base(full, mjs, where)
    tool_frame, parent_joint = _find_tool(spec, full, mjs, fmt, where)
    arm, locked = _select_joints(spec, full, mjs, parent_joint, where)

    # ---- Pinocchio: lock the other joints at 0, place the base, add the tool frame.
    reference = pin.neutral(full)
    pm = pin.buildReducedModel(full, [full.getJointId(n) for n in locked], reference) if locked else full.copy()
    base = _se3(spec.base_pos, spec.base_quat)
    posed = spec.base_pos != (0.0, 0.0, 0.0) or spec.base_quat != (1.0, 0.0, 0.0, 0.0)
    if posed:
        for j in range(1, pm.njoints):
            if pm.parents[j] == 0:
                pm.jointPlacements[j] = base * pm.jointPlacements[j]
        for f in pm.frames:
            if f.parentJoint == 0 and f.name != "universe":
                f.placement = base * f.placement
    fid = _pin_frame_id(pm, tool_frame)
    tool_name = tool_frame
    offset = _se3(spec.tool_pos, spec.tool_quat)
    if spec.has_tool_offset:
        tool_name = f"{spec.name}_tool"
        if pm.existFrame(tool_name) or _mj_has(mjs, "site", tool_name):
            raise RobotModelError(f"{where}: the tool frame {tool_name!r} the loader adds already exists in the file")
        parent = pm.frames[fid]
        fid = pm.addFrame(pin.Frame(tool_name, parent.parentJoint, fid, parent.placement * offset, pin.FrameType.OP_FRAME))
    _check_geometry(pm, where)
    _check_masses(pm, where)

    # ---- MuJoCo: the same reduction, base pose, tool site, torque motors.
    _remove_joints(mjs, locked)
    for key in list(mjs.keys):  # keyframes of the file's full joint vector
        mjs.delete(key)
    raw = _compile(mjs, where)
    if posed:
        for body in mjs.worldbody.bodies:
            bid = raw.body(body.name).id
            pose = base * _se3(raw.body_pos[bid], raw.body_quat[bid])
            body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
            body.pos, body.quat = pose.translation, pin.Quaternion(pose.rotation).coeffs()[[3, 0, 1, 2]]
    site_name = _add_tool_site(mjs, raw, tool_frame, tool_name, offset)
    torque = torque_limits(spec, full, raw, arm, fmt, where)
    set_motors(mjs, raw, arm, torque)
    if spec.armature is not None:
        for name, a in zip(arm, per_joint(spec.armature, len(arm), "armature")):
            mjs.joint(name).armature = float(a)
    mj_model = _compile(mjs, where)

    names_mj = tuple(mj_model.joint(i).name for i in range(mj_model.njnt))
    names_pin = tuple(pm.names[1:])
    if names_mj != arm or names_pin != arm:
        raise RobotModelError(f"{where}: joint order after reduction differs (MuJoCo {names_mj}, Pinocchio {names_pin}, arm {arm})")
    nq = len(arm)
    limited = mj_model.jnt_limited.astype(bool)
    lower, upper = mj_model.jnt_range[:, 0].copy(), mj_model.jnt_range[:, 1].copy()
    if fmt == "urdf":  # MuJoCo's URDF import sets limits only with autolimits; Pinocchio has them
        lower = np.where(limited, lower, pm.lowerPositionLimit)
        upper = np.where(limited, upper, pm.upperPositionLimit)
    reversed_ = [(n, lo, hi) for n, lo, hi in zip(arm, lower, upper)
                 if np.isfinite(lo) and np.isfinite(hi) and lo > hi]
    if reversed_:
        n, lo, hi = reversed_[0]
        raise RobotModelError(
            f"{where}: joint {n!r} has reversed position limits: lower {lo:g} > upper {hi:g} (rad or m); "
            "swap them in the file")
    bad = [n for n, lo, hi in zip(arm, lower, upper) if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi)]
    if bad:
        raise RobotModelError(
            f"{where}: joint(s) {bad} have no position limits; es_impedance needs them (home "
            "clipping, inverse kinematics, the certificate's joint domain): give each a range"
        )
    velocity = velocity_limits(spec, full, raw, arm, fmt, where)
    damping = mj_model.dof_damping.copy()
    armature = mj_model.dof_armature.copy()
    pm.lowerPositionLimit, pm.upperPositionLimit = lower.copy(), upper.copy()
    pm.armature, pm.damping, pm.velocityLimit = armature.copy(), damping.copy(), velocity.copy()
    pm.effortLimit = np.abs(torque).max(axis=1)  # one symmetric bound; exact range below
    pm.gravity.linear = mj_model.opt.gravity.copy()

    if spec.home is None:
        home, home_source = default_home(pm, int(fid), lower, upper, base, where)
        _log.info("%s: no home given; q_home = %s: %s", spec.name, np.round(home, 6).tolist(), home_source)
    else:
        home_source = "given (spec.home)"
        home = per_joint(spec.home, nq, "home", broadcast=False)
        outside = [(n, h, lo, hi) for n, h, lo, hi in zip(arm, home, lower, upper) if not lo <= h <= hi]
        if outside:
            raise InvalidInputError(f"home: expected joint values within the limits, got {outside[0][1]} for "
                                    f"{outside[0][0]} (limits [{outside[0][2]}, {outside[0][3]}])")
    robot = RobotModel(
        name=spec.name, mjcf_path=path, pin_model=pm, pin_data=pm.createData(), mj_model=mj_model,
        joint_names=arm, tool_frame=tool_name, tool_frame_id=int(fid), tool_site_id=int(mj_model.site(site_name).id),
        lower=lower, upper=upper, velocity_limit=velocity, torque_lower=torque[:, 0].copy(),
        torque_upper=torque[:, 1].copy(), damping=damping, armature=armature, q_home=home,
        spec=spec, compiled_spec=mjs, home_source=home_source,
    )
    for arr in (robot.lower, robot.upper, robot.velocity_limit, robot.torque_lower,
                robot.torque_upper, robot.damping, robot.armature, robot.q_home):
        arr.flags.writeable = False
    robot.crba_has_armature = crba_adds_armature(robot)
    M = robot.mass_matrix(robot.q_home)
    eig = float(np.linalg.eigvalsh(M).min())
    if not eig > 0.0:
        raise RobotModelError(f"{where}: the mass matrix at q_home is singular (smallest eigenvalue {eig:.3g}): "
                              "some joint moves no inertia about its axis (missing <inertial>?)")
    check_agreement(robot)
    if spec.home is not None:
        warn_singular_home(robot)
    warn_light_joints(robot)
    return robot


def warn_singular_home(robot: RobotModel) -> bool:
    """One UserWarning, on the caller's line, when the given home is singular
    (:mod:`.home`): it names the rank, sigma_r / sigma_1 and the tool twists no joint
    velocity produces there; returns whether it warned."""
    data = robot.pin_model.createData()
    rank = generic_rank(robot.pin_model, data, robot.tool_frame_id, robot.lower, robot.upper)
    _, ratio = conditioning(robot.jacobian(robot.q_home), rank)
    if ratio >= SINGULAR_RATIO:
        return False
    U, s, _ = np.linalg.svd(robot.jacobian(robot.q_home))
    weak = U[:, int(np.sum(s >= SINGULAR_RATIO * s[0])):rank].T
    words = "; ".join(robot.describe_twist(d) for d in weak)
    warnings.warn(
        f"{robot.name}: home {np.round(robot.q_home, 4).tolist()} is singular: the tool Jacobian there has "
        f"sigma_{rank} / sigma_1 = {ratio:.2g} (< {SINGULAR_RATIO:g}; this arm reaches rank {rank}), so the tool "
        f"(almost) cannot move in: {words}. A controller at this home cannot act along those directions; "
        "pass a home away from the singularity (or leave home out: the loader then picks a non-singular one)",
        UserWarning, stacklevel=user_stacklevel())
    return True


def _se3(pos, quat_wxyz) -> pin.SE3:
    w, x, y, z = (float(c) for c in quat_wxyz)
    return pin.SE3(pin.Quaternion(w, x, y, z).matrix(), np.asarray(pos, dtype=np.float64).copy())


def _mj_has(mjs, kind: str, name: str) -> bool:
    try:
        return getattr(mjs, kind)(name) is not None
    except Exception:
        return False


def _compile(mjs, where: str) -> mujoco.MjModel:
    try:
        return mjs.compile()
    except Exception as exc:
        msg = " ".join(str(exc).split())
        if "mass and inertia" in msg:
            raise RobotModelError(f"{where}: no inertias: MuJoCo refuses a moving body without mass and inertia "
                                  f"(give every link an <inertial>): {msg}") from None
        hint = ""
        if "Error opening file" in msg:
            hint = (" (MuJoCo resolves mesh files relative to the model file and does not resolve ROS "
                    "package:// URIs: make the paths relative or absolute)")
        raise RobotModelError(f"{where}: MuJoCo cannot compile the model: {msg}{hint}") from None


def _refuse_floating_base(full: pin.Model, mjs, where: str) -> None:
    free = [j.name for j in mjs.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    free += [full.names[j] for j in range(1, full.njoints)
             if full.joints[j].shortname() == "JointModelFreeFlyer" and full.names[j] not in free]
    if free:
        raise RobotModelError(
            f"{where}: floating base: joint {free[0]!r} is a free (6-DOF floating) joint; es_impedance "
            "controls fixed-base arms: remove the free joint (MJCF <freejoint>, URDF type=\"floating\") "
            "so the base is welded to the world"
        )


def _frames_listing(full: pin.Model) -> str:
    names = [f.name for f in full.frames if f.name != "universe"]
    return ", ".join(repr(n) for n in names[:30]) + (" ..." if len(names) > 30 else "")


def _pin_frame_id(pm: pin.Model, name: str) -> int:
    for ftype in (pin.FrameType.OP_FRAME, pin.FrameType.BODY):
        if pm.existFrame(name, ftype):
            return int(pm.getFrameId(name, ftype))
    return int(pm.getFrameId(name))


def _find_tool(spec: RobotSpec, full: pin.Model, mjs, fmt: str, where: str) -> tuple[str, int]:
    """The tool frame's name and its parent joint id in ``full``."""
    name = spec.tool_frame
    if name is None:
        name = default_tool_frame(spec, full, mjs, fmt, where)
    in_mj = _mj_has(mjs, "site", name) or _mj_has(mjs, "body", name)
    if not full.existFrame(name) or not in_mj:
        raise RobotModelError(
            f"{where}: tool_frame: no frame named {name!r} (MJCF site or body, URDF link) in the file; "
            f"frames there: {_frames_listing(full)}"
        )
    return name, int(full.frames[_pin_frame_id(full, name)].parentJoint)


def default_tool_frame(spec: RobotSpec, full: pin.Model, mjs, fmt: str, where: str) -> str:
    """The tool frame when ``spec.tool_frame`` is None: the unique leaf of the kinematic
    chain, i.e. the one body (URDF link) without children that some joint moves (with
    ``spec.joints``: below the last of them). Fixed-joint children count: a URDF's
    ``link6 -> flange -> tool0`` gives ``tool0``. For an MJCF file, a leaf body carrying
    exactly one site gives that site (the file's marked tool point, as the Panda's
    ``panda_flange``); no site or several: the body. Several leaves (fingers, two arms, a
    sensor link beside the flange): InvalidInputError listing them, asking for
    ``tool_frame=``."""
    top = mjs.worldbody
    if spec.joints is not None:
        last = spec.joints[-1]
        if not full.existJointName(last) or not _mj_has(mjs, "joint", last):
            raise RobotModelError(f"{where}: joints: no joint named {last!r}; joints there: {list(full.names[1:])}")
        top = mjs.joint(last).parent
    leaves = []

    def walk(body, moved: bool) -> None:
        moved = moved or any(j.type != mujoco.mjtJoint.mjJNT_FREE for j in body.joints)
        children = list(body.bodies)
        if not children and moved:
            leaves.append(body)
        for child in children:
            walk(child, moved)

    walk(top, top is not mjs.worldbody)
    if not leaves:
        raise RobotModelError(f"{where}: no joint moves any body: cannot pick a tool frame; pass tool_frame=")
    if len(leaves) > 1:
        raise InvalidInputError(
            f"tool_frame: expected one leaf of the kinematic chain to use as the tool, {where} has "
            f"{len(leaves)}: {', '.join(repr(b.name) for b in leaves)}; pass tool_frame=NAME (a link, body or site)")
    leaf = leaves[0]
    sites = list(leaf.sites)
    if fmt == "mjcf" and len(sites) == 1 and sites[0].name:
        return sites[0].name
    return leaf.name


def _select_joints(spec, full: pin.Model, mjs, tool_joint: int, where: str):
    """(arm joint names in chain order, names of every other joint to lock)."""
    path = []
    j = tool_joint
    while j > 0:
        path.append(full.names[j])
        j = full.parents[j]
    path.reverse()
    all_names = list(full.names[1:])
    if spec.joints is None:
        arm = tuple(path)
        if not arm:
            raise RobotModelError(f"{where}: the tool frame {spec.tool_frame!r} is not moved by any joint")
    else:
        arm = spec.joints
        for name in arm:
            if name not in all_names:
                raise RobotModelError(f"{where}: joints: no joint named {name!r}; joints there: {all_names}")
            if name not in path:
                raise RobotModelError(f"{where}: joints: joint {name!r} does not move the tool frame "
                                      f"(joints on the path from the root to the tool: {path})")
        order = sorted(arm, key=path.index)
        if list(arm) != order:
            raise RobotModelError(f"{where}: joints: expected chain order from the root to the tool {order}, got {list(arm)}")
    for name in arm:
        joint = full.joints[full.getJointId(name)]
        kind = joint.shortname()
        if kind in _CONTINUOUS:
            raise RobotModelError(
                f"{where}: joint {name!r} is a continuous (unbounded revolute) joint, which Pinocchio "
                "represents by (cos, sin) (nq = 2): give it position limits in the file "
                "(URDF type=\"revolute\" with <limit lower upper>)")
        if kind not in _ONE_DOF:
            raise RobotModelError(
                f"{where}: joint {name!r} is not a 1-DOF revolute or prismatic joint (Pinocchio "
                f"{kind}, nq = {joint.nq}, nv = {joint.nv}); es_impedance arms need one scalar per joint")
        mj = mjs.joint(name) if _mj_has(mjs, "joint", name) else None
        if mj is None or mj.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise RobotModelError(f"{where}: joint {name!r} is not a hinge or slide joint in MuJoCo")
    locked = [n for n in all_names if n not in arm]
    return tuple(arm), locked


MAX_MODEL_EXTENT = 1e3  # m: no joint or frame of an arm lies farther than this from its parent


def _check_geometry(pm: pin.Model, where: str) -> None:
    """Every joint and frame placement finite and within :data:`MAX_MODEL_EXTENT` of its
    parent (an origin of 1e300 m, or a base pose that far away, is refused by name instead
    of overflowing the kinematics into NaN)."""
    for j in range(1, pm.njoints):
        t = np.asarray(pm.jointPlacements[j].translation)
        if not (np.isfinite(t).all() and np.abs(t).max() <= MAX_MODEL_EXTENT):
            raise RobotModelError(f"{where}: joint {pm.names[j]!r} has its origin at {t.tolist()} m from its "
                                  f"parent; expected finite offsets of at most {MAX_MODEL_EXTENT:g} m")
    for f in pm.frames:
        t = np.asarray(f.placement.translation)
        if not (np.isfinite(t).all() and np.abs(t).max() <= MAX_MODEL_EXTENT):
            raise RobotModelError(f"{where}: frame {f.name!r} is placed at {t.tolist()} m from its parent; "
                                  f"expected finite offsets of at most {MAX_MODEL_EXTENT:g} m")


def _check_masses(pm: pin.Model, where: str) -> None:
    data = pm.createData()
    pin.computeSubtreeMasses(pm, data)
    for j in range(1, pm.njoints):
        if not data.mass[j] > 0.0:
            raise RobotModelError(
                f"{where}: no inertias: joint {pm.names[j]!r} moves no mass (the links after it carry no "
                "<inertial>, or zero mass); give every moving link its mass and inertia")


def _remove_joints(mjs, names) -> None:
    """Delete joints (welding their bodies at the joint's zero) and whatever refers to them."""
    names = set(names)
    if not names:
        return
    tendons = {t.name for t in mjs.tendons if any(w.target in names for w in t.path) or not t.name}
    for act in list(mjs.actuators):
        if act.target in names or act.target in tendons:
            mjs.delete(act)
    for eq in list(mjs.equalities):
        if eq.name1 in names or eq.name2 in names or eq.name1 in tendons or eq.name2 in tendons:
            mjs.delete(eq)
    for sensor in list(mjs.sensors):
        if sensor.objname in names or sensor.objname in tendons:
            mjs.delete(sensor)
    for tendon in list(mjs.tendons):
        if tendon.name in tendons:
            mjs.delete(tendon)
    for joint in list(mjs.joints):
        if joint.name in names:
            mjs.delete(joint)


def _add_tool_site(mjs, raw: mujoco.MjModel, tool_frame: str, tool_name: str, offset: pin.SE3) -> str:
    """A MuJoCo site at the tool (an existing site when it is the tool unchanged)."""
    if _mj_has(mjs, "site", tool_frame):
        sid = raw.site(tool_frame).id
        if tool_name == tool_frame:
            return tool_frame
        body = mjs.body(raw.body(int(raw.site_bodyid[sid])).name)
        pose = _se3(raw.site_pos[sid], raw.site_quat[sid]) * offset
    else:
        body = mjs.body(tool_frame)
        pose = offset
    quat = pin.Quaternion(pose.rotation).coeffs()  # x, y, z, w
    body.add_site(name=tool_name, pos=pose.translation.copy(), quat=[quat[3], quat[0], quat[1], quat[2]], group=3)
    return tool_name








__all__ = ["RobotModel", "RobotSpec", "check_agreement", "default_tool_frame", "load_robot", "mjcf_path",
           "resolve_spec", "robot_names", "warn_singular_home"]
