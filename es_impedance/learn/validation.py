"""The CEM means on held-out starts: validation during training (``train(...,
validation=V)``) and the final evaluation of a run's checkpoints.

Under a CEM std floor the mean keeps moving until the last iteration, so the last mean is
one draw of a random walk. Validation scores the mean of every ``every``-th iteration (the
mean the iteration's samples were drawn around) and the final mean on the same V
validation starts per scene, and keeps the best: the most insertions over all validation
episodes, then the highest mean return; on a tie the earlier mean.

Scenes: by default the training scene only. ``scenes`` lists the task settings of other
scenes to validate in as well (complete ``task_kwargs`` dicts; for the peg
:func:`~es_impedance.envs.peg_scene.hole_scene` builds the paper's physical hole or our
square one), so that the delivered mean is the one that works in all of them. The
validation starts are drawn with the generator SeedSequence([seed, 0x7A11]), which no
training iteration and no final evaluation uses; the nominal start(s) when the start
distribution has no noise. Validation draws nothing from the CEM's generator: a run's CEM
means are the same with and without it.
"""

from __future__ import annotations

import numpy as np

from ..envs.registration import task_spec_for

__all__ = ["EVAL_STARTS", "Validation", "config_has_start_noise", "evaluation_starts", "final_evaluation",
           "has_start_noise", "score_key", "validation_starts"]

EVAL_STARTS = 20  # fresh starts of the final evaluation (when the start distribution has noise)

_NONE = {"iteration": None, "success_rate": None, "return": None}


def has_start_noise(env) -> bool:
    """Whether the env's start distribution has noise (its task's ``noise_field``)."""
    return config_has_start_noise(env.config)


def config_has_start_noise(c) -> bool:
    """Whether a task config's start distribution has noise (its task's ``noise_field``:
    block start_noise, peg initial_joint_noise)."""
    return task_spec_for(c).start_noise(c) != 0.0


def _starts_apart(env, seed: int, salt: int, n: int) -> np.ndarray:
    """n starts drawn with the generator SeedSequence([seed, salt]) (a stream no training
    iteration uses), or the nominal start(s) when the distribution has no noise."""
    if not has_start_noise(env):
        return env.nominal_starts()
    return env.draw_starts(np.random.default_rng(np.random.SeedSequence([seed, salt])), n)


def validation_starts(env, seed: int, n: int) -> np.ndarray:
    """The n validation starts of ``env`` (module docstring): (n, start dim)."""
    return _starts_apart(env, seed, 0x7A11, n)


def score_key(score: dict) -> tuple[float, float]:
    """How validation scores rank: most insertions first, then the highest mean return."""
    return float(score["success_rate"]), float(score["return"])


def better(score: dict, kept: dict) -> bool:
    """:func:`score_key` ranks; a tie keeps the earlier mean."""
    if kept["iteration"] is None:
        return True
    return score_key(score) > score_key(kept)


class Validation:
    """The validation scenes of a run: their starts and backends (the training backend for
    the training scene, a local one per other scene). ``score(population)`` rolls the
    one-member population out on every scene's starts."""

    def __init__(self, task: str, seed: int, n: int, every: int, scenes: list, train_env, train_backend,
                 make_scene_backend) -> None:
        from .tasks import make_task

        self.n, self.every = n, every
        self.parts = []  # (backend, starts, owned)
        if not scenes:
            self.parts.append((train_backend, validation_starts(train_env, seed, n), False))
        for kwargs in scenes:
            env = make_task(task, kwargs)
            self.parts.append((make_scene_backend(kwargs), validation_starts(env, seed, n), True))

    def due(self, k: int) -> bool:
        """Whether iteration k's mean is validated."""
        return k % self.every == 0

    def score(self, population) -> dict:
        """{"success_rate", "return"}: means over all validation episodes of all scenes."""
        succ, ret = [], []
        for backend, starts, _ in self.parts:
            res = backend.evaluate_starts(population, starts)
            succ.append(res.success)
            ret.append(res.returns)
        return {"success_rate": float(np.concatenate(succ).mean()), "return": float(np.concatenate(ret).mean())}

    def close(self) -> None:
        for backend, _, owned in self.parts:
            if owned:
                backend.close()

    @staticmethod
    def none() -> dict:
        return dict(_NONE)


def evaluation_starts(env, seed: int, n: int = EVAL_STARTS) -> np.ndarray:
    """Fresh starts for the final evaluation (generator SeedSequence([seed, 0xE7A1]), which
    no training iteration and no validation uses): n draws, or the nominal start(s) when
    the distribution has no noise."""
    return _starts_apart(env, seed, 0xE7A1, n)


def final_evaluation(env, backend, members, config, record: bool):
    """(final_eval, best_eval, summary part): the final mean, the best sample and (with
    validation) the validated mean on the nominal start(s) and on fresh starts
    (:func:`evaluation_starts`); ``config`` is the run's TrainConfig."""
    nominal = env.nominal_starts()
    res = backend.evaluate_starts(members, nominal, record=record)
    n = nominal.shape[0]
    fresh_starts = evaluation_starts(env, config.seed)
    fresh = backend.evaluate_starts(members, fresh_starts) if has_start_noise(env) else res
    m = fresh_starts.shape[0]
    evals = []
    for i in range(members.thetas.shape[0]):
        ev = _evaluation(res.select(slice(i * n, i * n + 1)))
        ev["nominal_success_rate"] = float(res.success[i * n:(i + 1) * n].mean())
        part = fresh.select(slice(i * m, (i + 1) * m))
        ev["fresh_starts"] = {"n": m, **part.summary(), "success_depth_rate": float(part.success_depth.mean())}
        evals.append(ev)
    if len(evals) > 2:
        deliverable = ("validated.safetensors: the CEM mean that scored best on the validation starts (apart from "
                       "the training and the fresh starts), evaluated on fresh starts (validated_mean.fresh_starts); "
                       "final.safetensors is the last CEM mean, best.safetensors the best single sample on its own "
                       "iteration's starts")
    else:
        deliverable = ("final.safetensors: the final CEM mean, evaluated on fresh starts (final_mean.fresh_starts); "
                       "best.safetensors is the best single sample on its own iteration's starts")
    summary = {"starts": config.starts, "task_kwargs": config.task_kwargs, "deliverable": deliverable,
               "final_mean": evals[0], "best_sample": evals[1]}
    if len(evals) > 2:
        summary["validated_mean"] = evals[2]
    if record:
        summary["_trajectory"] = res.trajectories.obs[0].copy()
    return evals[0], evals[1], summary


def _evaluation(res) -> dict:
    return {
        "return": float(res.returns[0]),
        "success": bool(res.success[0]),
        "success_depth": bool(res.success_depth[0]),
        "success_distance": bool(res.success_distance[0]),
        "final_distance": float(res.final_distance[0]),
        "max_depth": float(res.max_depth[0]),
        "clipped_steps": int(res.clipped_steps[0]),
    }
