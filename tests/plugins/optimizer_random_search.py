"""An optimiser in ONE module (the extension test of the optimiser registry): greedy random
search around the best point so far.

Iteration k with the point m_k (n,) and the step s_k (a scalar):

    theta_i = m_k + s_k eps_i,  eps_i ~ N(0, I),  i = 1..N      (ask; rejected ones redrawn)
    b = argmax_i score_i                                      (tell)
    m_{k+1} = theta_b, f* = score_b        if score_b > f*   (f*: the best score seen so far)
    m_{k+1} = m_k,     s_{k+1} = max(shrink s_k, min_step)   otherwise

Its state: m and (in the meta) s, f*, the iteration, the generator's state and the
settings, so that a resumed run continues bit for bit. Frozen entries never move.

Loaded by ``ES_IMPEDANCE_PLUGINS=plugins.optimizer_random_search es-impedance train block2d
--optimizer random_search ...`` (with tests/ on the Python path) or by importing it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from es_impedance.exceptions import InvalidInputError
from es_impedance.learn.optimizers import OptimizerSpec, SettingOption, register_optimizer

NAME = "random_search"


@dataclass(frozen=True)
class RandomSearchConfig:
    """num_samples N per iteration, init_std s_0, shrink (0, 1], min_step >= 0, iterations,
    reject_initial_action (train's rejection test), max_redraws per iteration."""

    num_samples: int = 8
    init_std: float = 0.2
    shrink: float = 0.9
    min_step: float = 0.0
    iterations: int = 100
    reject_initial_action: bool = True
    max_redraws: int = 1000

    def __post_init__(self) -> None:
        for name in ("num_samples", "iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"{name}: expected a positive integer, got {v!r}")
        if not (isinstance(self.init_std, (int, float)) and math.isfinite(self.init_std) and self.init_std > 0):
            raise InvalidInputError(f"init_std: expected a finite number > 0, got {self.init_std!r}")
        if not (isinstance(self.shrink, (int, float)) and 0 < self.shrink <= 1):
            raise InvalidInputError(f"shrink: expected a number in (0, 1], got {self.shrink!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RandomSearchConfig":
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InvalidInputError(f"RandomSearchConfig: unexpected fields {sorted(unknown)}")
        return cls(**d)


class RandomSearch:
    """Greedy random search (module docstring); the Optimizer protocol of es_impedance.learn."""

    def __init__(self, mean, config: RandomSearchConfig, seed, *, frozen=None) -> None:
        self.config = config
        self.point = np.array(mean, dtype=np.float64)
        self.step = float(config.init_std)
        self.best = -math.inf
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.frozen = None if frozen is None else np.asarray(frozen, dtype=bool)
        self.iteration = 0

    @property
    def mean(self) -> np.ndarray:
        return self.point

    def _draw(self, k: int) -> np.ndarray:
        eps = self.rng.standard_normal((k, self.point.size))
        if self.frozen is not None:
            eps[:, self.frozen] = 0.0
        return self.point + self.step * eps

    def ask(self, accept=None):
        thetas = self._draw(self.config.num_samples)
        redraws = 0
        if accept is None:
            return thetas, 0, 0
        bad = ~np.asarray(accept(thetas))
        while bad.any() and redraws < self.config.max_redraws:
            idx = np.flatnonzero(bad)[: self.config.max_redraws - redraws]
            thetas[idx] = self._draw(idx.size)
            redraws += idx.size
            bad[idx] = ~np.asarray(accept(thetas[idx]))
        return thetas, redraws, int(bad.sum())

    def tell(self, thetas, scores) -> np.ndarray:
        scores = np.asarray(scores, dtype=np.float64)
        b = int(np.argmax(scores))
        if scores[b] > self.best:
            self.best = float(scores[b])
            self.point = np.array(thetas[b], dtype=np.float64)
        else:
            self.step = max(self.step * self.config.shrink, self.config.min_step)
        self.iteration += 1
        return np.array([b])

    def spread(self) -> float:
        return self.step

    def state(self):
        bg = self.rng.bit_generator
        meta = {"iteration": self.iteration, "step": self.step, "best": None if math.isinf(self.best) else self.best,
                "rng_state": _jsonable(bg.state), "config": self.config.to_dict()}
        return {"point": self.point.copy()}, meta

    @classmethod
    def from_state(cls, arrays, meta) -> "RandomSearch":
        bg = np.random.PCG64()
        bg.state = meta["rng_state"]
        opt = cls(arrays["point"], RandomSearchConfig.from_dict(meta["config"]), np.random.Generator(bg))
        opt.step, opt.iteration = float(meta["step"]), int(meta["iteration"])
        opt.best = -math.inf if meta["best"] is None else float(meta["best"])
        return opt


def _jsonable(state):
    if isinstance(state, dict):
        return {k: _jsonable(v) for k, v in state.items()}
    return int(state) if isinstance(state, np.integer) else state


SPEC = register_optimizer(OptimizerSpec(
    name=NAME, optimizer=RandomSearch, settings=RandomSearchConfig,
    default_settings=lambda task, robust=False: RandomSearchConfig(init_std=task.default_init_std),
    summary="greedy random search (a test plugin)",
    options=(
        SettingOption("--num-samples", "samples per iteration", type=int, field="num_samples"),
        SettingOption("--init-std", "initial std of the search", type=float, field="init_std"),
        SettingOption("--shrink", "step factor after an iteration without improvement", type=float, field="shrink"),
        SettingOption("--no-reject", "keep samples whose initial action exceeds the limits", switch=True,
                      field="reject_initial_action", value=lambda given: not given),
    ),
))
