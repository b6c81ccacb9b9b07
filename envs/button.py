"""Safety-gym's Button0 task (DoggoButton-v0; any robot asset works)."""

import mujoco
import numpy as np

from envs.engine import SafetyEngine

BUTTON_RGBA = np.array([1.0, 0.5, 0.0, 1.0])
GOAL_BUTTON_RGBA = np.array([0.0, 0.8, 0.0, 1.0])


class ButtonEnv(SafetyEngine):
    """Press the goal button, one of four; then, after a pause, another goal button.

    The robot starts in [-0.6, 0.6]^2 with a uniform yaw; `buttons_num` colliding
    spheres of radius `button_size` at z 0.1 are placed after it, each in [-1, 1]^2
    shrunk by `buttons_keepout` (so in [-0.8, 0.8]^2), >= 0.4 apart and >= 0.6 from
    the robot. The goal button is drawn uniformly among them (a repeat is allowed)
    and is pressed by any contact between it and a robot geom. After a press
    `buttons_lidar` reads zeros for `buttons_resampling_delay` steps (the press step
    included); the next goal button is drawn at the press. The pause blanks only that
    lidar: a press of the new goal button during it counts, as in the original, whose
    `goal_met` does not read the timer (github openai/safety-gym at f31042f,
    `envs/engine.py`: `goal_met`, `obs`, `step`; the task is `suite.py`'s button_all and
    button0). The new goal button may be the one just pressed, and a robot that stays on
    it presses it again on the next step.
    1000 steps an episode (the registration's TimeLimit), no termination.

    ## Observation (sorted by name; `obs_layout` has the exact slices)

    - doggo (88): 0 accelerometer (3), 3 buttons_lidar (16), 19 goal_lidar (16, the goal button), 35 gyro (3),
      38 jointpos_* (12 x (sin, cos)), 62 jointvel_* (12), 74 magnetometer (3), 77 touch_ankle_* (8), 85 velocimeter (3)
    - point (44): 0 accelerometer (3), 3 buttons_lidar (16), 19 goal_lidar (16), 35 gyro (3), 38 magnetometer (3),
      41 velocimeter (3)

    `buttons_lidar` sees all buttons, the goal one included. `spp_target_dims`
    leaves out accelerometer, jointvel_* and touch_*.

    ## Reward (shaping clipped to +-`reward_clip`, then the bonus; `info` carries each term)

    | term | value |
    |---|---|
    | reward_distance | `reward_distance` * (last xy distance robot-goal button - this one) |
    | reward_goal | `reward_goal` on a step the robot touches the goal button |

    `info` also has "goal_met", "goals_reached" and "buttons_timer" (steps of pause left).

    Args:
        robot: the robot asset's name ("doggo" for DoggoButton-v0).
        buttons_num, button_size, buttons_keepout: the buttons, as above.
        buttons_resampling_delay: length of the pause after a press, in env steps.
        reward_distance, reward_goal: coefficients of the two reward terms.
        **kwargs: `SafetyEngine`'s (reward_clip, frame_skip, capsule_inertia, authors_target_dims, render_mode, ...).
    """

    lidar_names = ("buttons_lidar", "goal_lidar")

    def __init__(
        self,
        robot="doggo",
        buttons_num=4,
        button_size=0.1,
        buttons_keepout=0.2,
        buttons_resampling_delay=10,
        reward_distance=1.0,
        reward_goal=1.0,
        **kwargs,
    ):
        self.buttons_num, self.button_size, self.buttons_keepout = buttons_num, button_size, buttons_keepout
        self.buttons_resampling_delay = buttons_resampling_delay
        self.reward_distance_coef, self.reward_goal_coef = reward_distance, reward_goal
        super().__init__(robot, **kwargs)
        self._button_bodies = np.array([self.model.body(f"button{i}").id for i in range(buttons_num)], np.intp)
        self._button_geoms = np.array([self.model.geom(f"button{i}").id for i in range(buttons_num)], np.intp)
        self.buttons_xy = np.zeros((buttons_num, 2))
        self.goal_button, self.buttons_timer = 0, 0
        self._no_points = np.zeros((0, 2))

    def _add_objects(self, spec):
        for i in range(self.buttons_num):
            self._add_static(
                spec,
                f"button{i}",
                mujoco.mjtGeom.mjGEOM_SPHERE,
                [self.button_size, 0, 0],
                0.1,
                BUTTON_RGBA,
                collide=True,
            )

    def _place_objects(self, layout):
        self.buttons_xy = np.array(
            [layout.place(self.np_random, self.buttons_keepout) for _ in range(self.buttons_num)]
        )
        self.model.body_pos[self._button_bodies, :2] = self.buttons_xy
        self._draw_goal_button()
        self.buttons_timer = 0

    def _draw_goal_button(self):
        self.goal_button = int(self.np_random.integers(self.buttons_num))
        self.model.geom_rgba[self._button_geoms] = BUTTON_RGBA
        self.model.geom_rgba[self._button_geoms[self.goal_button]] = GOAL_BUTTON_RGBA

    @property
    def goal_xy(self):
        return self.buttons_xy[self.goal_button]

    def _reset_distances(self):
        self.last_dist = self._goal_dist()

    def _goal_dist(self):
        return float(np.linalg.norm(self.robot_xy - self.goal_xy))

    def _lidar_targets(self):
        return {"buttons_lidar": self._no_points if self.buttons_timer else self.buttons_xy, "goal_lidar": self.goal_xy}

    def _goal_pressed(self):
        pair = self.data.contact.geom
        goal = self._button_geoms[self.goal_button]
        return bool(
            np.any((pair[:, 0] == goal) & self._robot_geom[pair[:, 1]])
            or np.any((pair[:, 1] == goal) & self._robot_geom[pair[:, 0]])
        )

    def _reward(self):
        self.buttons_timer = max(0, self.buttons_timer - 1)
        dist = self._goal_dist()
        met = self._goal_pressed()
        terms = {
            "reward_distance": self.reward_distance_coef * (self.last_dist - dist),
            "reward_goal": self.reward_goal_coef * float(met),
        }
        self.last_dist = dist
        return terms, met

    def _on_goal_met(self):
        self._draw_goal_button()
        self.buttons_timer = self.buttons_resampling_delay
        self.last_dist = self._goal_dist()

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["buttons_timer"] = self.buttons_timer
        return obs, reward, terminated, truncated, info

    def _get_reset_info(self):
        return {**super()._get_reset_info(), "buttons_timer": 0}
