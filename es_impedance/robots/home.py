"""The default home posture of an arm loaded without ``home=``, and the singularity test.

A posture q is *singular* here when the tool Jacobian J(q) (6, n; LOCAL_WORLD_ALIGNED,
linear rows m/rad, angular rows rad/rad) loses rank relative to what the arm can have:
with r the arm's generic rank (the largest numerical rank of J over
:data:`PROBE_COUNT` postures spread over the joint box, at most min(6, n)), q is singular
when sigma_r(J(q)) < :data:`SINGULAR_RATIO` sigma_1(J(q)) (the r-th singular value below
1 % of the largest: condition number of the rank-r part above 100).

The default home (no ``home`` in the spec), deterministically:

1. the mid-range of the joint limits, (lower + upper) / 2, when it is not singular
   (every arm joint has finite limits: the loader refuses joints without them);
2. otherwise the best-conditioned (largest sigma_r, ties to the earliest) of
   :data:`CANDIDATE_COUNT` postures of a Halton sequence in the central box
   mid +- min(half range / 2, pi / 2) of each joint, preferring postures with the tool
   above the base plane (z > 0 in the robot's root frame: not into the table it stands
   on), rounded to 1e-3 rad (or m);
3. none of them non-singular: :class:`~es_impedance.exceptions.RobotModelError` asking
   for ``home=``.

Why choose a posture rather than refuse: a singular mid-range is the rule, not the
exception (a UR arm's symmetric limits put it at all zeros, stretched out; a 7-DOF arm's
at straight up), and a user without a posture at hand would be left to solve inverse
kinematics by hand before anything runs. The posture is the same for the same file on
every machine (a Halton sequence, no random generator), is reported in
``RobotModel.home_source`` and on the ``es_impedance`` logger, and ``home=`` overrides it.
A home given explicitly is used as given; :func:`singular_directions` names what it
cannot move in (the loader warns once).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..exceptions import RobotModelError

__all__ = ["SINGULAR_RATIO", "CANDIDATE_COUNT", "PROBE_COUNT", "halton", "jacobian_at", "generic_rank",
           "conditioning", "default_home"]

#: sigma_r / sigma_1 below this: the posture is singular
SINGULAR_RATIO = 1e-2
#: Halton postures searched when the mid-range is singular
CANDIDATE_COUNT = 256
#: Halton postures over the full joint box that fix the arm's generic rank
PROBE_COUNT = 32
_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89, 97)


def halton(count: int, dim: int, skip: int = 1) -> np.ndarray:
    """(count, dim) points of the Halton sequence in [0, 1)^dim (radical inverses in the
    first ``dim`` primes of the indices skip .. skip + count - 1)."""
    if dim > len(_PRIMES):
        raise ValueError(f"dim: at most {len(_PRIMES)} dimensions, got {dim}")
    out = np.empty((count, dim))
    for d in range(dim):
        base = _PRIMES[d]
        for k in range(count):
            i, f, x = k + skip, 1.0, 0.0
            while i > 0:
                f /= base
                x += f * (i % base)
                i //= base
            out[k, d] = x
    return out


def jacobian_at(pm: pin.Model, data: pin.Data, frame_id: int, q) -> np.ndarray:
    """(6, n) LOCAL_WORLD_ALIGNED Jacobian of frame ``frame_id`` at q."""
    J = pin.computeFrameJacobian(pm, data, np.asarray(q, dtype=np.float64), frame_id, pin.LOCAL_WORLD_ALIGNED)
    return np.asarray(J).reshape(6, pm.nv)


def generic_rank(pm: pin.Model, data: pin.Data, frame_id: int, lower, upper) -> int:
    """The largest numerical rank of J over :data:`PROBE_COUNT` Halton postures in the joint
    box (singular values above 1e-8 sigma_1)."""
    lower, upper = np.asarray(lower), np.asarray(upper)
    best = 0
    for u in halton(PROBE_COUNT, len(lower)):
        s = np.linalg.svd(jacobian_at(pm, data, frame_id, lower + u * (upper - lower)), compute_uv=False)
        best = max(best, int(np.sum(s > 1e-8 * max(float(s[0]), 1e-300))))
    return max(best, 1)


def conditioning(J: np.ndarray, rank: int) -> tuple[float, float]:
    """(sigma_r, sigma_r / sigma_1) of J for the arm's generic rank r."""
    s = np.linalg.svd(J, compute_uv=False)
    if rank > len(s) or not s[0] > 0.0:
        return 0.0, 0.0
    return float(s[rank - 1]), float(s[rank - 1] / s[0])


def default_home(pm: pin.Model, frame_id: int, lower, upper, base: pin.SE3, where: str) -> tuple[np.ndarray, str]:
    """(q_home, how it was chosen) as the module docstring says; RobotModelError when no
    searched posture is non-singular."""
    data = pm.createData()
    lower, upper = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    rank = generic_rank(pm, data, frame_id, lower, upper)
    mid = 0.5 * (lower + upper)
    sigma, ratio = conditioning(jacobian_at(pm, data, frame_id, mid), rank)
    if ratio >= SINGULAR_RATIO:
        return mid, f"mid-range of the joint limits (sigma_{rank}(J) = {sigma:.3g})"
    width = np.minimum(0.25 * (upper - lower), math.pi / 2)
    best_up, best_any = None, None
    for u in halton(CANDIDATE_COUNT, len(lower)):
        q = np.clip(np.round(mid + (2.0 * u - 1.0) * width, 3), lower, upper)
        s, r = conditioning(jacobian_at(pm, data, frame_id, q), rank)
        if r < SINGULAR_RATIO:
            continue
        pin.framesForwardKinematics(pm, data, q)
        above = float((base.inverse() * data.oMf[frame_id]).translation[2]) > 0.0
        if best_any is None or s > best_any[0]:
            best_any = (s, q)
        if above and (best_up is None or s > best_up[0]):
            best_up = (s, q)
    pick = best_up or best_any
    if pick is None:
        raise RobotModelError(
            f"{where}: home: no home given, the mid-range of the joint limits is singular "
            f"(sigma_{rank}(J) / sigma_1(J) = {ratio:.2g} < {SINGULAR_RATIO:g}) and none of {CANDIDATE_COUNT} "
            f"postures in the central range is better; pass home=[...] ({len(lower)} joint values, rad or m) "
            "with the tool away from a singularity")
    where_tool = "tool above the base plane" if best_up is not None else "no posture had the tool above the base plane"
    return pick[1], (f"the best-conditioned of {CANDIDATE_COUNT} Halton postures in the central joint range "
                     f"(mid-range singular: sigma_{rank}/sigma_1 = {ratio:.2g}; chosen sigma_{rank}(J) = "
                     f"{pick[0]:.3g}, {where_tool})")
