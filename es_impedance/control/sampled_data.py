"""The sampled-data condition of the controller: its gains against the arm's inertia and
the control rate, and the default gains derived from them.

The controller computes its torque from (q, qdot) at the samples t_k = k dt (dt = 1 / rate)
and holds it for dt: its damping and stiffness act explicitly. For one mode with inertia
m, damping c and stiffness k, held over dt on a semi-implicit Euler plant (MuJoCo's
integrators for the applied torque), v+ = v - dt (k x + c v) / m, x+ = x + dt v+: with
b = c dt / m and a = k dt^2 / m the characteristic polynomial is z^2 - (2 - a - b) z + 1 - b,
stable iff

    0 < b < 2   and   a + 2 b < 4,    i.e.   b + a / 2 < 2                      (Jury)

(b > 1 already makes the velocity change sign at every sample, a ringing at the Nyquist
frequency). For the arm, in joint space at home, with M = M(q_home) including the rotor
armature, J = [J_p; J_w] the tool Jacobian and the policy's certified bounds (damping
eigenvalues <= d_max, Hessian of V_d <= k_max):

    C = d_max J_p^T J_p + J_w^T D_rot J_w + diag(D_q)              (N m s/rad)
    K = k_max J_p^T J_p + k_rot J_w^T J_w [+ K_posture + K_limits]  (N m/rad)
    b = dt lambda_max(M^-1 C),   a = dt^2 lambda_max(M^-1 K)

(generalised eigenvalues; lambda_max(M^-1 (A + B)) <= lambda_max(M^-1 A) + lambda_max(M^-1 B),
and D(v) <= d_max I gives J_p^T D J_p <= d_max J_p^T J_p, so C and K bound every damping
and stiffness the law applies). The controller refuses unless

    b + a / 2 <= SAMPLED_DATA_BOUND = 1                                          (margin 2)

(:func:`sampled_data_margin`, :func:`check_sampled_data`). The bound is evaluated at home,
where the defaults are derived; a joint's effective inertia m_eff,j = 1 / (M^-1)_jj is the
inertia a torque on joint j alone moves (the others free), so a damping c on joint j alone
has b = c dt / m_eff,j exactly.

Default gains (:func:`default_joint_damping`, :func:`default_rot_damping_at_rate`): the
nominal defaults (:data:`~es_impedance.control.spec.DEFAULTS` joint_damping, and
sqrt(lambda_max(Lambda_rot) k_rot) for D_rot), each reduced only where it would take more
than DEFAULT_SHARE = 1/4 of the bound, leaving half of it to the policy's translational
damping and to the stiffnesses. The built-in robots (YuMi, Panda: rotor armature 0.04 to
0.6 kg m^2) are far inside the shares at 250 Hz and 1 kHz, so their defaults are the
nominal ones. A URDF without armature (a UR5e's last wrist: m_eff about 3e-4 kg m^2) gets
reduced defaults; a policy too stiff or too damped for it is refused at construction.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..exceptions import InvalidInputError, SampledDataWarning
from ..robots.inertia import effective_inertia, user_stacklevel

__all__ = ["SAMPLED_DATA_BOUND", "DEFAULT_SHARE", "SampledDataMargin", "default_joint_damping",
           "default_rot_damping_at_rate", "policy_gain_bounds", "sampled_data_margin", "check_sampled_data"]

#: b + a / 2 <= this (the discrete loop is stable below 2; see the module docstring)
SAMPLED_DATA_BOUND = 1.0
#: the part of the bound each default gain (D_rot, D_q) may take
DEFAULT_SHARE = 0.25


def _rate(rate) -> float:
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)) or not (
            math.isfinite(float(rate)) and float(rate) > 0):
        raise InvalidInputError(f"rate: expected the control rate in Hz, a finite number > 0, got {rate!r}")
    return float(rate)


def default_joint_damping(robot, rate: float, nominal: float) -> np.ndarray:
    """D_q,j = min(nominal, DEFAULT_SHARE m_eff,j rate / nq) (N m s/rad), (nq,): then
    dt lambda_max(M^-1 diag(D_q)) <= dt sum_j D_q,j / m_eff,j <= DEFAULT_SHARE."""
    rate = _rate(rate)
    m_eff = effective_inertia(robot.mass_matrix(robot.q_home))
    return np.minimum(float(nominal), DEFAULT_SHARE * m_eff * rate / robot.nq)


def default_rot_damping_at_rate(robot, rot_stiffness: float, rate: float) -> float:
    """min(sqrt(lambda_max(Lambda_rot) k_rot), DEFAULT_SHARE rate / lambda_max(M^-1 J_w^T J_w))
    (N m s/rad): the authors' D_rot (critical for the heaviest rotational direction at
    home), reduced where dt lambda_max(M^-1 J_w^T D_rot J_w) would exceed DEFAULT_SHARE."""
    from .law import default_rot_damping

    rate = _rate(rate)
    nominal = default_rot_damping(robot, rot_stiffness)
    q = robot.q_home
    Jw = robot.jacobian(q)[3:]
    lam = float(scipy.linalg.eigh(Jw.T @ Jw, robot.mass_matrix(q), eigvals_only=True).max())
    return min(nominal, DEFAULT_SHARE * rate / lam) if lam > 0 else nominal


def policy_gain_bounds(policy) -> tuple[float, float, str]:
    """(d_max (N s/m), k_max (N/m), source) of a translational policy: the certified bounds
    (:func:`es_impedance.policy.bounds.certified_bounds`) of a library ESPolicy
    ("certified"); for any other policy the largest eigenvalues of ``damping(v)`` and of
    finite differences of ``potential_grad`` at seeded states ("sampled": an estimate, not
    a bound). A policy whose bounds cannot be computed gives (nan, nan, reason)."""
    from ..policy.bounds import certified_bounds
    from ..policy.es_policy import ESPolicy

    try:
        if type(policy) is ESPolicy:
            b = certified_bounds(policy)
            return float(b.damping_max), float(b.stiffness_max), "certified"
        rng = np.random.default_rng(0)
        scales = np.repeat([1e-3, 1e-2, 1e-1, 1.0], 8)[:, None]
        with np.errstate(all="ignore"):
            v = rng.normal(size=(32, 3)) * scales * 10.0
            d_max = float(np.linalg.eigvalsh(np.asarray(policy.damping(v), dtype=np.float64)).max())
            x = rng.normal(size=(8, 3)) * scales[::4]
            h = 1e-5
            k_max = 0.0
            for i in range(3):
                e = np.zeros(3)
                e[i] = h
                col = (np.asarray(policy.potential_grad(x + e)) - np.asarray(policy.potential_grad(x - e))) / (2 * h)
                k_max = max(k_max, float(np.abs(col).sum(axis=-1).max()))
        if not (math.isfinite(d_max) and math.isfinite(k_max)):
            return math.nan, math.nan, "unavailable (the policy's damping or gradient is not finite)"
        return max(d_max, 0.0), k_max, "sampled"
    except Exception as exc:  # a black-box policy: its own errors surface when it acts
        return math.nan, math.nan, f"unavailable ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})"


@dataclass(frozen=True)
class SampledDataMargin:
    """The sampled-data condition b + a / 2 <= bound at home (see the module docstring).

    rate (Hz); damping_index b, stiffness_index a, value b + a / 2, bound; joint: the
    joint (name) carrying most of the kinetic energy of the worst damping mode, its
    effective inertia m_eff (kg m^2 or kg) and the damping c_jj it sees (N m s/rad);
    policy_damping_max (N s/m), policy_stiffness_max (N/m) and their source
    ("certified", "sampled" or why unavailable); rot_damping, joint_damping: the largest
    D_rot eigenvalue and D_q entry used.
    """

    rate: float
    damping_index: float
    stiffness_index: float
    bound: float
    joint: str
    joint_index: int
    joint_inertia: float
    joint_damping_seen: float
    policy_damping_max: float
    policy_stiffness_max: float
    policy_source: str
    rot_damping: float
    joint_damping: float

    @property
    def value(self) -> float:
        return self.damping_index + 0.5 * self.stiffness_index

    @property
    def ok(self) -> bool:
        return self.value <= self.bound

    def max_stiffness_scale(self) -> float:
        """The largest factor k on the stiffness index with b + k a / 2 <= bound (inf when
        a = 0; below 1, or negative, when the condition already fails)."""
        if self.stiffness_index <= 0.0:
            return math.inf
        return 2.0 * (self.bound - self.damping_index) / self.stiffness_index

    def required_rate(self) -> float:
        """The lowest rate (Hz) at which b + a / 2 <= bound with the same gains."""
        b, a, r = self.damping_index, self.stiffness_index, self.rate
        # b r / r' + a r^2 / (2 r'^2) <= bound: with y = r / r', a/2 y^2 + b y - bound <= 0
        y = (-b + math.sqrt(b * b + 2.0 * a * self.bound)) / a if a > 0 else self.bound / b
        return r / y

    def describe(self) -> str:
        """One paragraph naming the joint, its inertia, the damping, the rate and the fixes."""
        dt = 1.0 / self.rate
        c, m = self.joint_damping_seen, self.joint_inertia
        need_arm = max(c * dt / (self.bound / 2) - m, 0.0) if c > 0 else 0.0
        policy = (f"policy damping <= {self.policy_damping_max:.4g} N s/m and stiffness <= "
                  f"{self.policy_stiffness_max:.4g} N/m ({self.policy_source})")
        return (f"sampled-data condition violated at {self.rate:g} Hz: dt lambda_max(M^-1 C) + dt^2/2 "
                f"lambda_max(M^-1 K) = {self.damping_index:.3g} + {0.5 * self.stiffness_index:.3g} = "
                f"{self.value:.3g} > {self.bound:g} (the explicit loop diverges at 2). Worst on joint "
                f"{self.joint!r}: effective inertia {m:.3g} kg m^2 sees damping {c:.3g} N m s/rad, "
                f"c dt / m = {c * dt / m:.3g} ({policy}; D_rot {self.rot_damping:.3g} N m s/rad, D_q "
                f"<= {self.joint_damping:.3g} N m s/rad). Fix: give the arm its rotor inertia "
                f"(load_robot(..., armature=...): about {need_arm:.3g} kg m^2 more on {self.joint!r}; "
                f"vendors' URDFs carry none), or lower the gains (policy d_min / stiffness, rot_damping, "
                f"joint_damping), or run faster (rate >= {self.required_rate():.0f} Hz)")


def sampled_data_margin(robot, policy, *, rot_stiffness: float, rot_damping, joint_damping, rate: float,
                        extra_stiffness=None, bounds=None) -> SampledDataMargin:
    """The :class:`SampledDataMargin` of the controller's gains on ``robot`` at ``rate``
    (Hz): rot_damping (3, 3), joint_damping (nq,), extra_stiffness (nq, nq) joint-space
    stiffness of the optional terms (N m/rad) or None; bounds: (d_max, k_max, source) of
    the policy (default :func:`policy_gain_bounds`). A policy whose bounds are unavailable
    enters with zero translational gains (the source says so)."""
    rate = _rate(rate)
    dt = 1.0 / rate
    d_max, k_max, source = policy_gain_bounds(policy) if bounds is None else bounds
    dp, kp = (0.0, 0.0) if not (math.isfinite(d_max) and math.isfinite(k_max)) else (d_max, k_max)
    q = robot.q_home
    M = robot.mass_matrix(q)
    J = robot.jacobian(q)
    Jp, Jw = J[:3], J[3:]
    D_rot = np.broadcast_to(np.asarray(rot_damping, dtype=np.float64), (3, 3))
    D_q = np.broadcast_to(np.asarray(joint_damping, dtype=np.float64), (robot.nq,))
    C = dp * Jp.T @ Jp + Jw.T @ D_rot @ Jw + np.diag(D_q)
    K = kp * Jp.T @ Jp + float(rot_stiffness) * Jw.T @ Jw
    if extra_stiffness is not None:
        K = K + extra_stiffness
    C, K = 0.5 * (C + C.T), 0.5 * (K + K.T)
    lam_c, vec_c = scipy.linalg.eigh(C, M)
    lam_k = scipy.linalg.eigh(K, M, eigvals_only=True)
    v = vec_c[:, -1]
    j = int(np.argmax(v * (M @ v)))  # the joint with the largest share of the mode's kinetic energy
    m_eff = effective_inertia(M)
    return SampledDataMargin(
        rate=rate, damping_index=float(max(lam_c[-1], 0.0) * dt), stiffness_index=float(max(lam_k[-1], 0.0) * dt * dt),
        bound=SAMPLED_DATA_BOUND, joint=str(robot.joint_names[j]), joint_index=j, joint_inertia=float(m_eff[j]),
        joint_damping_seen=float(C[j, j]), policy_damping_max=float(d_max), policy_stiffness_max=float(k_max),
        policy_source=source, rot_damping=float(np.linalg.eigvalsh(0.5 * (D_rot + D_rot.T)).max()),
        joint_damping=float(D_q.max()))


def check_sampled_data(margin: SampledDataMargin, strict: bool = True) -> SampledDataMargin:
    """``margin`` when it holds; otherwise InvalidInputError (``strict``) or a
    :class:`SampledDataWarning` (strict=False) with :meth:`SampledDataMargin.describe`."""
    if margin.ok:
        return margin
    if strict:
        raise InvalidInputError(f"controller: {margin.describe()}; strict=False builds it anyway (with a warning)")
    warnings.warn(margin.describe(), SampledDataWarning, stacklevel=user_stacklevel())
    return margin
