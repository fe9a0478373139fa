"""ABB Externally Guided Motion (EGM) for the Cartesian ES controller on a YuMi arm.

    from es_impedance.egm import EGMSession, ImpedanceLoop, SafetyConfig, interface_towards
    from es_impedance.control.controller import CartesianESController

    ctrl = CartesianESController(robot, policy, goal=(p_goal, R_goal))
    host = interface_towards("192.168.125.1")                # the PC's address on the robot network
    with EGMSession(6512, host=host, robot_ip="192.168.125.1") as egm:   # the right arm's port
        loop = ImpedanceLoop(ctrl, egm, mode="admittance", safety=SafetyConfig())
        loop.start(q_expected=robot.q_home)                   # refuses when unsafe
        result = loop.run()                                   # until Ctrl-C
        loop.log.events                                       # every safety event

Modules: :mod:`.wire` (the wire boundary, gathering :mod:`.conversions`: SI <-> degrees /
mm and YuMi's joint layout, the one conversion point; :mod:`.messages`: EgmRobot /
EgmSensor encoded and decoded; :mod:`.sequence`: sequence numbers of repeated, reordered
or forged packets), :mod:`.session` (the EGM session over abb-robot-client),
:mod:`.admittance` (the virtual model), :mod:`.safety` (watchdog, limits, event log),
:mod:`.plausibility` (feedback checked before it is trusted, the reference rate-limited
against its previous value), :mod:`.control` (the loop, admittance and torque modes; its
start checks in :mod:`.start_checks`, limit events in :mod:`.limit_events`, real-time
scheduling and cycle timing in :mod:`.timing`), :mod:`.sim` (MuJoCo arm with an ABB-like
inner loop and a torque interface), :mod:`.loopback` (a simulated robot speaking EGM on
127.0.0.1), :mod:`.app` (the ``es-impedance yumi`` command), :mod:`.pauses` (how often the
machine stops running a process: the floor under any 4 ms deadline).

Needs the optional dependency abb-robot-client: ``pip install 'es_impedance[egm]'``.
"""

from __future__ import annotations

_EXPORTS = {
    "EGMError": "errors", "WireError": "errors", "StartRefused": "errors", "UnsupportedCommand": "errors",
    "JointLayout": "conversions", "YUMI_LAYOUT": "conversions", "YUMI_JOINTS7_LAYOUT": "conversions",
    "Feedback": "messages", "angles_to_wire": "conversions", "angles_from_wire": "conversions",
    "EGMSession": "session", "interface_towards": "session",
    "FeedbackGate": "plausibility", "ReferenceLimiter": "plausibility",
    "VirtualArm": "admittance", "VirtualModelConfig": "admittance",
    "SafetyConfig": "safety", "SafetyEvent": "safety", "SafetyLog": "safety", "Watchdog": "safety",
    "ImpedanceLoop": "control", "RunResult": "control", "CycleStats": "timing", "try_realtime": "timing",
    "SimulatedArm": "sim", "Box": "sim", "table": "sim", "MuJoCoTorqueTransport": "sim",
    "MuJoCoEGMTransport": "sim",
    "LoopbackRobot": "loopback", "spawn_loopback_process": "loopback",
    "PauseReport": "pauses", "measure_pauses": "pauses",
}


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        module = importlib.import_module(f".{_EXPORTS[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module 'es_impedance.egm' has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
