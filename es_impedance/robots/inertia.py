"""A joint's effective inertia, and the warning the loader gives for joints too light to
be controlled by explicit damping at 1 kHz.

m_eff,j = 1 / (M^-1)_jj (kg m^2, or kg for a prismatic joint) at home, with the rotor
armature on diag(M): the inertia a torque on joint j alone moves while the other joints
are free. A damping c held for dt = 1 / rate on it alone has the discrete pole 1 - c dt / m_eff:
the loop diverges at c dt / m_eff >= 2 (see :mod:`es_impedance.control.sampled_data`).

A geared arm's rotor inertia reflected through its gear (0.01 to 1 kg m^2 per joint) is in
its dynamics but not in the URDF a vendor ships (URDF has no armature). Without it a wrist
link alone can be 3e-4 kg m^2 (a UR5e's last link), where 0.1 N m s/rad at 1 kHz is
c dt / m = 0.34 and the critical rotational damping of the tool several times more.
:func:`light_joints` lists the joints below :data:`LIGHT_INERTIA` and the loader warns
once per load (:class:`~es_impedance.exceptions.SampledDataWarning`) naming them and
``armature=``.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from ..exceptions import SampledDataWarning

__all__ = ["LIGHT_INERTIA", "effective_inertia", "light_joints", "warn_light_joints", "user_stacklevel"]

#: kg m^2: 0.1 N m s/rad (the nominal joint damping) x 1 ms / 0.25: below it the nominal
#: joint damping alone takes more than a quarter of the margin c dt / m_eff <= 1 at 1 kHz
LIGHT_INERTIA = 0.1 * 1e-3 / 0.25
_PACKAGE_DIR = str(Path(__file__).resolve().parent.parent)


def user_stacklevel() -> int:
    """The ``stacklevel`` for :func:`warnings.warn` called by the caller of this function
    that names the first frame outside the es_impedance package (the user's own line,
    whatever the call depth inside the package)."""
    frame, level = sys._getframe(1), 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(_PACKAGE_DIR):
        frame, level = frame.f_back, level + 1
    return level


def effective_inertia(M) -> np.ndarray:
    """m_eff,j = 1 / (M^-1)_jj for a mass matrix M (nq, nq) -> (nq,)."""
    return 1.0 / np.diag(np.linalg.inv(np.asarray(M, dtype=np.float64)))


def light_joints(robot, limit: float = LIGHT_INERTIA) -> list[tuple[str, float]]:
    """[(joint name, m_eff)] of ``robot``'s joints whose effective inertia at home is below
    ``limit`` (kg m^2)."""
    m_eff = effective_inertia(robot.mass_matrix(robot.q_home))
    return [(str(n), float(m)) for n, m in zip(robot.joint_names, m_eff) if m < limit]


def warn_light_joints(robot) -> list[tuple[str, float]]:
    """One :class:`~es_impedance.exceptions.SampledDataWarning` naming the
    :func:`light_joints` of ``robot`` and ``armature=`` (none when there are none);
    returns them."""
    light = light_joints(robot)
    if light:
        names = ", ".join(f"{n!r} ({m:.2g} kg m^2)" for n, m in light)
        warnings.warn(
            f"{robot.name}: joint(s) {names} have an effective inertia at home below {LIGHT_INERTIA:.2g} "
            "kg m^2; damping sampled at 1 kHz on so light a joint is near the explicit loop's stability "
            "limit (c dt / m_eff < 2). A geared arm's rotor adds 0.01 to 1 kg m^2 that URDFs do not carry: "
            "pass it, e.g. load_robot(..., armature=0.1) or one value per joint (the controller otherwise "
            "lowers its default gains on these joints and refuses gains they cannot hold)",
            SampledDataWarning, stacklevel=user_stacklevel())
    return light
