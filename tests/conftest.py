"""Shared test configuration: hypothesis profiles and common fixtures.

Profiles: "ci" (default; derandomised, fixed example counts, no deadline) and
"thorough" (many more examples). Select with HYPOTHESIS_PROFILE=thorough.
"""

import os
import sys

# Offscreen rendering (render_mode="rgb_array") without a display: MuJoCo's EGL backend,
# chosen before anything imports mujoco.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=25,
    deadline=None,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "thorough",
    max_examples=500,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# Make tests/broken_policies.py importable as a plain module.
sys.path.insert(0, os.path.dirname(__file__))
