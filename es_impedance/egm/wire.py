"""The EGM wire boundary: the one place where units and joint order are converted.

Every name of the boundary imports from here; each concept lives in its own module:

* :mod:`.conversions`: SI <-> ABB units (rad <-> deg, m <-> mm, rotation matrix <->
  quaternion, wrenches) and the joint order on the wire (:class:`JointLayout`,
  :data:`YUMI_LAYOUT`, :data:`YUMI_JOINTS7_LAYOUT`);
* :mod:`.messages`: EgmRobot / EgmSensor protobuf messages <-> :class:`Feedback` /
  :class:`SensorCommand` in SI units;
* :mod:`.sequence`: :class:`SequenceFilter`, the sequence-number check against repeated,
  reordered, lost or forged packets.
"""

from __future__ import annotations

from .conversions import (DEG_PER_RAD, LAYOUTS, YUMI_JOINTS7_LAYOUT, YUMI_LAYOUT, JointLayout, angles_from_wire,
                          angles_to_wire, layout_from_name, position_from_wire, position_to_wire,
                          quaternion_from_rotation, rotation_from_quaternion, wrench_from_wire, wrench_to_wire)
from .messages import (MCI_STATES, Feedback, SensorCommand, decode_robot_message, decode_sensor_message,
                       encode_robot_message, encode_sensor_message, protobuf_module)
from .sequence import SequenceFilter

__all__ = [
    "DEG_PER_RAD",
    "JointLayout",
    "YUMI_LAYOUT",
    "YUMI_JOINTS7_LAYOUT",
    "LAYOUTS",
    "layout_from_name",
    "angles_to_wire",
    "angles_from_wire",
    "position_to_wire",
    "position_from_wire",
    "quaternion_from_rotation",
    "rotation_from_quaternion",
    "wrench_from_wire",
    "wrench_to_wire",
    "Feedback",
    "SensorCommand",
    "SequenceFilter",
    "MCI_STATES",
    "decode_robot_message",
    "encode_robot_message",
    "decode_sensor_message",
    "encode_sensor_message",
    "protobuf_module",
]
