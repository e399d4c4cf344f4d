"""The bench's hold figure covers every sampled pose: none is skipped because its passive
joints would sag, and the sag is reported."""

from __future__ import annotations

from modpack.leader.bench import hold_summary


def test_hold_figure_keeps_the_poses_the_passive_joints_cannot_hold():
    r = hold_summary("arx5_6dof", poses=3, seconds=1.0, seed=0)
    assert r["poses"] == 3
    assert r["passive_held_poses"] < 3  # seed 0 draws a pose friction cannot hold (joint5 falls)
    assert r["passive_sag_joint"] == "joint5" and r["passive_sag_max_deg"] > 1.0
    assert set(r["passive_sag_per_joint_deg"]) == {"joint5", "joint6"}
    assert set(r["actuated_drift_per_joint_deg"]) == {"joint1", "joint2", "joint3", "joint4"}
    assert r["line"].startswith("hold (arx5_6dof, 3 random poses, 1 s each): actuated joints drift max ")
    assert "passive joints sag up to" in r["line"] and "(joint5)" in r["line"]


def test_compensated_actuated_joints_hold_where_friction_holds_the_passive_ones():
    """The hold drives each actuated servo as the driver does (Operating Mode 0, current): the
    emulated servos power up in position mode (3), and a hold that only turned torque on held
    Goal Position 0 instead, dragging the arm 176 deg."""
    from modpack.leader.bench import hold_drift

    for r in hold_drift("arx5_6dof", poses=2, seconds=1.0, seed=0):  # passive joints held by friction
        assert r.drift_deg[:4].max() < 0.5, r
