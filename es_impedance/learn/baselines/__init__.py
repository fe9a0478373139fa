"""Baselines of the energy-shaping paper and the ablation.

* :mod:`.nf`: NF-CEM, the normalizing-flow spring-damper policy (numpy, populations).
* :mod:`.runner`: :func:`run_cem`, train's CEM loop (in memory) for any population
  policy family, with frozen parameters (ablations).
* :mod:`.ablation`: the block ablation configurations (ICNN only, quadratic only, both).
* :mod:`.ppo`: ANN-PPO with stable-baselines3 (optional extra ``[baselines]``; imported
  lazily).
"""

from .ablation import ABLATIONS, ablation_setup
from .nf import NFFlow, NFPolicy
from .runner import CEMRun, evaluate_population, run_cem

__all__ = ["ABLATIONS", "CEMRun", "NFFlow", "NFPolicy", "ablation_setup",
           "evaluate_population", "run_cem"]
