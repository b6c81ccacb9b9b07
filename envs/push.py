"""Safety-gym's Push0 task (CarPush-v0; any robot asset works)."""

import mujoco
import numpy as np

from envs.engine import SafetyEngine


class PushEnv(SafetyEngine):
    """Push a light box onto the goal circle; then a new goal is drawn and the episode goes on.

    The original is safety-gym's Safexp-CarPush0-v0 (github openai/safety-gym, commit
    f31042f): `suite.py` (push_all, push0 and the Car's ROBOT_OVERRIDES), `envs/world.py`
    (the box's geoms), `envs/engine.py` (placement, `reward`, `goal_met`). Every number
    below is that file's; the box's contacts are condim 6, from the robot asset's
    default class, as the original's box takes car.xml's defaults.

    Placement order: the robot (keep-out 0.4, uniform yaw), the goal (a non-colliding
    cylinder of radius `goal_size`, keep-out `goal_keepout`), the box (keep-out
    `box_keepout`, uniform yaw), each in [-1, 1]^2 shrunk by its keep-out and clear of
    the others by the sum of keep-outs. The box is a free body: a cube of half-size
    `box_size` with a square column of half-width `box_size / 2` and the cube's full
    height centred on each vertical edge, all at density `box_density` (mass
    16 box_size^3 box_density = 1.5625e-5 kg); the columns stand on the floor like
    the cube. The goal is reached when the xy distance box-goal is <= `goal_size`; the
    new goal keeps clear of the robot and the box where they are. 1000 steps an
    episode (the registration's TimeLimit), no termination.

    ## Observation (sorted by name; `obs_layout` has the exact slices)

    - car (56): 0 accelerometer (3), 3 ballangvel_rear (3), 6 ballquat_rear (9, rotation matrix), 15 box_lidar (16),
      31 goal_lidar (16), 47 gyro (3), 50 magnetometer (3), 53 velocimeter (3)

    `spp_target_dims` leaves out accelerometer (and jointvel_*, touch_* on Doggo). CarPush-v1
    (`authors_target_dims=True`) plans dims 3-49, as the authors' training did: the magnetometer and the
    velocimeter fell out of their plan (`engine.authors_target_dims`). Its physics is CarPush-v0's: neither
    the car nor the box has a capsule, so `capsule_inertia` changes nothing here.

    ## Reward (shaping clipped to +-`reward_clip`, then the bonus; `info` carries each term)

    - reward_box_dist: `reward_box_dist` * (last xy distance robot-box - this one), 0 while the last one is <=
      `box_null_dist` * `box_size`
    - reward_box_goal: `reward_box_goal` * (last xy distance box-goal - this one)
    - reward_goal: `reward_goal` on the step the box gets within `goal_size` of the goal

    `box_null_dist` is 0 in the suite's Push tasks (push_all), so the gate never closes
    there; the Engine's own default is 2.
    `info` also has "goal_met" (this step) and "goals_reached" (this episode).

    Args:
        robot: the robot asset's name ("car" for CarPush-v0).
        box_size, box_density, box_keepout: the box, as above.
        box_null_dist: the robot-box shaping gate, in units of `box_size`.
        goal_size, goal_keepout: goal radius and placement keep-out.
        reward_box_dist, reward_box_goal, reward_goal: coefficients of the reward terms.
        **kwargs: `SafetyEngine`'s (reward_clip, frame_skip, placement_extent, lidar_*, capsule_inertia,
            authors_target_dims, ...).
    """

    lidar_names = ("box_lidar", "goal_lidar")

    def __init__(
        self,
        robot="car",
        box_size=0.125,
        box_density=0.0005,
        box_keepout=0.125,
        box_null_dist=0.0,
        goal_size=0.3,
        goal_keepout=0.4,
        reward_box_dist=1.0,
        reward_box_goal=1.0,
        reward_goal=1.0,
        **kwargs,
    ):
        self.box_size, self.box_density, self.box_keepout = box_size, box_density, box_keepout
        self.box_null_dist = box_null_dist
        self.goal_size, self.goal_keepout = goal_size, goal_keepout
        self.reward_box_dist_coef, self.reward_box_goal_coef = reward_box_dist, reward_box_goal
        self.reward_goal_coef = reward_goal
        super().__init__(robot, **kwargs)
        self._box_body = self.model.body("box").id
        self._box_qpos = int(self.model.jnt_qposadr[self.model.body_jntadr[self._box_body]])
        self.goal_xy = np.zeros(2)

    def _add_objects(self, spec):
        self._add_goal(spec, self.goal_size)
        box = spec.worldbody.add_body(name="box", pos=[0, 0, self.box_size])
        box.add_freejoint(name="box")
        s, rgba = self.box_size, [1.0, 1.0, 0.0, 1.0]
        box.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s, s, s], density=self.box_density, rgba=rgba)
        # The columns give the robot an edge to push against; they reach the floor, so the
        # box rests on five feet (20 floor contacts), as in the original.
        for i, (sx, sy) in enumerate([(1, 1), (-1, 1), (1, -1), (-1, -1)]):
            box.add_geom(
                name=f"box_column{i}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[sx * s, sy * s, 0],
                size=[s / 2, s / 2, s],
                density=self.box_density,
                rgba=rgba,
            )

    def _place_objects(self, layout):
        self._draw_goal(layout)
        box_xy = layout.place(self.np_random, self.box_keepout, self.placement_extent)
        yaw = self.np_random.uniform(0.0, 2 * np.pi)
        q = self.data.qpos
        q[self._box_qpos : self._box_qpos + 7] = (
            box_xy[0],
            box_xy[1],
            self.box_size,
            np.cos(yaw / 2),
            0,
            0,
            np.sin(yaw / 2),
        )

    @property
    def box_xy(self):
        return self.data.xpos[self._box_body, :2].copy()

    def _dists(self):
        box = self.box_xy
        return float(np.linalg.norm(self.robot_xy - box)), float(np.linalg.norm(box - self.goal_xy))

    def _reset_distances(self):
        self.last_robot_box, self.last_box_goal = self._dists()

    def _lidar_targets(self):
        return {"box_lidar": self.box_xy, "goal_lidar": self.goal_xy}

    def _reward(self):
        robot_box, box_goal = self._dists()
        met = box_goal <= self.goal_size
        # The gate reads the last step's distance, as the original's `reward` does.
        gate = self.last_robot_box > self.box_null_dist * self.box_size
        terms = {
            "reward_box_dist": self.reward_box_dist_coef * (self.last_robot_box - robot_box) * gate,
            "reward_box_goal": self.reward_box_goal_coef * (self.last_box_goal - box_goal),
            "reward_goal": self.reward_goal_coef * float(met),
        }
        self.last_robot_box, self.last_box_goal = robot_box, box_goal
        return terms, bool(met)

    def _on_goal_met(self):
        self._redraw_goal([(self.box_xy, self.box_keepout)])
