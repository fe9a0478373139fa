"""Learning energy-shaping policies: a search in parameter space (CEM by default) over
batched rollouts.

    from es_impedance.learn import CEM, CEMConfig, train, make_task, make_policy
    result = train("runs/block_s0", task="block2d", seed=0, iterations=100)

* :mod:`.optimizers`: the :class:`Optimizer` protocol (ask / tell / state / from_state) and
  its registry; :mod:`.optimizers.cem`: diagonal-Gaussian cross-entropy method (paper
  defaults, rejection).
* :mod:`.backends`: "local" (in-process, vectorised) and "ray" evaluation backends.
* :mod:`.tasks`: the registered tasks by name (:class:`TaskSpec`) with their policy sizes.
* :mod:`.train`: the training entry (``es-impedance train``); :mod:`.run_loop` its loop,
  :mod:`.run_config` what defines a run, :mod:`.run_dir` and :mod:`.run_log` its files.
* :mod:`.scores`: a sample's score from its K episodes (mean, worst start, successes first).
* :mod:`.restarts`: R candidate runs screened, the best run on (``--restarts``).
"""

from .backends import EvaluationBackend, LocalBackend, RayBackend, make_backend
from .optimizers import Optimizer, OptimizerSpec, optimizer_names, register_optimizer
from .optimizers.cem import CEM, CEMConfig
from .tasks import TASKS, TaskSpec, make_policy, make_task, task_names
from .restarts import RestartsRecord, RestartsResult, train_with_restarts
from .train import LOG_FIELDS, TrainConfig, TrainResult, read_log, read_state, saved_iteration, train

__all__ = [
    "CEM",
    "CEMConfig",
    "EvaluationBackend",
    "LOG_FIELDS",
    "LocalBackend",
    "Optimizer",
    "OptimizerSpec",
    "RayBackend",
    "RestartsRecord",
    "RestartsResult",
    "TASKS",
    "TaskSpec",
    "TrainConfig",
    "TrainResult",
    "make_backend",
    "make_policy",
    "make_task",
    "optimizer_names",
    "read_log",
    "read_state",
    "register_optimizer",
    "saved_iteration",
    "task_names",
    "train",
    "train_with_restarts",
]
