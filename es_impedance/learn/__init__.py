"""Learning energy-shaping policies: CEM in parameter space over batched rollouts.

    from es_impedance.learn import CEM, CEMConfig, train, make_task, make_policy
    result = train("runs/block_s0", task="block2d", seed=0, iterations=100)

* :mod:`.cem`: diagonal-Gaussian cross-entropy method (paper defaults, rejection).
* :mod:`.backends`: "local" (in-process, vectorised) and "ray" evaluation backends.
* :mod:`.tasks`: the tasks by name with the paper's policy sizes.
* :mod:`.train`: the training loop, logs and resumable state (``es-impedance train``).
* :mod:`.scores`: a sample's score from its K episodes (mean, worst start, successes first).
* :mod:`.restarts`: R candidate runs screened, the best run on (``--restarts``).
"""

from .backends import EvaluationBackend, LocalBackend, RayBackend, make_backend
from .cem import CEM, CEMConfig
from .tasks import TASKS, make_policy, make_task, task_names
from .restarts import RestartsRecord, RestartsResult, train_with_restarts
from .train import LOG_FIELDS, TrainConfig, TrainResult, read_log, read_state, saved_iteration, train

__all__ = [
    "CEM",
    "CEMConfig",
    "EvaluationBackend",
    "LOG_FIELDS",
    "LocalBackend",
    "RayBackend",
    "RestartsRecord",
    "RestartsResult",
    "TASKS",
    "TrainConfig",
    "TrainResult",
    "make_backend",
    "make_policy",
    "make_task",
    "read_log",
    "read_state",
    "saved_iteration",
    "task_names",
    "train",
    "train_with_restarts",
]
