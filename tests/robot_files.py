"""Model files written by the tests: a small 6-revolute-joint arm of our own (URDF and
MJCF), and one broken variant per loader failure mode."""

from __future__ import annotations

from pathlib import Path

# (xyz of the joint origin in the parent link, rpy, axis, range) per joint, a 6R arm with
# a vertical base joint, a shoulder, an elbow and a spherical-ish wrist; links of 0.3 m.
ARM6 = [
    ((0.0, 0.0, 0.10), (0.0, 0.0, 0.0), (0, 0, 1), (-2.9, 2.9)),
    ((0.0, 0.0, 0.10), (1.5707963267948966, 0.0, 0.0), (0, 0, 1), (-2.0, 2.0)),
    ((0.30, 0.0, 0.0), (0.0, 0.0, 0.0), (0, 0, 1), (-2.5, 2.5)),
    ((0.25, 0.0, 0.0), (0.0, 1.5707963267948966, 0.0), (0, 0, 1), (-2.9, 2.9)),
    ((0.0, 0.0, 0.05), (0.0, -1.5707963267948966, 0.0), (0, 0, 1), (-2.0, 2.0)),
    ((0.06, 0.0, 0.0), (0.0, 1.5707963267948966, 0.0), (0, 0, 1), (-2.9, 2.9)),
]
MASSES = [2.0, 1.6, 1.2, 0.6, 0.4, 0.2]
EFFORT = [40.0, 40.0, 20.0, 8.0, 8.0, 4.0]
VELOCITY = [2.0, 2.0, 2.5, 3.0, 3.0, 3.0]
HOME6 = (0.0, 0.6, -1.4, 0.0, 0.9, 0.0)


def _inertial(mass: float, com=(0.05, 0.0, 0.0)) -> str:
    i = 0.002 * mass / 0.5
    return (f'<inertial><origin xyz="{com[0]} {com[1]} {com[2]}"/><mass value="{mass}"/>'
            f'<inertia ixx="{i}" iyy="{1.2 * i}" izz="{0.8 * i}" ixy="0" ixz="0" iyz="0"/></inertial>')


def arm6_urdf(*, joint_types=None, drop_inertial=(), extra_joint="", effort=True, velocity=True,
              floating=False, tool="tool0") -> str:
    """URDF text of the 6R test arm; the keywords make the broken variants."""
    joint_types = joint_types or ["revolute"] * 6
    links = ['<link name="base_link"/>' if not floating else
             f'<link name="base_link">{_inertial(3.0)}</link>']
    joints = []
    if floating:
        links.insert(0, '<link name="world"/>')
        joints.append('<joint name="float" type="floating"><parent link="world"/><child link="base_link"/></joint>')
    parent = "base_link"
    for k, ((xyz, rpy, axis, rng), mass, eff, vel, jt) in enumerate(zip(ARM6, MASSES, EFFORT, VELOCITY, joint_types)):
        link = f"link{k + 1}"
        inert = "" if k in drop_inertial else _inertial(mass)
        links.append(f'<link name="{link}">{inert}<collision><origin xyz="0.05 0 0"/>'
                     f'<geometry><cylinder radius="0.03" length="0.1"/></geometry></collision></link>')
        lim = f'<limit lower="{rng[0]}" upper="{rng[1]}"' + (f' effort="{eff}"' if effort else ' effort="0"') + \
              (f' velocity="{vel}"' if velocity else ' velocity="0"') + '/>'
        if jt == "continuous":
            lim = f'<limit effort="{eff}" velocity="{vel}"/>'
        joints.append(
            f'<joint name="joint{k + 1}" type="{jt}"><parent link="{parent}"/><child link="{link}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'
            f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>{lim}<dynamics damping="0.1"/></joint>')
        parent = link
    links.append(f'<link name="{tool}"/>')
    joints.append(f'<joint name="tool_joint" type="fixed"><parent link="link6"/><child link="{tool}"/>'
                  '<origin xyz="0 0 0.08" rpy="0 0 0"/></joint>')
    return '<?xml version="1.0"?>\n<robot name="arm6">\n  ' + "\n  ".join(links + joints) + extra_joint + "\n</robot>\n"


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = Path(tmp_path) / name
    path.write_text(text)
    return path


MJCF_TEMPLATE = """<mujoco model="mini">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <worldbody>
    <body name="root" pos="{root_pos}" quat="{root_quat}">
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="l1" pos="0 0 0.1">
        <joint name="j1" type="{j1_type}" {j1_extra}/>
        <inertial pos="0 0 0.1" mass="1" diaginertia="0.01 0.01 0.005"/>
        <body name="l2" pos="0 0 0.2">
          <joint name="j2" type="hinge" axis="0 1 0" range="-2 2"/>
          <inertial pos="0 0 0.1" mass="1" diaginertia="0.01 0.01 0.005"/>
          <body name="l3" pos="0 0 0.2">
            <joint name="j3" type="hinge" axis="0 1 0" range="-2 2"/>
            <inertial pos="0 0 0.05" mass="0.5" diaginertia="0.004 0.004 0.002"/>
            <site name="tip" pos="0 0 0.1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>
"""

MOTORS3 = ('<motor joint="j1" ctrlrange="-10 10"/><motor joint="j2" ctrlrange="-10 10"/>'
           '<motor joint="j3" ctrlrange="-5 5"/>')


def mini_mjcf(*, root_pos="0 0 0", root_quat="1 0 0 0", j1_type="hinge", j1_extra='axis="0 0 1" range="-2 2"',
              actuators=MOTORS3) -> str:
    """A 3-joint MJCF arm (site "tip"), with knobs for the broken variants."""
    return MJCF_TEMPLATE.format(root_pos=root_pos, root_quat=root_quat, j1_type=j1_type, j1_extra=j1_extra,
                                actuators=actuators)
