"""Moved to :mod:`es_impedance.passive` (the verifier's passive test environments are not
learning tasks). This alias keeps ``es_impedance.envs.passive`` imports working; new code
imports ``es_impedance.passive``."""

from ..passive import *  # noqa: F401,F403
from ..passive import __all__  # noqa: F401
