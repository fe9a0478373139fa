"""CMA-ES over a flat parameter vector, through the `cma` package (N. Hansen's pycma 4.5.0).

The search distribution of iteration k is N(m_k, sigma_k^2 D_k C_k D_k) over the free
entries (n_free of the n parameters; frozen entries stay at their initial value in every
candidate and in the mean):

    theta_i = m_k + sigma_k D_k C_k^(1/2) z_i,  z_i ~ N(0, I),  i = 1..lambda       (ask)
    m_{k+1}, sigma_{k+1}, C_{k+1}, paths: pycma's update from the ranking of -score      (tell)

pycma minimises, the project maximises: ``tell`` passes ``-score``. Defaults:

* separable (diagonal) covariance (pycma's ``CMA_diagonal=True``: linear time and memory,
  the sep-CMA-ES of Ros & Hansen); ``full_covariance`` the full n_free x n_free matrix
  (O(n_free^2) memory and an O(n_free^3) eigendecomposition every few iterations);
* lambda = 4 + floor(3 ln n_free) (pycma's own default: 22 for 559 parameters, 25 for
  1236), mu = floor(lambda / 2) positively weighted parents (active CMA: the others get
  negative weights in the covariance update);
* initial sigma = the task's initial std (the CEM's: 0.25 on block2d), D_0 = C_0 = I;
* step-size adaptation: cumulative step-size adaptation (CSA). pycma's own choice at
  these dimensions is two-point adaptation (TPA), whose first two candidates are a mirrored
  pair along the last mean shift: a candidate redrawn by the actuator-limit screen would
  break that pair, so CSA is set explicitly.

Rejection (as CEM): a candidate for which ``accept`` is False is replaced by a fresh draw
(``ask(1)``) while ``max_redraws`` per iteration lasts.

Every draw comes from ONE numpy Generator (pycma's ``randn`` option is the generator's
``standard_normal``; pycma's seed and numpy's global generator are never used).

The state: pycma's object holds dozens of fields (mean, sigma, sigma_vec, the sampler's
variances or eigenbasis, the paths, weights, counters, the solutions it sent, ...).
Rather than copying fields of another package (any field missed would break exactness
silently), :meth:`CMAES.state` saves what DETERMINES them: the initial mean, the settings,
the frozen entries, the generator's initial state and, per completed iteration, the scores
and the indices of the redrawn candidates (in draw order). :meth:`CMAES.from_state` replays
the asks and tells (milliseconds per iteration for the diagonal case) and then checks the
replayed mean, sigma and generator state against the saved ones bit for bit: a state that
does not replay (forged, or another pycma version) is refused, never resumed differently.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from ...exceptions import InvalidInputError
from . import OptimizerSpec, SettingOption, register_optimizer
from .common import accept_mask, check_float, config_from_dict, jsonable_state, parameter_vector

__all__ = ["CMAES", "CMAESConfig", "SPEC", "default_population"]


def default_population(n_free: int) -> int:
    """lambda = 4 + floor(3 ln n_free): pycma's (and Hansen's) default population size."""
    return 4 + int(math.floor(3.0 * math.log(n_free)))


@dataclass(frozen=True)
class CMAESConfig:
    """Settings of :class:`CMAES`.

    sigma: initial step size sigma_0 (> 0; the initial std of every free parameter).
    population: lambda, candidates per iteration (>= 4), or None for
        :func:`default_population` of the number of free parameters.
    full_covariance: False (default) the separable/diagonal covariance, True the full one.
    iterations: number of iterations of a run. reject_initial_action: redraw candidates
    whose initial action exceeds the actuator limit. max_redraws: cap on redraws per
    iteration.
    """

    sigma: float = 0.25
    population: int | None = None
    full_covariance: bool = False
    iterations: int = 100
    reject_initial_action: bool = True
    max_redraws: int = 1000

    def __post_init__(self) -> None:
        v = self.sigma
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or v <= 0:
            raise InvalidInputError(f"sigma: expected a finite number > 0, got {v!r}")
        object.__setattr__(self, "sigma", float(v))
        v = self.population
        if v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 4:
                raise InvalidInputError(f"population: expected an integer >= 4 or None (the default "
                                        f"4 + floor(3 ln n)), got {v!r}")
            object.__setattr__(self, "population", int(v))
        v = self.iterations
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidInputError(f"iterations: expected a positive integer, got {v!r}")
        object.__setattr__(self, "iterations", int(v))
        v = self.max_redraws
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InvalidInputError(f"max_redraws: expected an integer >= 0, got {v!r}")
        object.__setattr__(self, "max_redraws", int(v))
        for name in ("full_covariance", "reject_initial_action"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(f"{name}: expected a bool, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CMAESConfig":
        return config_from_dict(cls, d)


class CMAES:
    """CMA-ES (module docstring), an :class:`~es_impedance.learn.optimizers.Optimizer`.

    Args:
        mean: initial mean (n,), e.g. ``policy.get_params()`` of a fresh policy.
        config: :class:`CMAESConfig`.
        seed: int seed or numpy Generator of all draws.
        frozen: optional bool mask (n,) of entries kept at their initial value (at least two
            entries must stay free: pycma searches dimension >= 2); part of :meth:`state`.
    """

    def __init__(self, mean, config: CMAESConfig | None = None, seed: int | np.random.Generator = 0, *,
                 frozen=None) -> None:
        self.config = CMAESConfig() if config is None else config
        if not isinstance(self.config, CMAESConfig):
            raise InvalidInputError(f"config: expected a CMAESConfig, got {type(config).__name__}")
        self.mean0 = parameter_vector(mean, "mean")
        if isinstance(seed, np.random.Generator):
            self.rng = seed
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
            self.rng = np.random.default_rng(int(seed))
        else:
            raise InvalidInputError(f"seed: expected an integer >= 0 or a numpy Generator, got {seed!r}")
        if not isinstance(self.rng.bit_generator, np.random.PCG64):
            raise InvalidInputError(f"seed: expected a PCG64 Generator, got {type(self.rng.bit_generator).__name__}")
        self.initial_rng_state = jsonable_state(self.rng.bit_generator.state)
        self.frozen = np.zeros(self.mean0.shape, dtype=bool)
        if frozen is not None:
            self.frozen = np.asarray(frozen)
            if self.frozen.shape != self.mean0.shape or self.frozen.dtype != np.bool_:
                raise InvalidInputError(f"frozen: expected a bool mask of shape {self.mean0.shape}, got "
                                        f"{self.frozen.dtype} {self.frozen.shape}")
            self.frozen = self.frozen.copy()
        self.free = np.flatnonzero(~self.frozen)
        if self.free.size < 2:
            raise InvalidInputError(f"frozen: expected at least 2 free entries (CMA-ES searches dimension >= 2), "
                                    f"got {self.free.size}")
        self.population = (default_population(self.free.size) if self.config.population is None
                           else self.config.population)
        import cma  # lazily: importing es_impedance stays light

        options = {
            "popsize": self.population,
            "CMA_diagonal": not self.config.full_covariance,
            "AdaptSigma": cma.sigma_adaptation.CMAAdaptSigmaCSA,
            "randn": lambda lam, dim: self.rng.standard_normal((lam, dim)),
            "seed": np.nan,  # never seed numpy's global generator
            "verbose": -9, "verb_disp": 0, "verb_log": 0, "verb_time": False,  # no output, no files
        }
        self.es = cma.CMAEvolutionStrategy(self.mean0[self.free].copy(), self.config.sigma, options)
        self.iteration = 0
        self.history: list[dict] = []  # per completed iteration: {"scores": [...], "redrawn": [...]}
        self._asked: np.ndarray | None = None
        self._redrawn: list[int] = []

    @property
    def dim(self) -> int:
        return int(self.mean0.shape[0])

    @property
    def mean(self) -> np.ndarray:
        """The distribution mean (n,): the initial values at frozen entries."""
        m = self.mean0.copy()
        m[self.free] = self.es.mean
        return m

    @property
    def sigma(self) -> float:
        return float(self.es.sigma)

    def _full(self, free_rows) -> np.ndarray:
        thetas = np.tile(self.mean0, (len(free_rows), 1))
        thetas[:, self.free] = np.asarray(free_rows, dtype=np.float64)
        return thetas

    def ask(self, accept: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, int, int]:
        """Draw lambda candidates (lambda, n).

        accept: optional callable mapping (k, n) candidates to a (k,) bool mask; rejected
        candidates are replaced by fresh draws (in order, one pycma ``ask(1)`` each) while
        the per-iteration budget ``max_redraws`` lasts. Returns (candidates, redraws,
        still_rejected).
        """
        thetas = self._full(self.es.ask())
        self._redrawn = []
        bad = None if accept is None else ~accept_mask(accept(thetas), thetas.shape[0])
        while bad is not None and bad.any() and len(self._redrawn) < self.config.max_redraws:
            idx = np.flatnonzero(bad)[: self.config.max_redraws - len(self._redrawn)]
            for i in idx:
                thetas[i] = self._redraw(int(i))
            bad[idx] = ~accept_mask(accept(thetas[idx]), idx.size)
        self._asked = thetas
        return thetas.copy(), len(self._redrawn), 0 if bad is None else int(bad.sum())

    def _redraw(self, i: int) -> np.ndarray:
        self._redrawn.append(i)
        return self._full(self.es.ask(1))[0]

    def tell(self, thetas, scores) -> np.ndarray:
        """Update from the scores (higher = better) of the candidates of the last :meth:`ask`
        (exactly those: the state replays them); returns the indices of the mu positively
        weighted parents, best first."""
        thetas = np.asarray(thetas, dtype=np.float64)
        scores = np.asarray(scores, dtype=np.float64)
        if self._asked is None:
            raise InvalidInputError("thetas: tell() without a preceding ask()")
        if thetas.shape != self._asked.shape or not np.array_equal(thetas, self._asked):
            raise InvalidInputError(f"thetas: expected the {self._asked.shape[0]} candidates of the last ask() "
                                    f"unchanged, got {'other values' if thetas.shape == self._asked.shape else thetas.shape}")
        if scores.shape != (thetas.shape[0],):
            raise InvalidInputError(f"scores: expected shape ({thetas.shape[0]},), got {scores.shape}")
        if not np.isfinite(scores).all():
            raise InvalidInputError("scores: expected finite values, got NaN or inf")
        self.es.tell(list(thetas[:, self.free]), [float(-s) for s in scores])
        self.history.append({"scores": [float(s) for s in scores], "redrawn": list(self._redrawn)})
        self._asked, self._redrawn = None, []
        self.iteration += 1
        order = np.argsort(-scores, kind="stable")
        return order[: int(self.es.sp.weights.mu)]

    def spread(self) -> float:
        """The mean per-parameter sampling std sigma D sqrt(diag C) over all n entries
        (frozen ones: 0; the log's ``cem_std_mean``)."""
        std = np.zeros(self.dim)
        std[self.free] = self.es.stds
        return float(std.mean())

    # ------------------------------------------------------------------ state
    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays {"cma_mean0", "cma_mean"}, JSON meta: iteration, config, population lambda, frozen indices,
        the generator's initial and current states, sigma and the per-iteration history)."""
        if self._asked is not None:
            raise InvalidInputError("state: between ask() and tell(); save after tell()")
        meta = {
            "iteration": self.iteration,
            "config": self.config.to_dict(),
            "population": self.population,
            "frozen": [int(i) for i in np.flatnonzero(self.frozen)],
            "bit_generator": "PCG64",
            "initial_rng_state": self.initial_rng_state,
            "rng_state": jsonable_state(self.rng.bit_generator.state),
            "sigma": self.sigma,
            "history": [{"scores": list(h["scores"]), "redrawn": list(h["redrawn"])} for h in self.history],
        }
        return {"cma_mean0": self.mean0.copy(), "cma_mean": self.mean}, meta

    @classmethod
    def from_state(cls, arrays: dict, meta: dict) -> "CMAES":
        """Rebuild from :meth:`state` output by replaying its history; the replay must
        reproduce the saved mean, sigma and generator state bit for bit."""
        try:
            config = CMAESConfig.from_dict(meta["config"])
            mean0 = parameter_vector(arrays["cma_mean0"], "cma_mean0")
            saved_mean = parameter_vector(arrays["cma_mean"], "cma_mean")
            if meta["bit_generator"] != "PCG64":
                raise InvalidInputError(f"bit_generator: expected 'PCG64', got {meta['bit_generator']!r}")
            bg = np.random.PCG64()
            bg.state = meta["initial_rng_state"]
            frozen = np.zeros(mean0.shape, dtype=bool)
            idx = meta["frozen"]
            if not isinstance(idx, list) or not all(isinstance(i, int) and not isinstance(i, bool)
                                                    and 0 <= i < mean0.size for i in idx):
                raise InvalidInputError(f"frozen: expected indices in [0, {mean0.size}), got {idx!r}")
            frozen[idx] = True
            history, it = meta["history"], meta["iteration"]
            if isinstance(it, bool) or not isinstance(it, int) or not isinstance(history, list) or it != len(history):
                raise InvalidInputError(f"iteration: expected the number of history entries, got {it!r}")
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"CMA-ES state: malformed ({exc})") from None
        opt = cls(mean0, config, np.random.Generator(bg), frozen=frozen)
        for k, h in enumerate(history):
            try:
                scores, redrawn = np.asarray(h["scores"], dtype=np.float64), h["redrawn"]
                thetas = opt._full(opt.es.ask())
                opt._redrawn = []
                for i in redrawn:
                    if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < opt.population:
                        raise InvalidInputError(f"redrawn: expected candidate indices in [0, {opt.population}), got {i!r}")
                    thetas[i] = opt._redraw(i)
                opt._asked = thetas
                opt.tell(thetas, scores)
            except (KeyError, TypeError, ValueError, InvalidInputError) as exc:
                raise InvalidInputError(f"CMA-ES state: history entry {k} does not replay ({exc})") from None
        if (not np.array_equal(opt.mean, saved_mean) or opt.sigma != meta.get("sigma")
                or jsonable_state(opt.rng.bit_generator.state) != meta.get("rng_state")):
            raise InvalidInputError("CMA-ES state: replaying the saved history does not reproduce the saved mean, "
                                    "sigma and generator state (a damaged state or another cma version)")
        return opt








def _default_settings(task, robust: bool = False) -> CMAESConfig:
    """The task's initial std as sigma_0 (the CEM's, so both start alike); the default population."""
    return CMAESConfig(sigma=task.default_init_std)


SPEC = register_optimizer(OptimizerSpec(
    name="cma", optimizer=CMAES, settings=CMAESConfig, default_settings=_default_settings,
    summary="CMA-ES (pycma; separable covariance unless --cma-full)",
    options=(
        SettingOption("--cma-sigma", "CMA-ES initial step size sigma_0", type=float, field="sigma"),
        SettingOption("--cma-population", "CMA-ES candidates per iteration; None: 4 + floor(3 ln n), n the free parameters", type=int,
                      field="population"),
        SettingOption("--cma-full", "CMA-ES with the full covariance (default: diagonal)", switch=True,
                      field="full_covariance"),
        SettingOption("--no-reject", "keep samples whose initial action exceeds the limits", switch=True,
                      field="reject_initial_action", value=lambda given: not given),
    ),
))
