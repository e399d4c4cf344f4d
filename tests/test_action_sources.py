"""Where each action segment is read from, and what an export calls its values: the same
quantity deploy writes back (modpack/deploy/commands.py)."""

from __future__ import annotations

import pytest

from modpack.config import compose
from modpack.datasets.action import segment_sources
from modpack.datasets.export_lerobot import _action_names
from modpack.datasets.reader import DatasetError

RBY1M = ["cmd/base", "cmd/neck", "cmd/left_arm", "cmd/right_arm", "head/target"]


@pytest.fixture(scope="module")
def rby1m():
    return compose(["robot=rby1m"])


def test_a_pitch_yaw_neck_is_its_joints_from_its_command_stream(rby1m):
    neck = next(s for s in segment_sources(rby1m.robot.action, RBY1M) if s.name == "neck")
    assert (neck.stream, neck.columns) == ("cmd/neck", ("position",))


def test_a_pitch_yaw_neck_never_falls_back_to_the_head_targets_angles(rby1m):
    """head/target.action of a pitch_yaw head is [pitch, yaw]; cmd/neck, which deploy writes,
    is [head_0 (pan), head_1 (tilt)] with the joints' signs: a different quantity."""
    without = [s for s in RBY1M if s != "cmd/neck"]
    with pytest.raises(DatasetError, match="cmd/neck"):
        segment_sources(rby1m.robot.action, without)


def test_a_head_pose_segment_comes_from_the_head_target():
    arx5 = compose(["robot=arx5"])
    head = next(s for s in segment_sources(arx5.robot.action, ["cmd/base", "head/target"] + [
        "cmd/left_arm", "cmd/right_arm"]) if s.name == "head")
    assert (head.stream, head.columns) == ("head/target", ("action",))


def test_the_export_names_a_joint_groups_segment_by_its_joints(rby1m):
    dim = sum(int(s.dim) for s in rby1m.robot.action)
    names = _action_names(rby1m, dim)
    assert names[3:5] == ["neck.head_0", "neck.head_1"], names
    assert names[:3] == ["base.x", "base.y", "base.yaw"]
    assert names[5:12] == [f"left_arm.left_arm_{i}" for i in range(7)]
    assert "left_gripper" in names and len(names) == dim
    arx5 = compose(["robot=arx5"])
    arx5_names = _action_names(arx5, sum(int(s.dim) for s in arx5.robot.action))
    assert arx5_names[3:12] == ["head.x", "head.y", "head.z"] + [f"head.r{i}" for i in range(1, 7)]
