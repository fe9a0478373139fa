"""es_impedance: stability-guaranteed learned impedance control (energy shaping).

Public API::

    import es_impedance as es
    pi = es.ESPolicy(dim, icnn_hidden=(16, 16), damping_hidden=(8, 8), icnn_bias=False, seed=0)
    pi.action(x, v); pi.potential(x); pi.potential_grad(x); pi.damping(v)
    es.save_policy(pi, path); es.load_policy(path)
    es.locate_minimum(pi)
    es.EnergyTank(capacity, initial)      # moving goals / stiffness that stay passive

Importing the package registers the gymnasium ids ``es_impedance/Block2DInsertion-v0`` and
``es_impedance/PegInHole-v0`` (strings only; the tasks load on ``gym.make``).
"""

from .policy.activations import Activation, smooth_relu, softplus
from .control.spec import ControllerSpec
from .policy.damping import DampingNetwork
from .exceptions import (
    ConcurrentUseError,
    ESImpedanceError,
    InvalidInputError,
    MinimumError,
    NonFiniteOutputError,
    NotCenteredError,
    PolicyFileError,
    RenderError,
    RobotModelError,
    SimulationUnstableError,
)
from .policy.es_policy import Centering, ESPolicy
from .policy.potential import ICNNPotential

__version__ = "0.1.0"

from .envs.registration import register_envs as _register_envs  # noqa: E402  (gymnasium only, no MuJoCo)

_register_envs()


def __getattr__(name):
    # cvxpy and safetensors load lazily: importing them costs ~1 s and the 1 kHz
    # control path never needs them.
    if name in ("locate_minimum", "MinimumResult"):
        from .policy import centering as minimum

        return getattr(minimum, name)
    if name in ("save_policy", "load_policy"):
        from .policy import files as io

        return getattr(io, name)
    if name in ("load_robot", "RobotModel", "RobotSpec"):
        from . import robots

        return getattr(robots, name)
    if name in ("EnergyTank", "TankState", "UpdateInfo"):
        from .control import tank

        return getattr(tank, name)
    if name == "CartesianESController":
        from .control.controller import CartesianESController

        return CartesianESController
    raise AttributeError(f"module 'es_impedance' has no attribute {name!r}")


def __dir__():
    # the lazy names (load_robot, EnergyTank, load_policy, ...) are in __all__ but not yet in
    # the module's namespace: list them too, for dir(es) and tab completion
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "Activation",
    "CartesianESController",
    "Centering",
    "ConcurrentUseError",
    "ControllerSpec",
    "DampingNetwork",
    "ESImpedanceError",
    "EnergyTank",
    "ESPolicy",
    "ICNNPotential",
    "InvalidInputError",
    "MinimumError",
    "MinimumResult",
    "NonFiniteOutputError",
    "NotCenteredError",
    "PolicyFileError",
    "RenderError",
    "RobotModel",
    "RobotModelError",
    "RobotSpec",
    "SimulationUnstableError",
    "TankState",
    "UpdateInfo",
    "load_policy",
    "load_robot",
    "locate_minimum",
    "save_policy",
    "smooth_relu",
    "softplus",
]
