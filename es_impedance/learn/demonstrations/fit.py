"""Fitting policies to demonstrations: :func:`fit_many` fits P independent demonstration
sets in one batched optimisation, :func:`fit_demonstrations` one set (see the package
docstring for the model m xddot = u(x - x*, xdot) - b xdot).

Losses (dimensionless, per set):

* ``"regression"``: sum_i |u(x_i - x*, v_i) - (m a_i + b v_i)|^2 / sum_i |m a_i + b v_i|^2
  (u clipped to +-force_limit when set; the recorded force f_i in N instead of
  m a_i + b v_i when every demonstration of the set records it);
* ``"rollout"``: sum_{d,k} |x_hat_d(t_k) - x_d(t_k)|^2 / sum |x_d - x*|^2 plus
  ``velocity_weight`` times the same for velocities (the rollout of
  :func:`~es_impedance.learn.demonstrations.torch_rollout` from each demonstration's first
  state at its time stamps);
* ``"both"``: regression, then the rollout at a tenth of the step size.

Sums run over the real samples only (sets and demonstrations are padded to common sizes
with masks).

Initialisation per set (omega_0 = init_frequency / mean duration, rad/s): S = m omega_0^2
clamped to the eta bounds, the damping network's diagonal output bias sqrt(2 m omega_0),
the ICNN's output layer scaled by ``psi_init_scale``; "linear" fits only eta and the damping
output biases (every other weight 0); "nf" fixes K = m omega_0^2 I, D = 2 m omega_0 I.

Contracts: every "es"/"linear" result is an ESPolicy (PROVED by verify from its structure);
each member keeps its best parameters (:func:`~.optimise.optimise_rows`); bad input raises
InvalidInputError naming the argument.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ...exceptions import InvalidInputError
from ...policy import ESPolicy
from .checks import checked_array, count_at_least, positive_number
from .data import Demonstration
from .optimise import optimise_rows
from .torch_models import TorchESPopulation, TorchNFPopulation, torch_rollout

__all__ = ["FAMILIES", "METHODS", "FitConfig", "FitResult", "fit_many", "fit_demonstrations"]

FAMILIES = ("es", "linear", "nf")
METHODS = ("regression", "rollout", "both")


@dataclass(frozen=True)
class FitConfig:
    """How to fit (see the package docstring).

    family: "es" (default), "linear" (the floor) or "nf" (the NF baseline).
    icnn_hidden, damping_hidden, smoothing (m), eta_bounds: the ES policy's architecture
        (default: the paper's block task, ICNN (16, 16), damping (8, 8), d = 0.01,
        eta in [1e-3, 5]; es_impedance.learn.tasks' "block2d" policy).
    nf_flows, nf_hidden: the NF policy's architecture (2 RealNVP layers, 16 units).
    mass: m of the model m xddot = u - b xdot (kg).
    plant_damping: b, a viscous damping of the demonstrated system itself (N s/m; 0: none;
        the block task's slide joints: 1).
    force_limit: the actuators' limit |u_i| <= force_limit (N; None: none): the model clips
        the policy's force per axis (the block task: 5 N); the rollout then takes the
        policy's damping explicitly and only b implicitly.
    method: "regression", "rollout" (default) or "both" (regression, then rollout).
    regression_steps, rollout_steps: Adam steps of each phase.
    learning_rate: Adam's step size (cosine-decayed to a tenth over each phase; the rollout
        phase of "both" starts from a tenth of it).
    substeps: integrator steps per sample interval in the rollout phase.
    velocity_weight: weight of the relative velocity error in the rollout loss.
    psi_init_scale: the ICNN output layer's initial scale (relative to xavier).
    init_frequency: omega_0 times the mean demonstration duration (4: omega_0 = 4 / T).
    seed: the initialisation's seed.
    """

    family: str = "es"
    icnn_hidden: tuple = (16, 16)
    damping_hidden: tuple = (8, 8)
    smoothing: float = 0.01
    eta_bounds: tuple = (1e-3, 5.0)
    nf_flows: int = 2
    nf_hidden: int = 16
    mass: float = 1.0
    plant_damping: float = 0.0
    force_limit: float | None = None
    method: str = "rollout"
    regression_steps: int = 300
    rollout_steps: int = 600
    learning_rate: float = 2e-2
    substeps: int = 2
    velocity_weight: float = 0.1
    psi_init_scale: float = 0.1
    init_frequency: float = 4.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise InvalidInputError(f"family: expected one of {FAMILIES}, got {self.family!r}")
        if self.method not in METHODS:
            raise InvalidInputError(f"method: expected one of {METHODS}, got {self.method!r}")
        for name in ("icnn_hidden", "damping_hidden"):
            value = getattr(self, name)
            if (isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) == 0
                    or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in value)):
                raise InvalidInputError(f"{name}: expected a non-empty list of positive layer widths, got {value!r}")
            object.__setattr__(self, name, tuple(int(n) for n in value))
        try:
            lo, hi = (float(b) for b in self.eta_bounds)
        except (TypeError, ValueError):
            raise InvalidInputError(f"eta_bounds: expected a pair (lo, hi) N/m, got {self.eta_bounds!r}") from None
        if not (0 < lo < hi < math.inf):
            raise InvalidInputError(f"eta_bounds: expected 0 < lo < hi (N/m), got {self.eta_bounds!r}")
        object.__setattr__(self, "eta_bounds", (lo, hi))
        positive_number(self.smoothing, "smoothing", "m")
        positive_number(self.mass, "mass", "kg")
        positive_number(self.learning_rate, "learning_rate", "Adam step")
        positive_number(self.psi_init_scale, "psi_init_scale", "relative to xavier")
        positive_number(self.init_frequency, "init_frequency", "omega_0 times the mean duration")
        ok = isinstance(self.plant_damping, (int, float)) and not isinstance(self.plant_damping, bool)
        if not ok or not math.isfinite(self.plant_damping) or self.plant_damping < 0:
            raise InvalidInputError(f"plant_damping: expected a finite number >= 0 (N s/m), got {self.plant_damping!r}")
        object.__setattr__(self, "plant_damping", float(self.plant_damping))
        if self.force_limit is not None:
            object.__setattr__(self, "force_limit", positive_number(self.force_limit, "force_limit", "N"))
        ok = isinstance(self.velocity_weight, (int, float)) and not isinstance(self.velocity_weight, bool)
        if not ok or not math.isfinite(self.velocity_weight) or self.velocity_weight < 0:
            raise InvalidInputError(f"velocity_weight: expected a finite number >= 0, got {self.velocity_weight!r}")
        for name, minimum in (("regression_steps", 0), ("rollout_steps", 0), ("substeps", 1), ("nf_flows", 1),
                              ("nf_hidden", 1), ("seed", 0)):
            object.__setattr__(self, name, count_at_least(getattr(self, name), name, minimum))
        for name in ("smoothing", "mass", "learning_rate", "psi_init_scale", "init_frequency", "velocity_weight"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("icnn_hidden", "damping_hidden", "eta_bounds"):
            d[k] = list(d[k])
        return d


@dataclass(frozen=True)
class FitResult:
    """The outcome of a fit.

    policy: the fitted ESPolicy (families "es", "linear") or NFPolicy ("nf"); it acts on the
        error e = x - goal (m). goal: x* (dim,) m. config: the FitConfig.
    regression_loss, rollout_loss: the relative losses (module docstring) of the returned
        parameters (None for a phase that did not run).
    history: (phase, step, loss) every 10 steps and at the end of each phase.
    demos: the number of demonstrations fitted. wall_s: the fit's wall time (s; a batched
        fit reports the batch's).
    """

    policy: object
    config: FitConfig
    goal: np.ndarray
    regression_loss: float | None
    rollout_loss: float | None
    history: list = field(default_factory=list)
    demos: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {"family": self.config.family, "config": self.config.to_dict(), "goal": [float(g) for g in self.goal],
                "regression_loss": self.regression_loss, "rollout_loss": self.rollout_loss, "demos": self.demos,
                "wall_s": self.wall_s, "num_params": int(self.policy.num_params)}


def _check_sets(demo_sets, goals):
    if isinstance(demo_sets, Demonstration) or not isinstance(demo_sets, (list, tuple)) or not demo_sets:
        raise InvalidInputError("demo_sets: expected a non-empty list of lists of Demonstration")
    dim = None
    for i, demos in enumerate(demo_sets):
        if isinstance(demos, Demonstration) or not isinstance(demos, (list, tuple)) or not demos:
            raise InvalidInputError(f"demo_sets[{i}]: expected a non-empty list of Demonstration, got {type(demos).__name__}")
        for j, d in enumerate(demos):
            if not isinstance(d, Demonstration):
                raise InvalidInputError(f"demo_sets[{i}][{j}]: expected a Demonstration, got {type(d).__name__}")
            if dim is None:
                dim = d.dim
            elif d.dim != dim:
                raise InvalidInputError(f"demo_sets[{i}][{j}]: expected dimension {dim} (the first demonstration's), "
                                        f"got {d.dim}")
    if goals is None:
        goals = [np.mean([d.position[-1] for d in demos], axis=0) for demos in demo_sets]
    else:
        if len(goals) != len(demo_sets):
            raise InvalidInputError(f"goals: expected {len(demo_sets)} goals (one per set), got {len(goals)}")
        out = []
        for i, g in enumerate(goals):
            g = checked_array(g, f"goals[{i}]")
            if g.shape != (dim,):
                raise InvalidInputError(f"goals[{i}]: expected shape ({dim},) m, got {g.shape}")
            out.append(g)
        goals = out
    return dim, [np.asarray(g, dtype=np.float64) for g in goals]


def _template(config: FitConfig, dim: int, seed: int):
    if config.family == "nf":
        from ..baselines.nf import NFPolicy

        if dim < 2:
            raise InvalidInputError(f"family: the NF policy needs dim >= 2, got demonstrations of dimension {dim}")
        return NFPolicy(dim, config.nf_flows, config.nf_hidden, stiffness=1.0, damping=1.0, seed=seed)
    return ESPolicy(dim, config.icnn_hidden, config.damping_hidden, icnn_bias=False, seed=seed,
                    smoothing=config.smoothing, eta_bounds=config.eta_bounds)


def _initial_rows(config: FitConfig, dim: int, omegas: list[float]):
    """(model, theta0 (P, n), trainable mask (1, n)) for the P sets' omega_0."""
    m = config.mass
    P = len(omegas)
    if config.family == "nf":
        from ..baselines.nf import NFPolicy

        members = [NFPolicy(dim, config.nf_flows, config.nf_hidden, stiffness=m * w * w, damping=2.0 * m * w,
                            seed=config.seed) for w in omegas]
        thetas = np.stack([p.get_params() for p in members])
        return _NFGroup(members), thetas, np.ones((1, members[0].num_params))
    tmpl = _template(config, dim, config.seed)
    model = TorchESPopulation(tmpl)
    theta = np.tile(tmpl.get_params(), (P, 1))
    lo, hi = config.eta_bounds
    last = model.n_damp - 1
    for p, w in enumerate(omegas):
        theta[p, model.block("eta")] = float(np.clip(m * w * w, lo, hi))
        theta[p, model.block(f"damping.diag.b{last}")] = math.sqrt(2.0 * m * w)
    for k in (f"potential.Wx{model.n_pot - 1}", f"potential.Wz{model.n_pot - 1}"):
        theta[:, model.block(k)] *= config.psi_init_scale
    mask = np.ones((1, tmpl.num_params))
    if config.family == "linear":
        keep = np.zeros(tmpl.num_params, dtype=bool)
        keep[model.block("eta")] = True
        for net in model.nets:
            keep[model.block(f"damping.{net}.b{last}")] = True
        theta[:, ~keep] = 0.0
        mask = keep[None].astype(np.float64)
    return model, theta, mask


class _NFGroup:
    """NF models whose fixed K = k_p I and D = c_p I differ per member p."""

    def __init__(self, policies) -> None:
        self.members = [TorchNFPopulation(p) for p in policies]
        first = self.members[0]
        self.dim, self.num_params, self.flow = first.dim, first.num_params, first.flow

    def prepare(self, theta):
        import torch

        w = self.members[0].prepare(theta)
        w["k"] = torch.tensor([m.k for m in self.members], dtype=theta.dtype)[:, None, None]
        w["c"] = torch.tensor([m.c for m in self.members], dtype=theta.dtype)[:, None, None, None]
        return w

    def forces(self, w, x, v):
        return self.members[0].forces(w, x, v)  # k and c per member from w

    def action(self, w, x, v):
        f, D = self.forces(w, x, v)
        return f - (D @ v[..., None])[..., 0]

    def to_policy(self, p: int, theta_row):
        return self.members[p].to_policy(theta_row)


def _pad_sets(demo_sets, goals):
    """Tensors of the sets, padded: trajectories (P, B, n, dim) with per-interval steps
    (P, B, n - 1) (0 on padding) and a sample mask; regression samples (P, N, dim)."""
    P = len(demo_sets)
    dim = demo_sets[0][0].dim
    B = max(len(s) for s in demo_sets)
    n = max(len(d) for s in demo_sets for d in s)
    X = np.zeros((P, B, n, dim))
    V = np.zeros((P, B, n, dim))
    dts = np.zeros((P, B, n - 1))
    mask = np.zeros((P, B, n))
    N = max(sum(len(d) for d in s) for s in demo_sets)
    RX, RV, RA = (np.zeros((P, N, dim)) for _ in range(3))
    RF = np.zeros((P, N, dim))
    rmask = np.zeros((P, N))
    has_force = np.zeros(P, dtype=bool)
    for p, (demos, goal) in enumerate(zip(demo_sets, goals)):
        forces = [d.force is not None for d in demos]
        if any(forces) and not all(forces):
            raise InvalidInputError(f"demo_sets[{p}]: either every demonstration of a set records the force or none does")
        has_force[p] = all(forces)
        r = 0
        for b, d in enumerate(demos):
            k = len(d)
            e = d.position - goal
            X[p, b, :k], V[p, b, :k] = e, d.velocity
            X[p, b, k:] = e[-1]
            dts[p, b, :k - 1] = np.diff(d.t)
            mask[p, b, :k] = 1.0
            RX[p, r:r + k], RV[p, r:r + k], RA[p, r:r + k] = e, d.velocity, d.acceleration
            if has_force[p]:
                RF[p, r:r + k] = d.force
            rmask[p, r:r + k] = 1.0
            r += k
    return X, V, dts, mask, RX, RV, RA, RF, rmask, has_force


def fit_many(demo_sets, config: FitConfig | None = None, goals=None) -> list[FitResult]:
    """Fit P independent demonstration sets (each a list of :class:`Demonstration` of the same
    dimension) in one batched optimisation; returns one :class:`FitResult` per set.

    goals: one goal (dim,) m per set; default each set's mean final position. Every set gets
    its own policy, initialisation (its omega_0) and losses; the per-parameter Adam makes
    the result that of fitting each set alone (up to floating-point rounding of the batched
    products).
    """
    import torch

    config = FitConfig() if config is None else config
    if not isinstance(config, FitConfig):
        raise InvalidInputError(f"config: expected a FitConfig, got {type(config).__name__}")
    dim, goals = _check_sets(demo_sets, goals)
    t0 = time.perf_counter()
    omegas = [config.init_frequency / float(np.mean([d.duration for d in demos])) for demos in demo_sets]
    model, theta0, mask = _initial_rows(config, dim, omegas)
    X, V, dts, smask, RX, RV, RA, RF, rmask, has_force = _pad_sets(demo_sets, goals)
    T = {k: torch.as_tensor(a, dtype=torch.float64) for k, a in
         dict(X=X, V=V, dts=dts, smask=smask, RX=RX, RV=RV, RA=RA, RF=RF, rmask=rmask).items()}
    force_rows = torch.as_tensor(has_force)
    m = config.mass

    def _rel(err2, mask, scale2):
        return (err2 * mask).sum(tuple(range(1, err2.ndim))) / (mask.sum(tuple(range(1, mask.ndim))) * scale2)

    smask3 = T["smask"]
    sx2 = _rel((T["X"] ** 2).sum(-1), smask3, torch.ones(len(demo_sets), dtype=torch.float64))
    sv2 = _rel((T["V"] ** 2).sum(-1), smask3, torch.ones(len(demo_sets), dtype=torch.float64))
    b = config.plant_damping
    target = torch.where(force_rows[:, None, None], T["RF"], m * T["RA"] + b * T["RV"])
    st2 = _rel((target**2).sum(-1), T["rmask"], torch.ones(len(demo_sets), dtype=torch.float64))
    for name, s in (("positions", sx2), ("velocities", sv2), ("accelerations/forces", st2)):
        if not bool((s > 0).all()):
            raise InvalidInputError(f"demo_sets: a set's {name} are all zero relative to its goal; nothing to fit")

    def regression_loss(th):
        w = model.prepare(th)
        u = model.action(w, T["RX"], T["RV"])
        if config.force_limit is not None:
            u = torch.clamp(u, -config.force_limit, config.force_limit)
        return _rel(((u - target) ** 2).sum(-1), T["rmask"], st2)

    x0, v0 = T["X"][:, :, 0], T["V"][:, :, 0]

    def rollout_loss(th):
        w = model.prepare(th)
        xs, vs = torch_rollout(model, w, x0, v0, T["dts"], config.substeps, m, b, config.force_limit)
        loss = _rel(((xs - T["X"]) ** 2).sum(-1), smask3, sx2)
        if config.velocity_weight:
            loss = loss + config.velocity_weight * _rel(((vs - T["V"]) ** 2).sum(-1), smask3, sv2)
        return loss

    history: list = []
    theta = torch.as_tensor(theta0, dtype=torch.float64).clone()
    reg = roll = None
    if config.method in ("regression", "both") and config.regression_steps >= 0:
        best, reg = optimise_rows(theta, mask, regression_loss, config.regression_steps, config.learning_rate,
                                  "regression", history)
        theta = best.clone()
    if config.method in ("rollout", "both"):
        # after a regression the rollout phase refines: a tenth of the step size (a fresh Adam's
        # first steps are about lr on every parameter and would undo the regression's fit)
        lr_roll = config.learning_rate * (0.1 if config.method == "both" else 1.0)
        best, roll = optimise_rows(theta, mask, rollout_loss, config.rollout_steps, lr_roll, "rollout", history)
        if not bool(torch.isfinite(roll).all()):  # a regression result that does not roll out: start over
            bad = ~torch.isfinite(roll)
            restart = theta.clone()
            restart[bad] = torch.as_tensor(theta0, dtype=torch.float64)[bad]
            best, roll = optimise_rows(restart, mask, rollout_loss, config.rollout_steps, config.learning_rate,
                                       "rollout", history)  # from the initialisation: the full step size
        theta = best
        if reg is not None:
            with torch.no_grad():
                reg = regression_loss(theta)
    wall = time.perf_counter() - t0
    out = []
    for p in range(len(demo_sets)):
        row = theta[p].detach().numpy().copy()
        policy = model.to_policy(p, row) if isinstance(model, _NFGroup) else model.to_policy(row)
        hist = [(ph, k, losses[p]) for ph, k, losses in history]
        out.append(FitResult(policy, config, goals[p], None if reg is None else float(reg[p]),
                             None if roll is None else float(roll[p]), hist, len(demo_sets[p]), wall))
    return out


def fit_demonstrations(demos, config: FitConfig | None = None, goal=None) -> FitResult:
    """Fit one policy to a list of :class:`Demonstration` (one skill; see the package
    docstring). goal: x* (dim,) m, default the mean final position of the demonstrations."""
    if isinstance(demos, Demonstration):
        demos = [demos]
    return fit_many([demos], config, None if goal is None else [goal])[0]
