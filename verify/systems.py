"""Random fully actuated Lagrangian systems and passive environments for the passivity
check.

A system has configuration x (the policy's coordinates), velocity v = dx/dt and

    M(x) a + C(x, v) v = u + f_env(x, v)                      (gravity compensated)

with u the policy's action. Its stored energy is

    H(x, v) = V_d(x) + 1/2 v^T M(x) v + E_env(x)

and for a policy of the energy-shaping form (u = -grad V_d - D(v) v)

    dH/dt = -v^T D(v) v - P_env(x, v)                            (exactly)

where P_env >= 0 is the power dissipated by the environment's dampers. Units follow
the policy's: x in m, v in m/s, M in kg, forces in N, energies in J, powers in W.

Inertia (:class:`RandomInertia`)::

    M(x) = A(x) A(x)^T + m0 I,     A(x) = A0 + sum_k tanh(x_k / ell_k) A_k

symmetric positive definite (lambda_min >= m0 > 0) and bounded for every x. Its exact
Coriolis matrix comes from the Christoffel symbols of the first kind,

    C_ij = sum_k Gamma_ijk v_k,  Gamma_ijk = 1/2 (dM_ij/dx_k + dM_ik/dx_j - dM_jk/dx_i)

for which dM/dt - 2 C is skew-symmetric (checked by :meth:`RandomInertia.skew_defect`).

Environment (:class:`PassiveEnvironment`): zero-rest-length springs
E = 1/2 (x - p)^T K (x - p) anchored at points p with SPD stiffness K; a viscous damper
f = -B v (B PSD); one-sided penalty walls {n.x >= c} with penetration
s = max(c - n.x, 0), energy k s^3 / 3, force k s^2 n and a Hunt-Crossley damper
-b s (n.v) n (continuous force, dissipating b s (n.v)^2 >= 0).

Everything is vectorised over a leading batch axis B: x, v of shape (B, n).

Why one module of this length: the random systems and their ledger integration
(:meth:`LagrangianSystem.simulate_ledger`) share the dynamics terms, which must be the
same in both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "RandomInertia",
    "PassiveEnvironment",
    "LagrangianSystem",
    "random_inertia",
    "random_environment",
    "random_system",
    "LedgerRun",
]


def _batch(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x[None] if x.ndim == 1 else x


@dataclass(frozen=True)
class RandomInertia:
    """M(x) = A(x) A(x)^T + m0 I with A(x) = A0 + sum_k tanh(x_k / ell_k) A_k.

    Attributes:
        A0: (n, n). Ak: (n, n, n), Ak[k] multiplies tanh(x_k / ell_k).
        ell: (n,) > 0, length scales of the configuration dependence (m).
        m0: > 0, eigenvalue floor of M (kg).
    """

    A0: np.ndarray
    Ak: np.ndarray
    ell: np.ndarray
    m0: float

    @property
    def dim(self) -> int:
        return self.A0.shape[0]

    def _A(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.tanh(x / self.ell)
        A = self.A0 + np.einsum("bk,kij->bij", t, self.Ak)
        dA = np.einsum("bk,kij->bijk", (1.0 - t * t) / self.ell, self.Ak)
        return A, dA

    def mass(self, x) -> np.ndarray:
        """M(x): (B, n) -> (B, n, n), kg."""
        A, _ = self._A(_batch(x))
        return A @ np.swapaxes(A, -1, -2) + self.m0 * np.eye(self.dim)

    def mass_and_derivative(self, x) -> tuple[np.ndarray, np.ndarray]:
        """M(x) (B, n, n) and dM[b, i, j, k] = dM_ij / dx_k (B, n, n, n)."""
        A, dA = self._A(_batch(x))
        M = A @ np.swapaxes(A, -1, -2) + self.m0 * np.eye(self.dim)
        # dM/dx_k = dA_k A^T + A dA_k^T
        t1 = np.einsum("bilk,bjl->bijk", dA, A)
        return M, t1 + np.swapaxes(t1, 1, 2)

    @staticmethod
    def coriolis_from(dM: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(x, v) (B, n, n) from dM (B, n, n, n) and v (B, n) (Christoffel symbols)."""
        a = np.einsum("bijk,bk->bij", dM, v)
        b = np.einsum("bikj,bk->bij", dM, v)
        c = np.einsum("bjki,bk->bij", dM, v)
        return 0.5 * (a + b - c)

    @staticmethod
    def mass_dot_from(dM: np.ndarray, v: np.ndarray) -> np.ndarray:
        """dM/dt = sum_k dM/dx_k v_k, (B, n, n)."""
        return np.einsum("bijk,bk->bij", dM, v)

    def skew_defect(self, x, v) -> float:
        """max |sym(dM/dt - 2C)| / max(|dM/dt|, tiny): zero (to rounding) for exact
        Christoffel Coriolis terms."""
        x, v = _batch(x), _batch(v)
        _, dM = self.mass_and_derivative(x)
        N = self.mass_dot_from(dM, v) - 2.0 * self.coriolis_from(dM, v)
        sym = 0.5 * (N + np.swapaxes(N, -1, -2))
        scale = max(float(np.abs(self.mass_dot_from(dM, v)).max()), 1e-300)
        return float(np.abs(sym).max()) / scale

    def to_dict(self) -> dict:
        return {
            "A0": self.A0.tolist(),
            "Ak": self.Ak.tolist(),
            "ell": self.ell.tolist(),
            "m0": float(self.m0),
        }


@dataclass(frozen=True)
class PassiveEnvironment:
    """Passive contacts: springs, a viscous damper, one-sided penalty walls.

    Attributes:
        spring_anchors: (S, n) anchor points p_s (m).
        spring_stiffness: (S, n, n) SPD stiffness K_s (N/m).
        damper: (n, n) PSD viscous damping B (N s/m).
        wall_normals: (W, n) unit normals n_w (the free side is n.x >= c).
        wall_offsets: (W,) c_w (m).
        wall_stiffness: (W,) k_w > 0 (N/m^2: force k s^2).
        wall_damping: (W,) b_w >= 0 (N s/m^2: force b s (n.v)).
    """

    spring_anchors: np.ndarray
    spring_stiffness: np.ndarray
    damper: np.ndarray
    wall_normals: np.ndarray
    wall_offsets: np.ndarray
    wall_stiffness: np.ndarray
    wall_damping: np.ndarray

    @property
    def dim(self) -> int:
        return self.damper.shape[0]

    def _penetration(self, x: np.ndarray) -> np.ndarray:
        return np.maximum(self.wall_offsets - x @ self.wall_normals.T, 0.0)  # (B, W)

    def energy(self, x) -> np.ndarray:
        """E_env(x) >= 0, (B,), J."""
        x = _batch(x)
        d = x[:, None, :] - self.spring_anchors[None]  # (B, S, n)
        springs = 0.5 * np.einsum("bsi,sij,bsj->b", d, self.spring_stiffness, d)
        s = self._penetration(x)
        return springs + np.sum(self.wall_stiffness * s**3, axis=-1) / 3.0

    def force(self, x, v) -> np.ndarray:
        """f_env(x, v), (B, n), N."""
        x, v = _batch(x), _batch(v)
        d = x[:, None, :] - self.spring_anchors[None]
        f = -np.einsum("sij,bsj->bi", self.spring_stiffness, d) - v @ self.damper.T
        s = self._penetration(x)
        vn = v @ self.wall_normals.T  # (B, W)
        mag = self.wall_stiffness * s * s - self.wall_damping * s * vn
        return f + mag @ self.wall_normals

    def dissipation(self, x, v) -> np.ndarray:
        """Power dissipated by the dampers, P_env = v^T B v + sum_w b_w s_w (n_w.v)^2 >= 0, W."""
        x, v = _batch(x), _batch(v)
        s = self._penetration(x)
        vn = v @ self.wall_normals.T
        return np.einsum("bi,ij,bj->b", v, self.damper, v) + np.sum(self.wall_damping * s * vn * vn, axis=-1)

    def stiffness_bound(self, energy: float) -> float:
        """An upper bound of the environment's stiffness (N/m) while its wall energy is at
        most ``energy`` J (penetration s <= (3 E / k)^(1/3), wall stiffness 2 k s)."""
        k = float(np.linalg.eigvalsh(self.spring_stiffness).max(axis=-1).sum()) if len(self.spring_stiffness) else 0.0
        if len(self.wall_stiffness):
            s = np.cbrt(3.0 * max(energy, 0.0) / self.wall_stiffness)
            k += float(np.sum(2.0 * self.wall_stiffness * s))
        return k

    def to_dict(self) -> dict:
        return {
            "spring_anchors": self.spring_anchors.tolist(),
            "spring_stiffness": self.spring_stiffness.tolist(),
            "damper": self.damper.tolist(),
            "wall_normals": self.wall_normals.tolist(),
            "wall_offsets": self.wall_offsets.tolist(),
            "wall_stiffness": self.wall_stiffness.tolist(),
            "wall_damping": self.wall_damping.tolist(),
        }


@dataclass
class LedgerRun:
    """Energy ledger of a batch of simulated trajectories (adaptive RK4).

    One record per accepted step; ``traj[k]`` says which trajectory record k belongs to.

    ``residual[k] = H(t) - H(0) + W(t)``: stored energy now minus stored energy at the
    start plus the energy dissipated so far (by D(v) and the environment's dampers), J.
    It is zero for an exact trajectory of a policy of energy-shaping form and > 0 when
    energy was injected.

    ``error_bound[k]``: accumulated integration error estimate of the residual, J. Along
    the exact flow from any state the ledger is conserved, so the residual of a computed
    trajectory is the sum of its per-step ledger errors. Every step is taken both as one
    RK4 step of h and as two of h/2 (the latter is kept); |dR_h - dR_h/2| estimates the
    error of dR_h/2 from above (by about 15x for smooth dynamics, 3x or more across a kink
    of the force). A step is accepted only when both this and the state difference
    weighted by momentum and mean force (|p| |dv| + |F| |dx|, J) are below ``local_tol``
    times the energy scale, so the actual error stays small even where one estimate is
    coincidentally small.
    ``scale[k]``: the sum of the magnitudes of the ledger's terms, J.

    ``policy_dissipation[k]``: W_D(t) = int v^T D(v) v dt, the part of W dissipated by the
    policy's damping (J, same quadrature), and ``policy_dissipation_error[k]`` its
    accumulated step-doubling error estimate (J). The passivity inequality along the
    trajectory is ``residual - policy_dissipation <= 0``: the stored energy plus what the
    environment dissipated never exceeds its initial value (it fails when D has negative
    directions, which the identity ``residual = 0`` alone cannot see).
    """

    h0: float
    duration: float
    traj: np.ndarray
    times: np.ndarray
    residual: np.ndarray
    error_bound: np.ndarray
    scale: np.ndarray
    accepted: np.ndarray
    rejected: int
    reached: np.ndarray
    x_final: np.ndarray
    v_final: np.ndarray
    finite: bool
    error: str | None = None
    policy_dissipation: np.ndarray | None = None
    policy_dissipation_error: np.ndarray | None = None


@dataclass(frozen=True)
class LagrangianSystem:
    """Fully actuated, gravity-compensated Lagrangian system in a passive environment."""

    inertia: RandomInertia
    environment: PassiveEnvironment
    description: dict = field(default_factory=dict, compare=False)

    @property
    def dim(self) -> int:
        return self.inertia.dim

    def dynamics_terms(self, x, v, u) -> dict:
        """Everything the pointwise power balance needs, for batches x, v, u (B, n).

        Returns a dict of arrays: M, dM, C, Mdot, f (environment force) and a (the
        acceleration solving M a + C v = u + f).
        """
        M, dM = self.inertia.mass_and_derivative(x)
        C = self.inertia.coriolis_from(dM, v)
        Mdot = self.inertia.mass_dot_from(dM, v)
        f = self.environment.force(x, v)
        rhs = u + f - np.einsum("bij,bj->bi", C, v)
        a = np.linalg.solve(M, rhs[..., None])[..., 0]
        return {"M": M, "dM": dM, "C": C, "Mdot": Mdot, "f": f, "a": a}

    def simulate_ledger(
        self,
        policy,
        x0: np.ndarray,
        v0: np.ndarray,
        h: float,
        duration: float,
        local_tol: float = 1e-9,
        max_iterations: int = 2000,
        min_step_factor: float = 1e-6,
    ) -> LedgerRun:
        """Simulate M a + C v = policy.action(x, v) + f_env from (x0, v0) (B, n) for
        ``duration`` seconds with adaptive step-doubling RK4 (initial step ``h``, per
        trajectory), integrating the dissipated energy W' = v^T D(v) v + P_env with the
        same stages (see :class:`LedgerRun`).

        ``policy`` needs ``action``, ``damping`` and ``potential``. A step whose result is
        not finite (or on which the policy raises) is retried with a quarter of the step;
        below ``min_step_factor * h`` the run ends with ``finite=False``.
        """
        x = np.array(x0, dtype=np.float64)
        v = np.array(v0, dtype=np.float64)
        B = x.shape[0]
        env = self.environment
        inertia = self.inertia
        h_min, h_max = h * min_step_factor, 4.0 * h

        def rhs(x, v):
            u = np.asarray(policy.action(x, v), dtype=np.float64)
            M, dM = inertia.mass_and_derivative(x)
            C = inertia.coriolis_from(dM, v)
            f = env.force(x, v)
            a = np.linalg.solve(M, (u + f - np.einsum("bij,bj->bi", C, v))[..., None])[..., 0]
            D = np.asarray(policy.damping(v), dtype=np.float64)
            w_pol = np.einsum("bi,bij,bj->b", v, D, v)
            return v, a, np.stack([w_pol + env.dissipation(x, v), w_pol])

        def rk4(x, v, dt):
            """One RK4 step; the third output stacks (W, W_D) increments, shape (2, B)."""
            d = dt[:, None]
            k1x, k1v, k1w = rhs(x, v)
            k2x, k2v, k2w = rhs(x + 0.5 * d * k1x, v + 0.5 * d * k1v)
            k3x, k3v, k3w = rhs(x + 0.5 * d * k2x, v + 0.5 * d * k2v)
            k4x, k4v, k4w = rhs(x + d * k3x, v + d * k3v)
            return (
                x + d / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x),
                v + d / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v),
                dt / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w),
            )

        def stored(x, v):
            Vd = np.asarray(policy.potential(x), dtype=np.float64)
            M = inertia.mass(x)
            ke = 0.5 * np.einsum("bi,bij,bj->b", v, M, v)
            Ee = env.energy(x)
            return Vd + ke + Ee, np.abs(Vd) + ke + Ee, M

        H0, S0, _ = stored(x, v)
        H = H0.copy()
        W = np.zeros(B)
        WD = np.zeros(B)
        err = np.zeros(B)
        err_D = np.zeros(B)
        t = np.zeros(B)
        hs = np.full(B, float(h))
        accepted = np.zeros(B, dtype=np.int64)
        rejected = 0
        rec: list[tuple[np.ndarray, ...]] = [(np.arange(B), t.copy(), np.zeros(B), np.zeros(B), S0.copy(),
                                              np.zeros(B), np.zeros(B))]
        finite, error = True, None
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(max_iterations):
                idx = np.flatnonzero(t < duration * (1.0 - 1e-12))
                if idx.size == 0:
                    break
                dt = np.minimum(hs[idx], duration - t[idx])
                try:
                    xa, va, wa2 = rk4(x[idx], v[idx], dt)
                    xm, vm, w12 = rk4(x[idx], v[idx], 0.5 * dt)
                    xb, vb, w22 = rk4(xm, vm, 0.5 * dt)
                    wa, w1, w2 = wa2[0], w12[0], w22[0]
                    wDa, wDb = wa2[1], w12[1] + w22[1]
                    ok_rows = np.isfinite(np.concatenate([xa, va, xb, vb], axis=-1)).all(axis=-1)
                    ok_rows &= np.isfinite(wa) & np.isfinite(w1) & np.isfinite(w2)
                    if not ok_rows.all():
                        raise FloatingPointError("the state became non-finite")
                    Ha, _, _ = stored(xa, va)
                    Hb, Sb, Mb = stored(xb, vb)
                except (FloatingPointError, ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
                    rejected += idx.size
                    hs[idx] *= 0.25
                    if np.any(hs[idx] < h_min):
                        finite, error = False, f"t = {float(t[idx].min()):.4g} s: {type(exc).__name__}: {exc}"
                        break
                    continue
                wb = w1 + w2
                # Error estimate, J: the ledger difference, and the state difference
                # weighted by momentum and mean force (what it would do to the energy),
                # so a coincidentally small ledger difference cannot pass a bad step.
                e_ledger = np.abs((Ha - H[idx] + wa) - (Hb - H[idx] + wb))
                p_b = np.linalg.norm(np.einsum("bij,bj->bi", Mb, vb), axis=-1)
                f_mean = np.linalg.norm(np.einsum("bij,bj->bi", Mb, vb - v[idx]), axis=-1) / dt
                e_state = p_b * np.linalg.norm(va - vb, axis=-1) + f_mean * np.linalg.norm(xa - xb, axis=-1)
                e = np.maximum(e_ledger, e_state)
                scale_now = Sb + S0[idx]
                ok = (e <= local_tol * scale_now) | (dt <= h_min)
                acc, rej = idx[ok], idx[~ok]
                rejected += rej.size
                # standard controller: error ~ h^5 for smooth dynamics
                with np.errstate(divide="ignore"):
                    factor = 0.8 * (local_tol * scale_now / np.maximum(e, 1e-300)) ** 0.2
                factor = np.clip(factor, 0.2, 2.0)
                hs[idx] = np.minimum(np.where(ok, np.maximum(hs[idx], dt), dt) * factor, h_max)
                if acc.size:
                    k = ok
                    x[acc], v[acc] = xb[k], vb[k]
                    H[acc] = Hb[k]
                    W[acc] += wb[k]
                    WD[acc] += wDb[k]
                    err[acc] += e_ledger[k]
                    err_D[acc] += np.abs(wDa - wDb)[k]
                    t[acc] += dt[k]
                    accepted[acc] += 1
                    R = H[acc] - H0[acc] + W[acc]
                    rec.append((acc, t[acc].copy(), R, err[acc].copy(), Sb[k] + S0[acc] + np.abs(W[acc]),
                                WD[acc].copy(), err_D[acc].copy()))
        cols = [np.concatenate([r[i] for r in rec]) for i in range(7)]
        return LedgerRun(
            h0=float(h), duration=float(duration), traj=cols[0], times=cols[1], residual=cols[2],
            error_bound=cols[3], scale=cols[4], accepted=accepted, rejected=int(rejected),
            reached=t >= duration * (1.0 - 1e-12), x_final=x, v_final=v, finite=finite, error=error,
            policy_dissipation=cols[5], policy_dissipation_error=cols[6],
        )


# ---------------------------------------------------------------------------- builders
def _spd(rng: np.random.Generator, n: int, scale: float, cond: float) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = scale * np.exp(rng.uniform(-np.log(cond), 0.0, n) * 0.5)
    return (Q * eig) @ Q.T


def random_inertia(
    rng: np.random.Generator,
    dim: int,
    mass_scale: float = 1.0,
    coupling: float = 0.5,
    length_scale: float = 1.0,
    floor: float = 0.05,
) -> RandomInertia:
    """Random SPD configuration-dependent inertia of magnitude ~ mass_scale (kg).

    coupling: relative size of the configuration-dependent part; length_scale (m): over
    which distance M(x) changes; floor: m0 / mass_scale.
    """
    r = np.sqrt(mass_scale)
    A0 = r * rng.standard_normal((dim, dim)) / np.sqrt(dim)
    Ak = coupling * r * rng.standard_normal((dim, dim, dim)) / np.sqrt(dim)
    ell = length_scale * np.exp(rng.uniform(np.log(0.3), np.log(3.0), dim))
    return RandomInertia(A0, Ak, ell, floor * mass_scale)


def random_environment(
    rng: np.random.Generator,
    dim: int,
    n_springs: int = 1,
    n_walls: int = 1,
    stiffness: float = 1.0,
    damping: float = 0.1,
    length_scale: float = 1.0,
) -> PassiveEnvironment:
    """Random passive contacts of magnitudes ~ stiffness (N/m) and damping (N s/m).

    Walls sit at distance ~ length_scale from the origin with random normals; anchors
    are within ~ length_scale of the origin.
    """
    anchors = length_scale * rng.standard_normal((n_springs, dim))
    K = np.stack([_spd(rng, dim, stiffness * 10 ** rng.uniform(-1, 1), 100.0) for _ in range(n_springs)]) if n_springs else np.zeros((0, dim, dim))
    Bm = _spd(rng, dim, damping, 100.0)
    normals = rng.standard_normal((n_walls, dim))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    offsets = -length_scale * rng.uniform(0.1, 1.5, n_walls)
    kw = stiffness / length_scale * 10 ** rng.uniform(0, 2, n_walls)
    bw = damping / length_scale * 10 ** rng.uniform(-1, 1, n_walls)
    return PassiveEnvironment(anchors, K, Bm, normals, offsets, kw, bw)


def random_system(
    rng: np.random.Generator,
    dim: int,
    mass_scale: float = 1.0,
    stiffness: float = 1.0,
    damping: float = 0.1,
    n_springs: int = 1,
    n_walls: int = 1,
    length_scale: float = 1.0,
) -> LagrangianSystem:
    inertia = random_inertia(rng, dim, mass_scale, length_scale=length_scale)
    env = random_environment(rng, dim, n_springs, n_walls, stiffness, damping, length_scale)
    desc = {
        "mass_scale": float(mass_scale),
        "stiffness": float(stiffness),
        "damping": float(damping),
        "springs": int(n_springs),
        "walls": int(n_walls),
        "length_scale": float(length_scale),
    }
    return LagrangianSystem(inertia, env, desc)
