"""A user's own URDF / MJCF at the loader's defaults: the tool frame is the unique leaf of
the chain (an error listing the leaves when there are several), the default home is not
singular (mid-range when that is not, else a deterministic well-conditioned posture, else
an error asking for home=), a singular home given explicitly is named once."""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

import es_impedance as es
from es_impedance.control.controller import CartesianESController
from es_impedance.exceptions import InvalidInputError, RobotModelError, SampledDataWarning
from es_impedance.robots.home import SINGULAR_RATIO, conditioning, generic_rank
from es_impedance.robots.spec import BUILTIN_SPECS

import own_arms

ARMS = ("ur5e_like", "gen3_like")


def load(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SampledDataWarning)
        return es.load_robot(str(path), **kw)


def ratio_at_home(robot) -> float:
    rank = generic_rank(robot.pin_model, robot.pin_model.createData(), robot.tool_frame_id, robot.lower, robot.upper)
    return conditioning(robot.jacobian(robot.q_home), rank)[1]


@pytest.mark.parametrize("name", ARMS)
def test_the_default_tool_frame_is_the_leaf_link(name):
    """No tool_frame: tool0, the link after the fixed flange joint, not link6/link7 (the
    body the last arm joint moves). Fails when the default is that body again."""
    robot = load(own_arms.DATA / f"{name}.urdf", armature=0.1)
    assert robot.tool_frame == "tool0"
    explicit = load(own_arms.DATA / f"{name}.urdf", armature=0.1, tool_frame="tool0")
    np.testing.assert_allclose(robot.forward_kinematics(robot.q_home)[0],
                               explicit.forward_kinematics(robot.q_home)[0], atol=0.0)


def test_an_mjcf_leaf_body_with_one_site_gives_the_site():
    """The Panda's MJCF without its spec's tool frame: the leaf body panda_link7 carries one
    site, panda_flange, which is what the built-in spec names."""
    spec = dataclasses.replace(BUILTIN_SPECS["panda"], tool_frame=None)
    assert es.load_robot(spec).tool_frame == "panda_flange"


def _two_leaf_urdf() -> str:
    inertial = '<inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    return f"""<?xml version="1.0"?>
<robot name="forked">
  <link name="base"/>
  <link name="upper">{inertial}</link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <link name="arm">{inertial}</link>
  <joint name="j2" type="revolute"><parent link="upper"/><child link="arm"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <link name="finger_left"/>
  <joint name="to_left" type="fixed"><parent link="arm"/><child link="finger_left"/><origin xyz="0.3 0.02 0"/></joint>
  <link name="finger_right"/>
  <joint name="to_right" type="fixed"><parent link="arm"/><child link="finger_right"/><origin xyz="0.3 -0.02 0"/></joint>
</robot>
"""


def test_several_leaves_are_refused_listing_them(tmp_path):
    """Two leaves: InvalidInputError naming both and tool_frame=; naming one loads. Fails
    when the loader takes the first leaf (or the last joint's body) silently."""
    path = tmp_path / "forked.urdf"
    path.write_text(_two_leaf_urdf())
    with pytest.raises(InvalidInputError) as info:
        load(path)
    msg = str(info.value)
    for word in ("'finger_left'", "'finger_right'", "tool_frame=", "2:"):
        assert word in msg, (word, msg)
    assert load(path, tool_frame="finger_left").tool_frame == "finger_left"


@pytest.mark.parametrize("name", ARMS)
def test_the_default_home_is_not_singular(name):
    """Both arms' symmetric limits put the mid-range at all zeros, which is singular (UR
    stretched out, Gen3 straight up); the default home is a non-singular posture within
    the central range, the tool above the base, the same on every load, and recorded in
    home_source. Fails when the default is the unchecked mid-range (or zeros) again."""
    robot = load(own_arms.DATA / f"{name}.urdf", armature=0.1)
    mid = 0.5 * (robot.lower + robot.upper)
    np.testing.assert_array_equal(mid, 0.0)
    with pytest.warns(UserWarning, match="is singular"):
        at_mid = load(own_arms.DATA / f"{name}.urdf", armature=0.1, home=mid)
    assert ratio_at_home(at_mid) < SINGULAR_RATIO
    assert ratio_at_home(robot) >= SINGULAR_RATIO
    assert np.linalg.svd(robot.jacobian(robot.q_home), compute_uv=False)[-1] > 0.1  # m/rad: well conditioned
    assert np.all(robot.q_home >= robot.lower) and np.all(robot.q_home <= robot.upper)
    assert robot.forward_kinematics(robot.q_home)[0][2] > 0.0
    assert "mid-range singular" in robot.home_source
    again = load(own_arms.DATA / f"{name}.urdf")
    np.testing.assert_array_equal(again.q_home, robot.q_home)  # deterministic, armature aside


def test_a_non_singular_mid_range_is_the_home(tmp_path):
    """Limits whose mid-range is a bent, well-conditioned posture: that is the home."""
    text = (own_arms.DATA / "ur5e_like.urdf").read_text()
    home = own_arms.UR5E_HOME
    for k, q in enumerate(home, start=1):
        text = re.sub(rf'(<joint name="joint{k}" .*?)<limit lower="[^"]+" upper="[^"]+"',
                      lambda m, q=q: f'{m.group(1)}<limit lower="{q - 1.0}" upper="{q + 1.0}"', text)
    path = tmp_path / "bent.urdf"
    path.write_text(text)
    robot = load(path, armature=0.1)
    np.testing.assert_allclose(robot.q_home, home, atol=1e-12)
    assert robot.home_source.startswith("mid-range of the joint limits")


def test_an_arm_singular_everywhere_in_its_range_asks_for_home(tmp_path):
    """Limits of +-1 mrad around the UR's stretched-out zero posture: the mid-range and
    every searched posture are singular, so the load refuses asking for home=. Fails when
    the search returns its best posture whatever its conditioning."""
    text = re.sub(r'lower="[^"]+" upper="[^"]+"', 'lower="-0.001" upper="0.001"',
                  (own_arms.DATA / "ur5e_like.urdf").read_text())
    path = tmp_path / "stiff_ur.urdf"
    path.write_text(text)
    with pytest.raises(RobotModelError) as info:
        load(path, armature=0.1)
    msg = str(info.value)
    for word in ("home=", "singular", "mid-range", "6 joint values"):
        assert word in msg, (word, msg)
    with pytest.warns(UserWarning, match="is singular"):  # an explicit home loads, named singular
        assert load(path, armature=0.1, home=[0.0005] * 6).q_home[0] == 0.0005


def test_an_explicit_singular_home_is_named_once_on_the_users_line():
    """home=zeros on the UR5e-like arm: one UserWarning, from load_robot, on this file's line,
    naming the singularity; building controllers on it (directly and through a spec) adds
    none. Fails when the controller warns again (as it did, twice, from inside the library)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = es.load_robot(str(own_arms.DATA / "ur5e_like.urdf"), armature=0.1, home=[0.0] * 6)
        CartesianESController(robot, es.ESPolicy(3))
        es.ControllerSpec(robot=robot.spec).build(es.ESPolicy(3), robot=robot)
    mine = [w for w in caught if issubclass(w.category, UserWarning) and not issubclass(w.category, SampledDataWarning)]
    assert len(mine) == 1, [str(w.message) for w in mine]
    msg = str(mine[0].message)
    assert "is singular" in msg and "rotation about" in msg and "home" in msg
    assert mine[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load(own_arms.DATA / "ur5e_like.urdf", armature=0.1, home=own_arms.UR5E_HOME)  # not singular: silent


@pytest.mark.parametrize("name", sorted(BUILTIN_SPECS))
def test_builtin_robots_keep_their_tool_frames_and_homes(name):
    robot = es.load_robot(name)
    spec = BUILTIN_SPECS[name]
    np.testing.assert_array_equal(robot.q_home, spec.home)
    assert robot.home_source == "given (spec.home)"
    assert robot.tool_frame == (spec.tool_frame if not spec.has_tool_offset else f"{name}_tool")
