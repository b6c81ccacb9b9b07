"""AntPush: HIRO's ant maze with a movable block, on gymnasium 1.x and `mujoco`."""

import os

import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.spaces import Box

from envs.capsule_inertia import check_capsule_inertia, simulation

ASSET = os.path.join(os.path.dirname(__file__), "assets", "antpush.xml")

# The ant's generalised coordinates come first in the model: free joint (7) + 8 hinges;
# its velocities: free joint (6) + 8 hinges. The block's two slide dofs follow.
ANT_NQ, ANT_NV = 15, 14


class AntPushEnv(MujocoEnv, utils.EzPickle):
    r"""
    ## Description
    AntPush from HIRO (Nachum et al. 2018, "Data-Efficient Hierarchical Reinforcement
    Learning"). The ant of rllab/HIRO starts at the origin of a 5 x 5 maze of 8 x 8
    cells (walls 4 high) and has to reach the goal (0, 19), which a movable block B
    shuts off. Rows of the map are y, columns x; cell (row i, column j) is centred at
    (8j - 16, 8i - 8):

        1 1 1 1 1
        1 0 r 1 1        r: start (0, 0)
        1 0 B 0 1        B: block at (0, 8), half-size 3.96, free to slide in x and y
        1 1 0 1 1        goal (0, 19) lies in the cell below B
        1 1 1 1 1

    The way through: go left, then down, push B right into the free cell, go down to
    the goal. Pushing B down instead seals the goal off. The block's position is not
    observed.

    ## Action Space
    `Box(-30, 30, (8,), float32)`: torques (N m, gear 1) on the ant's hinges, in the
    order of `ant_v5`: hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3.

    ## Observation Space
    `Box(-inf, inf, (32,), float64)`; `obs_layout` gives each component's slice.

    | Num   | Observation                                            | Name (XML)        | Unit      |
    |-------|--------------------------------------------------------|-------------------|-----------|
    | 0-1   | x, y of the torso                                      | root              | m         |
    | 2     | z of the torso                                         | root              | m         |
    | 3-6   | orientation of the torso, quaternion (w, x, y, z)      | root              | -         |
    | 7-14  | hinge angles hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3, hip_4, ankle_4 | hip_*, ankle_* | rad |
    | 15-17 | linear velocity of the torso (x, y, z)                 | root              | m/s       |
    | 18-20 | angular velocity of the torso (x, y, z)                | root              | rad/s     |
    | 21-28 | hinge velocities, same order as 7-14                   | hip_*, ankle_*    | rad/s     |
    | 29    | t * time_scale, t the number of steps taken this episode (0 after reset) | - | -   |
    | 30-31 | goal (x, y)                                            | goal (site)       | m         |

    SPP's planner targets every dim but the goal (`spp_target_dims` = 0..29).

    ## Rewards
    | Term              | Value                                              |
    |-------------------|----------------------------------------------------|
    | `reward_distance` | - distance_weight * \|torso (x, y) - goal\|_2      |

    ## Episode End
    No termination: the ant cannot fall out of the maze, and HIRO runs every episode
    to its end. `gym.make("AntPush-v0")` truncates at 500 steps.

    ## Info
    `distance` (torso to goal in the plane), `success` (distance < success_distance; the
    value at an episode's last step is the episode's success), `reward_distance`.

    ## Physics
    `capsule_inertia="cylinder"` (AntPush-v1) gives the ant's capsules the masses and inertias that MuJoCo before 2.1.1
    computed (`envs/capsule_inertia.py`), which HIRO's and the authors' runs had (mujoco-py 2.0): the ant weighs
    0.8787 kg instead of 0.9109; the block (a box with a set mass) and the walls are unchanged.

    ## Starting State
    The torso at (0, 0, 0.75), legs as in the XML; uniform noise in
    [-reset_noise_scale, reset_noise_scale] on the ant's qpos and
    reset_noise_scale * N(0, 1) on its qvel. The block is reset exactly to (0, 8), at rest.

    ## Arguments
    | Parameter             | Default    | Description                                         |
    |-----------------------|------------|-----------------------------------------------------|
    | `xml_file`            | antpush.xml beside this file | the MJCF model                    |
    | `frame_skip`          | 5          | physics steps (0.02 s, RK4) per env step            |
    | `goal`                | (0, 19)    | goal position in the plane                          |
    | `distance_weight`     | 1.0        | scale of the distance penalty                       |
    | `success_distance`    | 5.0        | `info["success"]` below this distance               |
    | `time_scale`          | 0.001      | the time observation is t * time_scale              |
    | `reset_noise_scale`   | 0.1        | scale of the ant's reset noise                      |
    | `camera_name`         | "top"      | camera for rgb_array: the whole maze from above     |
    | `capsule_inertia`     | "exact"    | "cylinder": capsules weighed as MuJoCo < 2.1.1 did (AntPush-v1) |
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}
    position_dims = (0, 1)  # obs 0-1, the torso's (x, y): the plane analysis/paths.py draws paths in

    def __init__(
        self,
        xml_file: str = ASSET,
        frame_skip: int = 5,
        goal: tuple[float, float] = (0.0, 19.0),
        distance_weight: float = 1.0,
        success_distance: float = 5.0,
        time_scale: float = 0.001,
        reset_noise_scale: float = 0.1,
        camera_name: str | None = "top",
        default_camera_config: dict | None = None,
        capsule_inertia: str = "exact",
        **kwargs,
    ):
        utils.EzPickle.__init__(
            self,
            xml_file,
            frame_skip,
            goal,
            distance_weight,
            success_distance,
            time_scale,
            reset_noise_scale,
            camera_name,
            default_camera_config,
            capsule_inertia,
            **kwargs,
        )
        self.capsule_inertia = check_capsule_inertia(capsule_inertia)
        self._goal = np.asarray(goal, dtype=np.float64)
        self._distance_weight = distance_weight
        self._success_distance = success_distance
        self._time_scale = time_scale
        self._reset_noise_scale = reset_noise_scale

        self.obs_layout = {
            "qpos": slice(0, ANT_NQ),
            "qvel": slice(ANT_NQ, ANT_NQ + ANT_NV),
            "time": slice(ANT_NQ + ANT_NV, ANT_NQ + ANT_NV + 1),
            "goal": slice(ANT_NQ + ANT_NV + 1, ANT_NQ + ANT_NV + 3),
        }
        obs_size = self.obs_layout["goal"].stop
        self.spp_target_dims = tuple(range(self.obs_layout["goal"].start))
        observation_space = Box(low=-np.inf, high=np.inf, shape=(obs_size,), dtype=np.float64)

        MujocoEnv.__init__(
            self,
            xml_file,
            frame_skip,
            observation_space=observation_space,
            camera_name=camera_name,
            default_camera_config=default_camera_config,
            **kwargs,
        )
        # Set after the base constructor, which asserts render_fps against dt.
        self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / self.dt))}
        self.model.site("goal").pos[:2] = self._goal

        # The goal never changes: write it once, refresh the rest each step.
        self._obs = np.zeros(obs_size)
        self._obs[self.obs_layout["goal"]] = self._goal
        self._t = 0

    def _initialize_simulation(self):
        if self.capsule_inertia == "exact":
            return super()._initialize_simulation()
        return simulation(self)

    def _get_obs(self) -> np.ndarray:
        layout = self.obs_layout
        self._obs[layout["qpos"]] = self.data.qpos[:ANT_NQ]
        self._obs[layout["qvel"]] = self.data.qvel[:ANT_NV]
        self._obs[layout["time"]] = self._t * self._time_scale
        return self._obs.copy()

    def _get_info(self) -> dict:
        # qpos[:2] is the torso's (x, y): the free joint sits at the torso's origin.
        distance = float(np.linalg.norm(self.data.qpos[:2] - self._goal))
        return {
            "distance": distance,
            "success": distance < self._success_distance,
            "reward_distance": -self._distance_weight * distance,
        }

    def step(self, action):
        self.do_simulation(action, self.frame_skip)
        self._t += 1
        info = self._get_info()
        if self.render_mode == "human":
            self.render()
        # No termination; the TimeLimit wrapper of gym.make truncates.
        return self._get_obs(), info["reward_distance"], False, False, info

    def reset_model(self):
        noise = self._reset_noise_scale
        qpos = self.init_qpos.copy()
        qvel = self.init_qvel.copy()
        # Noise on the ant only: the block starts exactly in its cell, at rest (HIRO).
        qpos[:ANT_NQ] += self.np_random.uniform(low=-noise, high=noise, size=ANT_NQ)
        qvel[:ANT_NV] += noise * self.np_random.standard_normal(ANT_NV)
        self.set_state(qpos, qvel)
        self._t = 0
        return self._get_obs()

    def _get_reset_info(self):
        return self._get_info()
