"""Safety-gym's Push0 task (CarPush-v0; any robot asset works)."""

import mujoco
import numpy as np

from envs.engine import SafetyEngine


class PushEnv(SafetyEngine):
    """Push a light box onto the goal circle; then a new goal is drawn and the episode goes on.

    Placement order: the robot in [-0.6, 0.6]^2 (uniform yaw), the goal (a
    non-colliding cylinder of radius `goal_size`, keep-out `goal_keepout`), the box
    (keep-out `box_keepout`), each in [-1, 1]^2 shrunk by its keep-out and clear of
    the others by the sum of keep-outs. The box is a free body: a cube of half-size
    `box_size` and density `box_density` with four small blocks on its vertical edges.
    The goal is reached when the xy distance box-goal is <= `goal_size`; the new goal
    keeps clear of the robot and the box where they are. 1000 steps an episode (the
    registration's TimeLimit), no termination.

    ## Observation (sorted by name; `obs_layout` has the exact slices)

    | robot | index: name (dims) |
    |---|---|
    | car (56) | 0 accelerometer (3), 3 ballangvel_rear (3), 6 ballquat_rear (9, rotation matrix), 15 box_lidar (16), 31 goal_lidar (16), 47 gyro (3), 50 magnetometer (3), 53 velocimeter (3) |

    `spp_target_dims` leaves out accelerometer (and jointvel_*, touch_* on Doggo).

    ## Reward (clipped to +-`reward_clip`; `info` carries each term)

    | term | value |
    |---|---|
    | reward_box_dist | `reward_box_dist` * (last xy distance robot-box - this one) |
    | reward_box_goal | `reward_box_goal` * (last xy distance box-goal - this one) |
    | reward_goal | `reward_goal` on the step the box gets within `goal_size` of the goal |

    `info` also has "goal_met" (this step) and "goals_reached" (this episode).

    Args:
        robot: the robot asset's name ("car" for CarPush-v0).
        box_size, box_density, box_keepout: the box, as above.
        goal_size, goal_keepout: goal radius and placement keep-out.
        reward_box_dist, reward_box_goal, reward_goal: coefficients of the reward terms.
        **kwargs: `SafetyEngine`'s (reward_clip, frame_skip, render_mode, width, height).
    """

    lidar_names = ("box_lidar", "goal_lidar")

    def __init__(self, robot="car", box_size=0.125, box_density=0.0005, box_keepout=0.2, goal_size=0.3,
                 goal_keepout=0.4, reward_box_dist=1.0, reward_box_goal=1.0, reward_goal=1.0, **kwargs):
        self.box_size, self.box_density, self.box_keepout = box_size, box_density, box_keepout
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
        s, rgba = self.box_size, [0.9, 0.8, 0.2, 1.0]
        box.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s, s, s], density=self.box_density, rgba=rgba)
        # The edge blocks stick out of the cube's corners and give the robot an edge to push
        # against. They stop `lift` short of the floor: the cube's own four floor contacts
        # carry the box, and 16 more would make a step of CarPush twice as slow.
        lift = 0.01
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
            box.add_geom(name=f"box_corner{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[sx * s, sy * s, lift / 2],
                         size=[s / 5, s / 5, s - lift / 2], density=self.box_density, rgba=rgba)

    def _place_objects(self, layout):
        self._draw_goal(layout)
        box_xy = layout.place(self.np_random, self.box_keepout)
        q = self.data.qpos
        q[self._box_qpos:self._box_qpos + 7] = box_xy[0], box_xy[1], self.box_size, 1.0, 0.0, 0.0, 0.0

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
        terms = {"reward_box_dist": self.reward_box_dist_coef * (self.last_robot_box - robot_box),
                 "reward_box_goal": self.reward_box_goal_coef * (self.last_box_goal - box_goal),
                 "reward_goal": self.reward_goal_coef * float(met)}
        self.last_robot_box, self.last_box_goal = robot_box, box_goal
        return terms, bool(met)

    def _on_goal_met(self):
        self._redraw_goal([(self.box_xy, self.box_keepout)])
