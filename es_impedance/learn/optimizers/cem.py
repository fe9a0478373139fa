"""Cross-entropy method over a flat parameter vector (diagonal Gaussian).

Iteration k with mean m_k and per-parameter standard deviation s_k (both (n,)):

    theta_i = m_k + s_k * eps_i,  eps_i ~ N(0, I),  i = 1..N_s      (ask)
    E = the N_e samples with the highest score                    (tell)
    m_{k+1} = mean(E),  s_{k+1} = std(E; ddof)  (per parameter)
    s_{k+1} = max(s_{k+1}, min_std)

Defaults are the paper's: N_s = 15, N_e = 3 (best fraction 0.2), initial std 0.2.

The elite std. The reference sheet (and garage's comment) says "MLE" (ddof = 0), but the
authors' code computes it with ``torch.std``, whose default is the unbiased estimate
(ddof = 1, a factor sqrt(3/2) for 3 elites). That factor matters: on the block task with
initial std 0.2, ddof = 0 shrinks the mean std to 1e-3 in about 15 iterations (ddof = 1:
about 30), before any sample is inserted, and the final policy stalls in front of the
slot on 5 of 5 seeds; with ddof = 1, 7 of 10 seeds (0.25: 10 of 10) end inserted
(measured with ``es_impedance.learn.train``, seeds 0-9). The
default is therefore ``std_ddof = 1`` (the authors' code); ``std_ddof = 0`` is the
literal MLE.
Optional rejection (the authors' code): a sample for which ``accept(thetas)`` is False is
redrawn, up to ``max_redraws`` draws per iteration in all (then the remaining rejected
samples are kept and counted). With an energy-shaping policy every sample is a valid,
stable policy whatever its value, so rejection only screens the actuator limit.

Deterministic given the seed: all draws come from one numpy Generator (PCG64) whose
state is part of :meth:`CEM.state` (JSON-serialisable), so a resumed run continues the
same random stream.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from ...exceptions import InvalidInputError
from . import OptimizerSpec, SettingOption, register_optimizer
from .common import accept_mask, check_float, config_from_dict, jsonable_state, parameter_vector

__all__ = ["CEM", "CEMConfig", "SPEC"]


@dataclass(frozen=True)
class CEMConfig:
    """Settings of :class:`CEM` (defaults: the paper's).

    num_samples: N_s per iteration. num_elites: N_e (1 <= N_e <= N_s). init_std: initial
    standard deviation (block task: 0.25 in the authors' final code, 0.2 in the paper).
    iterations: number of iterations of a run. reject_initial_action: redraw samples whose
    initial action exceeds the actuator limit. max_redraws: cap on redraws per iteration.
    min_std: floor on the standard deviation (0 = none, as in the paper).
    std_ddof: delta degrees of freedom of the elite std (1: the authors' torch.std, the
        default; 0: maximum likelihood).
    """

    num_samples: int = 15
    num_elites: int = 3
    init_std: float = 0.2
    iterations: int = 100
    reject_initial_action: bool = True
    max_redraws: int = 1000
    min_std: float = 0.0
    std_ddof: int = 1

    def __post_init__(self) -> None:
        for name in ("num_samples", "num_elites", "iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidInputError(f"{name}: expected a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.num_elites > self.num_samples:
            raise InvalidInputError(
                f"num_elites: expected at most num_samples = {self.num_samples}, got {self.num_elites}"
            )
        v = self.max_redraws
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InvalidInputError(f"max_redraws: expected an integer >= 0, got {v!r}")
        if self.std_ddof not in (0, 1) or isinstance(self.std_ddof, bool):
            raise InvalidInputError(f"std_ddof: expected 0 or 1, got {self.std_ddof!r}")
        if self.std_ddof >= self.num_elites:
            raise InvalidInputError(f"std_ddof: expected less than num_elites = {self.num_elites}, got {self.std_ddof}")
        check_float(self.init_std, "init_std", positive=True)
        check_float(self.min_std, "min_std", positive=False)
        if not isinstance(self.reject_initial_action, bool):
            raise InvalidInputError(f"reject_initial_action: expected a bool, got {self.reject_initial_action!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CEMConfig":
        return config_from_dict(cls, d)


class CEM:
    """Diagonal-Gaussian cross-entropy method (see the module docstring), an
    :class:`~es_impedance.learn.optimizers.Optimizer`.

    Args:
        mean: initial mean (n,), e.g. ``policy.get_params()`` of a fresh policy.
        config: :class:`CEMConfig`.
        seed: int seed or numpy Generator of all draws.
        frozen: optional bool mask (n,) of entries kept at their initial value (std 0, also
            under a std floor); not part of :meth:`state`.
    """

    def __init__(self, mean, config: CEMConfig | None = None, seed: int | np.random.Generator = 0, *,
                 frozen=None) -> None:
        self.config = CEMConfig() if config is None else config
        if not isinstance(self.config, CEMConfig):
            raise InvalidInputError(f"config: expected a CEMConfig, got {type(config).__name__}")
        self.mean = parameter_vector(mean, "mean")
        self.std = np.full(self.mean.shape, float(self.config.init_std))
        if isinstance(seed, np.random.Generator):
            self.rng = seed
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
            self.rng = np.random.default_rng(int(seed))
        else:
            raise InvalidInputError(f"seed: expected an integer >= 0 or a numpy Generator, got {seed!r}")
        self.iteration = 0
        self.frozen = None
        if frozen is not None:
            self.frozen = np.asarray(frozen, dtype=bool)
            if self.frozen.shape != self.mean.shape:
                raise InvalidInputError(f"frozen: expected a bool mask of shape {self.mean.shape}, got {self.frozen.shape}")
            self.std[self.frozen] = 0.0

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    def ask(self, accept: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, int, int]:
        """Draw N_s samples (N_s, n).

        accept: optional callable mapping (k, n) samples to a (k,) bool mask; rejected
        samples are redrawn (in order, from the same generator) while the per-iteration
        budget ``max_redraws`` lasts. Returns (samples, redraws, still_rejected).
        """
        n_s = self.config.num_samples
        thetas = self.mean + self.std * self.rng.standard_normal((n_s, self.dim))
        redraws = 0
        if accept is None:
            return thetas, 0, 0
        bad = ~accept_mask(accept(thetas), n_s)
        while bad.any() and redraws < self.config.max_redraws:
            idx = np.flatnonzero(bad)[: self.config.max_redraws - redraws]
            thetas[idx] = self.mean + self.std * self.rng.standard_normal((idx.size, self.dim))
            redraws += idx.size
            bad[idx] = ~accept_mask(accept(thetas[idx]), idx.size)
        return thetas, redraws, int(bad.sum())

    def tell(self, thetas, scores) -> np.ndarray:
        """Update the mean and std from the N_e best samples; returns their indices (best first)."""
        thetas = np.asarray(thetas, dtype=np.float64)
        scores = np.asarray(scores, dtype=np.float64)
        if thetas.ndim != 2 or thetas.shape[1] != self.dim:
            raise InvalidInputError(f"thetas: expected shape (N, {self.dim}), got {thetas.shape}")
        if scores.shape != (thetas.shape[0],):
            raise InvalidInputError(f"scores: expected shape ({thetas.shape[0]},), got {scores.shape}")
        if not (np.isfinite(thetas).all() and np.isfinite(scores).all()):
            raise InvalidInputError("thetas/scores: expected finite values, got NaN or inf")
        if thetas.shape[0] < self.config.num_elites:
            raise InvalidInputError(f"thetas: expected at least num_elites = {self.config.num_elites} samples, got {thetas.shape[0]}")
        order = np.argsort(-scores, kind="stable")
        elite = order[: self.config.num_elites]
        self.mean = thetas[elite].mean(axis=0)
        self.std = np.maximum(thetas[elite].std(axis=0, ddof=self.config.std_ddof), self.config.min_std)
        if self.frozen is not None:
            self.std[self.frozen] = 0.0  # frozen stays frozen under a std floor too
        self.iteration += 1
        return elite

    def spread(self) -> float:
        """The mean of the per-parameter std (the log's ``cem_std_mean``)."""
        return float(self.std.mean())

    # ------------------------------------------------------------------ state
    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays {"mean", "std"}, JSON-serialisable meta with the iteration, the
        generator state and the config) for checkpointing."""
        bg = self.rng.bit_generator
        meta = {
            "iteration": self.iteration,
            "bit_generator": type(bg).__name__,
            "rng_state": jsonable_state(bg.state),
            "config": self.config.to_dict(),
        }
        return {"mean": self.mean.copy(), "std": self.std.copy()}, meta

    @classmethod
    def from_state(cls, arrays: dict, meta: dict) -> "CEM":
        """Rebuild a CEM from :meth:`state` output (exact continuation)."""
        try:
            config = CEMConfig.from_dict(meta["config"])
            mean = parameter_vector(arrays["mean"], "mean")
            std = parameter_vector(arrays["std"], "std")
            if std.shape != mean.shape or np.any(std < 0):
                raise InvalidInputError(f"std: expected shape {mean.shape} with values >= 0")
            if meta["bit_generator"] != "PCG64":
                raise InvalidInputError(f"bit_generator: expected 'PCG64', got {meta['bit_generator']!r}")
            bg = np.random.PCG64()
            bg.state = meta["rng_state"]
            it = meta["iteration"]
            if isinstance(it, bool) or not isinstance(it, int) or it < 0:
                raise InvalidInputError(f"iteration: expected an integer >= 0, got {it!r}")
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"CEM state: malformed ({exc})") from None
        cem = cls(mean, config, np.random.Generator(bg))
        cem.std = std
        cem.iteration = it
        return cem










def _default_settings(task, robust: bool = False) -> CEMConfig:
    """The paper's settings with the task's initial std; robust training adds its std floor."""
    return CEMConfig(init_std=task.default_init_std, min_std=task.robust_min_std if robust else 0.0)


SPEC = register_optimizer(OptimizerSpec(
    name="cem", optimizer=CEM, settings=CEMConfig, default_settings=_default_settings,
    summary="diagonal-Gaussian cross-entropy method (the paper's)",
    options=(
        SettingOption("--num-samples", "samples per iteration", type=int, field="num_samples"),
        SettingOption("--num-elites", "CEM elites", type=int, field="num_elites"),
        SettingOption("--init-std", "initial std of the search", type=float, field="init_std"),
        SettingOption("--std-ddof", "elite std: 1 = unbiased (the authors' code), 0 = maximum likelihood", type=int,
                      choices=(0, 1), field="std_ddof"),
        SettingOption("--min-std", "floor on the CEM std (0 = none, as the paper)", type=float, field="min_std"),
        SettingOption("--no-reject", "keep samples whose initial action exceeds the limits", switch=True,
                      field="reject_initial_action", value=lambda given: not given),
    ),
))
