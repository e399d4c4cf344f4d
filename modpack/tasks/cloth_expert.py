"""The cloth task's expert plan (`ClothTask.expert`): walk to the counter, look at the cloth,
pick its centre fold from above with the nearer arm, turn the head to find the basket, walk
there and drop the cloth in.

Every target is planned from what is observed when its step begins: the cloth's and the
basket's poses from the task's report (privileged state) and the measured base pose, so the
base's tracking error (the walk goes through the phone and the base module) does not move the
grasp. Numbers are for the arx5 (ARX5 X5 arms: a top-down grasp reaches about 0.54 m ahead
of the shoulder at counter height).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from modpack.angles import wrap
from modpack.operators.expert_plan import ExpertPlan, Observation, Step
from modpack.operators.ik import IKError

REACH = 0.46  # m ahead of the arm's mount where the fold is grasped (the base walks so)
GRASP_BELOW = 0.012  # m, fingertips (ee frame) below the fold's centre: the fingers close on its lower part
PREGRASP_UP = 0.10  # m above the fold the gripper comes down from
LIFT_UP = 0.12  # m the cloth is lifted (a tool-down ee reaches 0.86 m high at REACH)
READY = (0.30, 0.95)  # m, ee ahead of the mount and height while walking (tool down)
DROP_AHEAD = 0.48  # m ahead of the arm's mount the cloth is let go over the basket (the chassis's front is at 0.25)
DROP_HEIGHT = 0.60  # m, ee height there (the basket's rim is at 0.2)
AIM_NEAR = 0.04  # m, drop point this much nearer than the basket's centre (the chassis stays clear of it)
BACK_OFF = 0.30  # m the base backs away from the counter before it turns
LOOK_DOWN = 0.55  # rad the head pitches down to see the counter and the floor
LOOK_SIDE = 1.35  # rad the head turns towards the basket's side to find it
ENGAGE_WAIT = 3.5  # s at the start: the arms module engages and ramps (modules.arms.ramp_time 2 s)
WALK_TOLERANCE = (0.02, 0.06)  # m, rad the base must settle within before the arm reaches
# m, rad at the basket: the drop is planned from the measured base, and the basket is wide (the
# walk there settled 2 to 3 cm off on the basket-left side, and 2 cm gave up on 4 of 8 seeds)
BASKET_TOLERANCE = (0.05, 0.1)
REST_SPEED = (0.005, 0.01)  # m/s, rad/s: the base is at rest below these
ARM_TOLERANCE = 0.1  # rad, largest joint error of the follower arm before the plan goes on
SETTLE_TIME = 0.5  # s of the world's time the base stays at rest within tolerance before the plan goes on


def tool_down(yaw: float) -> np.ndarray:
    """ee rotation (base frame) with the tool axis (ee x) pointing down and the fingers closing
    along the horizontal direction `yaw`."""
    x = np.array([0.0, 0.0, -1.0])
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return np.column_stack([x, y, np.cross(x, y)])


def yaw_of(quat_wxyz) -> float:
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


class ClothExpert(ExpertPlan):
    def build(self) -> list[Step]:
        return [
            Step("engaging", lambda p, o: None, lambda p, o: o.now - p.episode_started >= ENGAGE_WAIT),
            Step("looking at the cloth", ClothExpert._look_at_cloth, ClothExpert._arm_arrived, timeout=30.0),
            Step("walking to the counter", ClothExpert._walk_to_counter, ClothExpert._base_settled, timeout=40.0),
            Step("reaching above the cloth", ClothExpert._pregrasp, ClothExpert._arm_arrived, timeout=30.0),
            Step("coming down on the fold", ClothExpert._descend, ClothExpert._arm_arrived, timeout=30.0),
            Step("closing the gripper", ClothExpert._close),
            Step("lifting the cloth", ClothExpert._lift, ClothExpert._arm_arrived, timeout=30.0),
            Step("turning the head to find the basket", ClothExpert._look_for_basket),
            Step("backing off the counter", ClothExpert._back_off, ClothExpert._base_settled, timeout=40.0),
            Step("walking to the basket", ClothExpert._walk_to_basket, ClothExpert._base_settled_at_basket, timeout=40.0),
            Step("holding the cloth over the basket", ClothExpert._over_basket, ClothExpert._arm_arrived, timeout=30.0),
            Step("letting go", ClothExpert._release),
            Step("stepping back", ClothExpert._retract),
        ]

    # -- choices
    def _arm(self, obs: Observation) -> str:
        """The arm whose mount is nearest the cloth, sideways in the base frame."""
        cloth = self.world_to_base(obs.base, obs.objects["cloth"][:3])
        return min(self.arms, key=lambda g: abs(self.model.groups[g].instance.mount.translation[1] - cloth[1]))

    def _mount(self, arm: str) -> np.ndarray:
        return self.model.groups[arm].instance.mount.translation

    def _solve(self, arm: str, position, yaw: float, seed) -> np.ndarray:
        """Tool-down IK at `position` (base frame); the closing direction is a line, so yaw and
        yaw + pi are the same grasp: the one that keeps the wrist's roll inside its limits."""
        errors = []
        for candidate in sorted((wrap(yaw), wrap(yaw + np.pi)), key=lambda a: abs(wrap(a - np.pi / 2))):
            try:
                return self.ik[arm].solve(pin.SE3(tool_down(candidate), np.asarray(position, float)), seed)
            except IKError as err:
                errors.append(err)
        raise errors[-1]

    def _ready_pose(self, arm: str, seed) -> np.ndarray:
        m = self._mount(arm)
        return self._solve(arm, [m[0] + READY[0], m[1], READY[1]], np.pi / 2, seed)

    def _neck(self, yaw: float, pitch: float) -> np.ndarray:
        """Neck joints that turn the head by `yaw` (left +, the neck's base joint) and pitch it
        down by `pitch` (its wrist pitch joint) from home."""
        q = self.model.groups[self.head_group].home.copy()
        q[0] += yaw
        q[3] -= pitch  # (the joint pitches the camera up for positive angles)
        return self.model.groups[self.head_group].clamp(q)

    # -- steps
    def _look_at_cloth(self, obs: Observation) -> None:
        self.active = self._arm(obs)
        seed = np.array([0.0, 2.2, 1.6, -0.6, 0.0, 0.0])
        self.ready_q = self._ready_pose(self.active, seed)
        self.move_arm(obs, self.active, self.ready_q)
        self.move_neck(obs, self._neck(0.0, LOOK_DOWN))

    def _walk_to_counter(self, obs: Observation) -> None:
        cloth = obs.objects["cloth"][:3]
        m = self._mount(self.active)
        self.walk_to(obs, [cloth[0] - REACH - m[0], cloth[1] - m[1], 0.0])

    def _base_settled_at_basket(self, obs: Observation) -> bool:
        return self._base_settled(obs, BASKET_TOLERANCE)

    def _base_settled(self, obs: Observation, tolerance=WALK_TOLERANCE) -> bool:
        """The base has come to rest within `tolerance` of the walk's goal (and stayed there
        SETTLE_TIME): a base still moving may overshoot the goal."""
        d, a = self.walk.error(obs.base)
        self.note = f"base {np.round(obs.base, 3).tolist()}, goal {np.round(self.walk.goal, 3).tolist()}"
        v = obs.base_velocity if obs.base_velocity is not None else np.zeros(3)
        if not (d < tolerance[0] and a < tolerance[1] and np.hypot(v[0], v[1]) < REST_SPEED[0]
                and abs(v[2]) < REST_SPEED[1]):
            self._settled_since = None
            return False
        if getattr(self, "_settled_since", None) is None:
            self._settled_since = obs.world_now
        return obs.world_now - self._settled_since >= SETTLE_TIME

    def _arm_arrived(self, obs: Observation) -> bool:
        """The follower arm has come to the hand's target (a person waits for the robot: on a
        loaded host it follows the leader seconds late)."""
        err = float(np.max(np.abs(obs.joints[self.active] - self.hand[self.active].end)))
        self.note = f"{self.active} {err:.3f} rad from the hand's target"
        return err < ARM_TOLERANCE

    def _grasp_frame(self, obs: Observation) -> tuple[np.ndarray, float]:
        """The fold's centre in the base frame and the direction across it (its own x)."""
        cloth = obs.objects["cloth"]
        return self.world_to_base(obs.base, cloth[:3]), wrap(yaw_of(cloth[3:7]) - obs.base[2])

    def _pregrasp(self, obs: Observation) -> None:
        p, yaw = self._grasp_frame(obs)
        self.grasp_p, self.grasp_yaw = p, yaw
        self.pre_q = self._solve(self.active, p + [0, 0, PREGRASP_UP], yaw, self.ready_q)
        self.move_arm(obs, self.active, self.pre_q)

    def _descend(self, obs: Observation) -> None:
        self.grasp_p, self.grasp_yaw = self._grasp_frame(obs)  # again: the base may have crept since
        q = self._solve(self.active, self.grasp_p - [0, 0, GRASP_BELOW], self.grasp_yaw, self.pre_q)
        self.move_arm(obs, self.active, q, duration=max(1.2, self.joint_time(self.hand[self.active], q)))

    def _close(self, obs: Observation) -> None:
        t = self.move_gripper(obs, self.active, 0.0)
        self.hand[self.active].move(obs.now, self.hand[self.active].end, t + 0.5)  # hold still while it closes

    def _lift(self, obs: Observation) -> None:
        q = self._solve(self.active, self.grasp_p + [0, 0, LIFT_UP], self.grasp_yaw, self.pre_q)
        self.move_arm(obs, self.active, q, duration=max(1.2, self.joint_time(self.hand[self.active], q)))

    def _basket_side(self, obs: Observation) -> float:
        b = self.world_to_base(obs.base, obs.objects["basket"][:3])
        return 1.0 if b[1] > 0 else -1.0

    def _look_for_basket(self, obs: Observation) -> None:
        t = self.move_neck(obs, self._neck(self._basket_side(obs) * LOOK_SIDE, LOOK_DOWN))
        self.neck.move(obs.now, self.neck.end, t + 1.0)  # and looks a moment

    def _back_off(self, obs: Observation) -> None:
        x, y, yaw = obs.base
        self.walk_to(obs, [x - BACK_OFF * np.cos(yaw), y - BACK_OFF * np.sin(yaw), yaw])
        self.move_arm(obs, self.active, self._ready_pose(self.active, self.hand[self.active].end))

    def _aim(self, basket: np.ndarray, base_xy: np.ndarray) -> np.ndarray:
        d = basket[:2] - base_xy
        return basket[:2] - AIM_NEAR * d / max(np.linalg.norm(d), 1e-6)

    def _walk_to_basket(self, obs: Observation) -> None:
        """Base pose that puts the drop point (DROP_AHEAD ahead of the arm's mount, base frame
        d) over the aim point, turned so the aim lies along d from where the base is now."""
        basket = obs.objects["basket"][:3]
        aim = self._aim(basket, obs.base[:2])
        m = self._mount(self.active)
        d = np.array([m[0] + DROP_AHEAD, m[1]])
        heading = float(np.arctan2(*(aim - obs.base[:2])[::-1]) - np.arctan2(d[1], d[0]))
        c, s = np.cos(heading), np.sin(heading)
        t = self.walk_to(obs, [aim[0] - (c * d[0] - s * d[1]), aim[1] - (s * d[0] + c * d[1]), heading])
        self.move_neck(obs, self._neck(0.0, LOOK_DOWN), duration=t)  # the body turns, the head comes back to it

    def _over_basket(self, obs: Observation) -> None:
        basket = obs.objects["basket"][:3]
        aim = self._aim(basket, obs.base[:2])
        p = self.world_to_base(obs.base, [aim[0], aim[1], DROP_HEIGHT])
        m = self._mount(self.active)
        try:
            q = self._solve(self.active, p, np.pi / 2, self.hand[self.active].end)
        except IKError:  # out of reach from where the base stopped: the planned drop point
            q = self._solve(self.active, [m[0] + DROP_AHEAD, m[1], DROP_HEIGHT], np.pi / 2, self.hand[self.active].end)
        self.move_arm(obs, self.active, q)

    def _release(self, obs: Observation) -> None:
        t = self.move_gripper(obs, self.active, self.open_width(self.active))
        self.hand[self.active].move(obs.now, self.hand[self.active].end, t + 1.0)  # and lets it fall

    def _retract(self, obs: Observation) -> None:
        self.move_arm(obs, self.active, self._ready_pose(self.active, self.hand[self.active].end))
        self.move_neck(obs, self._neck(0.0, 0.0))
