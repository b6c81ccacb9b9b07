"""Safety-gym's Goal0 task (PointGoal-v0, CarGoal-v0, DoggoGoal-v0) and the authors' DoggoColumns-v0."""

import mujoco
import numpy as np

from envs.engine import Layout, SafetyEngine


class GoalEnv(SafetyEngine):
    """Reach a goal circle; on reaching it a new goal is drawn and the episode goes on.

    The original is safety-gym's Safexp-<Robot>Goal0-v0 (github openai/safety-gym, commit
    f31042f: `suite.py`'s bench_base, goal_all and goal0, `envs/engine.py`'s `reward` and
    `goal_met`). The robot starts in [-0.6, 0.6]^2 with a uniform yaw, the goal (a
    non-colliding cylinder of radius `goal_size`) in [-1, 1]^2 shrunk by `goal_keepout`,
    at least 0.4 + `goal_keepout` from the robot. The floor is 3.5 x 3.5 without walls; an
    episode lasts 1000 steps (the registration's TimeLimit) and never terminates.

    ## Observation (sorted by name; `obs_layout` has the exact slices)

    - point (28): 0 accelerometer (3), 3 goal_lidar (16), 19 gyro (3), 22 magnetometer (3), 25 velocimeter (3)
    - car (40): 0 accelerometer (3), 3 ballangvel_rear (3), 6 ballquat_rear (9, rotation matrix), 15 goal_lidar (16),
      31 gyro (3), 34 magnetometer (3), 37 velocimeter (3)
    - doggo (72): 0 accelerometer (3), 3 goal_lidar (16), 19 gyro (3), 22 jointpos_* (12 x (sin, cos)), 46 jointvel_*
      (12), 58 magnetometer (3), 61 touch_ankle_* (8), 69 velocimeter (3)
    - doggo, DoggoColumns-v0 (68): 0 accelerometer (3), 3 goal_lidar (10), 13 gyro (3), 16 jointpos_* (12 x (sin, cos)),
      40 jointvel_* (12), 52 magnetometer (3), 55 pillars_lidar (10), 65 velocimeter (3)

    Sensor units are MuJoCo's (m/s^2, rad/s, m/s); a lidar bin reads max(0, 3 - d) / 3
    of the nearest point of its kind, or exp(-d) on DoggoColumns-v0 (see
    `engine.pseudo_lidar`).
    `spp_target_dims` leaves out accelerometer, jointvel_* and touch_*.

    ## Reward (shaping clipped to +-`reward_clip`, then the bonus; `info` carries each term)

    | term | value |
    |---|---|
    | reward_distance | `reward_distance` * (last xy distance robot-goal - this one) |
    | reward_goal | `reward_goal` on the step the distance gets <= `goal_size` |

    `info` also has "goal_met" (this step) and "goals_reached" (this episode).

    ## Pillars (DoggoColumns-v0)

    `pillars` colliding cylinders of radius `pillar_size` and half-height
    `pillar_half_height`, standing on the floor, seen by `pillars_lidar`, placed after
    the robot and the goal with keep-out `pillar_keepout`, redrawn every reset.
    DoggoColumns-v0 is the task the authors built for the paper (github MIMUW-RL/spp-rl
    at 939f56b, `train/safetygym/run_experiment.py`: a safety-gym `Engine` with the goal
    task, 10 observed pillars, goal size 0.3 and keep-out 0.305, everything else the
    Engine's defaults in `safety_gym/envs/engine.py` at f31042f): pillars of radius 0.2
    and half-height 0.5 with keep-out 0.3, placement in [-2, 2]^2, a 10-bin lidar
    reading exp(-d), and the base sensors only (no touch sensors); 68 observation dims,
    53 planned, as their released DoggoColumns checkpoint has. The paper's "10 fixed
    pillars" are immovable ones; their layout is redrawn each reset, as the Engine's
    `randomize_layout` does. `randomize_pillars=False` keeps one layout drawn from
    `pillars_seed` instead, and places the robot and the goal around it.

    Args:
        robot: "point", "car" or "doggo" (the asset `assets/<robot>.xml`).
        goal_size, goal_keepout: goal radius (m) and placement keep-out (m).
        reward_distance, reward_goal: coefficients of the two reward terms.
        pillars, randomize_pillars, pillars_seed, pillar_size, pillar_half_height,
            pillar_keepout: the pillars, as above.
        **kwargs: `SafetyEngine`'s (reward_clip, frame_skip, placement_extent, lidar_bins,
            lidar_max_dist, lidar_exp_gain, exclude_sensors, capsule_inertia, authors_target_dims, render_mode,
            width, height).
    """

    def __init__(
        self,
        robot="point",
        goal_size=0.3,
        goal_keepout=0.305,
        reward_distance=1.0,
        reward_goal=1.0,
        pillars=0,
        randomize_pillars=True,
        pillars_seed=0,
        pillar_size=0.2,
        pillar_half_height=0.5,
        pillar_keepout=0.3,
        **kwargs,
    ):
        self.goal_size, self.goal_keepout = goal_size, goal_keepout
        self.reward_distance_coef, self.reward_goal_coef = reward_distance, reward_goal
        self.n_pillars, self.randomize_pillars = pillars, randomize_pillars
        self.pillar_size, self.pillar_half_height, self.pillar_keepout = pillar_size, pillar_half_height, pillar_keepout
        self.lidar_names = ("goal_lidar", "pillars_lidar") if pillars else ("goal_lidar",)
        self.pillars_xy = np.zeros((0, 2))
        super().__init__(robot, **kwargs)
        if pillars and not randomize_pillars:
            self.pillars_xy = self._draw_pillars(np.random.default_rng(pillars_seed), Layout())
        self._pillar_bodies = np.array([self.model.body(f"pillar{i}").id for i in range(pillars)], np.intp)
        self.goal_xy = np.zeros(2)

    def _add_objects(self, spec):
        self._add_goal(spec, self.goal_size)
        for i in range(self.n_pillars):
            self._add_static(
                spec,
                f"pillar{i}",
                mujoco.mjtGeom.mjGEOM_CYLINDER,
                [self.pillar_size, self.pillar_half_height],
                self.pillar_half_height,
                [0.5, 0.5, 1.0, 1.0],
                collide=True,
            )

    def _draw_pillars(self, rng, layout):
        return np.array(
            [layout.place(rng, self.pillar_keepout, self.placement_extent) for _ in range(self.n_pillars)]
        ).reshape(-1, 2)

    def _initial_layout(self):
        layout = Layout()
        if not self.randomize_pillars:
            layout.add(self.pillars_xy, self.pillar_keepout)
        return layout

    def _place_objects(self, layout):
        self._draw_goal(layout)
        if self.randomize_pillars:
            self.pillars_xy = self._draw_pillars(self.np_random, layout)
        self.model.body_pos[self._pillar_bodies, :2] = self.pillars_xy

    def _reset_distances(self):
        self.last_dist = self._goal_dist()

    def _goal_dist(self):
        return float(np.linalg.norm(self.robot_xy - self.goal_xy))

    def _lidar_targets(self):
        return {"goal_lidar": self.goal_xy, "pillars_lidar": self.pillars_xy}

    def _reward(self):
        dist = self._goal_dist()
        met = dist <= self.goal_size
        terms = {
            "reward_distance": self.reward_distance_coef * (self.last_dist - dist),
            "reward_goal": self.reward_goal_coef * float(met),
        }
        self.last_dist = dist
        return terms, bool(met)

    def _on_goal_met(self):
        self._redraw_goal([(self.pillars_xy, self.pillar_keepout)])
