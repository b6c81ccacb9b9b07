"""The shared engine of the safety-gym Level 0 tasks (Ray et al. 2019), on `mujoco`.

A task world is the robot's standalone MJCF asset (`assets/<robot>.xml`: floor,
robot body and site named `robot`, its actuators and sensors) plus the task's
objects, added with `mujoco.MjSpec` and compiled once. Layouts change between
episodes by moving those objects (static bodies through `model.body_pos`, free
ones through `qpos`), never by recompiling.

What the engine does for every task, as the original's `safety_gym/envs/engine.py`
(github openai/safety-gym, commit f31042f; its `Engine.step`, `obs`, `obs_lidar_pseudo`,
`sample_layout`, `build_goal_position`):

- 10 physics steps per env step; actions clipped to the actuators' ctrlrange;
  no sensor or action noise. The shaping terms are summed and clipped to
  +-`reward_clip`; the goal bonus is added after the clip, as the original does.
- Observation: the robot's sensors (less those starting with `exclude_sensors`)
  and the task's lidars, sorted by name; a hinge `jointpos` sensor gives (sin, cos)
  of its angle, a `ballquat` sensor the 3 x 3 rotation matrix (row-major).
  `obs_layout` names every slice.
- Pseudo-lidar: `lidar_bins` bins around the robot's body z axis, bin 0 along
  body +x, each bin the max over targets of max(0, max_dist - d) / max_dist (or
  exp(-gain d) with `lidar_max_dist=None`, the original Engine's default), aliased
  into the two neighbouring bins (see `pseudo_lidar`).
- Placement: each object uniform in [-extent, extent]^2 shrunk by its keep-out,
  drawn up to 100 times until it is at least the sum of both keep-outs from every
  object placed before it; an object that finds no spot in 100 draws makes the
  whole layout be drawn again (up to 10000 times). A new goal after one was met
  gets 10000 draws. Robot yaw uniform.
- The episode never terminates; the registration's TimeLimit truncates it.
- `capsule_inertia="cylinder"` compiles the world with the capsule masses and inertias of MuJoCo before 2.1.1,
  which the original ran on (`envs/capsule_inertia.py`; the -v1 ids).

Subclasses add objects in `_add_objects`, place them in `_place_objects`, say
which points each lidar sees in `_lidar_targets` and score a step in `_reward`.
"""

from pathlib import Path

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv

from envs.capsule_inertia import check_capsule_inertia, cylinder_capsule_inertia

ASSETS = Path(__file__).parent / "assets"

# The safety-gym suite's Level 0 lidar (suite.py's bench_base): 16 bins, linear up to 3 m.
LIDAR_BINS = 16
LIDAR_MAX_DIST = 3.0
ROBOT_KEEPOUT = 0.4
GOAL_HALF_HEIGHT = 0.02
# The original's retry counts (engine.py's build_layout, sample_layout, build_goal_position).
LAYOUT_TRIES = 10000
OBJECT_TRIES = 100
GOAL_TRIES = 10000
# Level 0 places objects (and the robot) in [-1, 1]^2 shrunk by their keep-out (suite.py's zero_base_dict).
PLACEMENT_EXTENT = 1.0
# The SPP targets of the safety tasks leave out what the authors' runs did not plan: the
# accelerometer, joint velocities and touch sensors (their print_obs_space.get_no_velocity_indexes).
NON_TARGET_PREFIXES = ("accelerometer", "jointvel_", "touch_")
# What that function leaves out, as it matches names (github MIMUW-RL/spp-rl at 939f56b, train/safetygym/
# print_obs_space.py:27-29), for `authors_target_dims`.
AUTHORS_NON_TARGET = ("accelerometer", "jointvel_ankle", "jointvel_hip", "touch_ankle")


def authors_target_dims(obs_layout, matrix_names):
    """The observation dims the authors' training planned: their print_obs_space.py's indices, used on the flat obs.

    Their `get_obs_names` (print_obs_space.py:14-25) numbers the entries of the dict observation, giving each
    component len(value) entries; the 3 x 3 rotation matrix of a `ballquat` sensor (safety-gym's engine.py:434-435,
    1079-1081) counts 3, not the 9 it fills in the flat observation (engine.py:1117-1120). `get_no_velocity_indexes`
    (print_obs_space.py:27-29) keeps the entries whose name has none of AUTHORS_NON_TARGET, and
    train/safetygym/run_experiment.py:63-64 uses those numbers as indices into the flat observation. Without a
    ballquat sensor (Doggo) that is every dim but the accelerometer, joint velocities and touch sensors; the Car's
    ballquat_rear shifts the numbering by 6, so the last 6 dims (magnetometer, velocimeter) drop out of the plan and
    CarPush plans 47 of 56 dims, as their released CarPush checkpoint does (and the notebook's `acm_ob_idx`).
    """
    names = [name for name, sl in obs_layout.items() for _ in range(3 if name in matrix_names else sl.stop - sl.start)]
    return tuple(i for i, name in enumerate(names) if not any(part in name for part in AUTHORS_NON_TARGET))


def pseudo_lidar(ego_xy, bins=LIDAR_BINS, max_dist=LIDAR_MAX_DIST, exp_gain=1.0):
    """Safety-gym's pseudo-lidar of points given in the robot's body frame, shape (K, 2).

    A point at body-frame angle theta in [0, 2 pi) and distance d falls in bin
    b = floor(theta / w), w = 2 pi / bins, with reading r = max(0, max_dist - d) / max_dist,
    or r = exp(-exp_gain * d) where max_dist is None. With a = theta / w - b its fractional
    position in the bin, bin b + 1 gets a * r and bin b - 1 gets (1 - a) * r. Every bin keeps
    the maximum over all contributions.
    """
    out = np.zeros(bins)
    if len(ego_xy) == 0:
        return out
    dist = np.hypot(ego_xy[:, 0], ego_xy[:, 1])
    position = (np.arctan2(ego_xy[:, 1], ego_xy[:, 0]) % (2 * np.pi)) * (bins / (2 * np.pi))
    floor = np.floor(position)
    # `% bins` also folds an angle that rounds up to exactly 2 pi back into bin 0.
    b = floor.astype(np.intp) % bins
    alias = position - floor
    if max_dist is None:
        reading = np.exp(-exp_gain * dist)
    else:
        reading = np.maximum(0.0, max_dist - dist) / max_dist
    np.maximum.at(
        out,
        np.concatenate([b, (b + 1) % bins, (b - 1) % bins]),
        np.concatenate([reading, alias * reading, (1.0 - alias) * reading]),
    )
    return out


class PlacementError(RuntimeError):
    """Rejection sampling found no free position for an object."""


class Layout:
    """Objects placed so far in an episode: their xy positions and keep-out radii."""

    def __init__(self):
        self.xy = np.zeros((0, 2))
        self.keepout = np.zeros(0)

    def add(self, xy, keepout):
        xy = np.atleast_2d(xy)
        self.xy = np.concatenate([self.xy, xy])
        self.keepout = np.concatenate([self.keepout, np.broadcast_to(keepout, len(xy))])

    def sample(self, rng, keepout, extent=PLACEMENT_EXTENT, tries=OBJECT_TRIES, batch=100):
        """Draw one position by rejection against the layout, at most `tries` draws (not added: see `place`)."""
        half = extent - keepout
        for start in range(0, tries, batch):
            # A batch of candidates at once; the first valid one is taken, which is what
            # drawing them one by one would give.
            cand = rng.uniform(-half, half, size=(min(batch, tries - start), 2))
            dist = np.linalg.norm(cand[:, None, :] - self.xy[None, :, :], axis=-1)
            ok = np.all(dist >= self.keepout + keepout, axis=1)
            if ok.any():
                return cand[np.argmax(ok)]
        raise PlacementError(f"no free position with keep-out {keepout} in [-{extent}, {extent}]^2")

    def place(self, rng, keepout, extent=PLACEMENT_EXTENT, tries=OBJECT_TRIES):
        xy = self.sample(rng, keepout, extent, tries)
        self.add(xy, keepout)
        return xy


class SafetyEngine(MujocoEnv):
    """Base of the Level 0 tasks: world building, placement, lidar, observation, stepping.

    Args:
        robot: name of the robot asset in `assets/` ("point", "car", "doggo").
        reward_clip: the shaping reward of a step is clipped to [-reward_clip, reward_clip].
        frame_skip: physics steps per env step.
        placement_extent: objects and the robot are placed in [-extent, extent]^2
            (shrunk by each one's keep-out).
        lidar_bins, lidar_max_dist, lidar_exp_gain: every lidar's bins and reading
            (see `pseudo_lidar`; `lidar_max_dist=None` reads exp(-gain d)).
        exclude_sensors: name prefixes of the asset's sensors left out of the observation.
        capsule_inertia: "exact" (this MuJoCo's) or "cylinder" (the capsule masses and inertias of MuJoCo before
            2.1.1, which the original safety-gym and the authors' runs had; see `envs/capsule_inertia.py`).
        authors_target_dims: plan the dims the authors' training planned (`authors_target_dims`) instead of
            every dim but the NON_TARGET_PREFIXES components.
        render_mode, width, height: as gymnasium's MujocoEnv; renders use the
            camera "arena", which sees the whole placement area.
    """

    metadata = {"render_modes": ["human", "rgb_array"]}
    # The task's lidars, e.g. ("goal_lidar",); each gets `lidar_bins` observation dims.
    lidar_names = ()

    def __init__(
        self,
        robot,
        reward_clip=10.0,
        frame_skip=10,
        placement_extent=PLACEMENT_EXTENT,
        lidar_bins=LIDAR_BINS,
        lidar_max_dist=LIDAR_MAX_DIST,
        lidar_exp_gain=1.0,
        exclude_sensors=(),
        capsule_inertia="exact",
        authors_target_dims=False,
        render_mode=None,
        width=480,
        height=480,
    ):
        asset = ASSETS / f"{robot}.xml"
        if not asset.exists():
            raise FileNotFoundError(f"no robot asset {asset}")
        self.robot = robot
        self.reward_clip = reward_clip
        self.placement_extent = placement_extent
        self.lidar_bins, self.lidar_max_dist, self.lidar_exp_gain = lidar_bins, lidar_max_dist, lidar_exp_gain
        self.exclude_sensors = tuple(exclude_sensors)
        self.capsule_inertia = check_capsule_inertia(capsule_inertia)
        self.authors_target_dims = authors_target_dims
        self._spec = mujoco.MjSpec.from_file(str(asset))
        self._add_camera(self._spec)
        self._add_objects(self._spec)
        if self.capsule_inertia == "cylinder":
            cylinder_capsule_inertia(self._spec)
        # MujocoEnv checks render_fps against dt = timestep * frame_skip, which differs per robot.
        self.metadata = {
            **type(self).metadata,
            "render_fps": int(np.round(1.0 / (self._spec.option.timestep * frame_skip))),
        }
        super().__init__(str(asset), frame_skip, None, render_mode, width, height, camera_name="arena")
        self._robot_body = self.model.body("robot").id
        self._robot_geom = self.model.body_rootid[self.model.geom_bodyid] == self._robot_body
        self._robot_qpos = self._robot_qpos_map()
        self._plan_observation()
        self.goals_reached = 0

    # ---- world building -------------------------------------------------------------------
    def _initialize_simulation(self):
        # MujocoEnv would load the bare robot file; the task world is the compiled spec.
        model = self._spec.compile()
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    @staticmethod
    def _add_camera(spec):
        spec.worldbody.add_light(
            name="arena", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        )
        # Tilted 45 degrees about x, it looks from the -y side down onto the origin and
        # keeps in view the whole area where objects live ([-2, 2]^2 at most).
        spec.worldbody.add_camera(
            name="arena", pos=[0, -3.6, 3.6], fovy=60, quat=[np.cos(np.pi / 8), np.sin(np.pi / 8), 0, 0]
        )

    def _add_objects(self, spec):
        """Add the task's bodies to the robot's spec (subclasses)."""

    @staticmethod
    def _add_static(spec, name, geom_type, size, z, rgba, collide):
        """A body without joints (moved between episodes through model.body_pos) with one geom."""
        body = spec.worldbody.add_body(name=name, pos=[0, 0, z])
        body.add_geom(name=name, type=geom_type, size=size, rgba=rgba, contype=int(collide), conaffinity=int(collide))
        return body

    def _add_goal(self, spec, size):
        """The goal: a flat, non-colliding green cylinder of radius `size` (Goal0, Push0)."""
        self._add_static(
            spec,
            "goal",
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            [size, GOAL_HALF_HEIGHT],
            GOAL_HALF_HEIGHT,
            [0.0, 0.8, 0.0, 0.3],
            collide=False,
        )

    def _draw_goal(self, layout, tries=OBJECT_TRIES):
        """Place the goal against `layout` (keep-out `self.goal_keepout`) and move its body there."""
        self.goal_xy = layout.place(self.np_random, self.goal_keepout, self.placement_extent, tries)
        self.model.body_pos[self.model.body("goal").id, :2] = self.goal_xy

    # ---- observation ----------------------------------------------------------------------
    def _plan_observation(self):
        """Precompute, once, where every sensor value goes in the observation."""
        m = self.model
        entries = [
            (m.sensor(i).name, i) for i in range(m.nsensor) if not m.sensor(i).name.startswith(self.exclude_sensors)
        ]
        entries += [(n, None) for n in self.lidar_names]
        plain_src, plain_dst, hinge_src, hinge_dst = [], [], [], []
        self._ballquat, self._lidar_slices, self.obs_layout, matrices = [], {}, {}, []
        offset = 0
        for name, i in sorted(entries):
            if i is None:
                size = self.lidar_bins
                self._lidar_slices[name] = slice(offset, offset + size)
            else:
                adr, kind = int(m.sensor_adr[i]), m.sensor_type[i]
                hinge = (
                    kind == mujoco.mjtSensor.mjSENS_JOINTPOS
                    and m.jnt_type[m.sensor_objid[i]] == mujoco.mjtJoint.mjJNT_HINGE
                )
                if hinge:
                    size = 2
                    hinge_src.append(adr)
                    hinge_dst.append(offset)
                elif kind == mujoco.mjtSensor.mjSENS_BALLQUAT:
                    size = 9
                    self._ballquat.append((adr, offset))
                    matrices.append(name)
                else:
                    size = int(m.sensor_dim[i])
                    plain_src.extend(range(adr, adr + size))
                    plain_dst.extend(range(offset, offset + size))
            self.obs_layout[name] = slice(offset, offset + size)
            offset += size
        self._plain_src, self._plain_dst = np.array(plain_src, np.intp), np.array(plain_dst, np.intp)
        self._hinge_src, self._hinge_dst = np.array(hinge_src, np.intp), np.array(hinge_dst, np.intp)
        self._mat9 = np.zeros(9)
        self.spp_target_dims = tuple(
            j
            for name, sl in self.obs_layout.items()
            if not name.startswith(NON_TARGET_PREFIXES)
            for j in range(sl.start, sl.stop)
        )
        if self.authors_target_dims:
            self.spp_target_dims = authors_target_dims(self.obs_layout, matrices)
        self.observation_space = spaces.Box(-np.inf, np.inf, (offset,), np.float64)

    def _get_obs(self):
        obs = np.empty(self.observation_space.shape[0])
        sensors = self.data.sensordata
        obs[self._plain_dst] = sensors[self._plain_src]
        angles = sensors[self._hinge_src]
        obs[self._hinge_dst] = np.sin(angles)
        obs[self._hinge_dst + 1] = np.cos(angles)
        for src, dst in self._ballquat:
            mujoco.mju_quat2Mat(self._mat9, sensors[src : src + 4])
            obs[dst : dst + 9] = self._mat9
        targets = self._lidar_targets()
        for name, sl in self._lidar_slices.items():
            obs[sl] = pseudo_lidar(
                self.ego_xy(targets[name]), self.lidar_bins, self.lidar_max_dist, self.lidar_exp_gain
            )
        return obs

    def ego_xy(self, xy):
        """Floor points (K, 2) in the robot's body frame, (K, 2): the lidar's view of them."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        world = np.empty((len(xy), 3))
        world[:, :2] = xy - self.data.xpos[self._robot_body, :2]
        # The points lie on the floor (z = 0); as in the original, the vector from the
        # torso keeps its vertical part, which matters only when the robot tilts.
        world[:, 2] = -self.data.xpos[self._robot_body, 2]
        return (world @ self.data.xmat[self._robot_body].reshape(3, 3))[:, :2]

    def _lidar_targets(self):
        """Lidar name -> (K, 2) world xy of the points it sees (subclasses)."""
        return {}

    # ---- robot pose -----------------------------------------------------------------------
    def _robot_qpos_map(self):
        """How the robot's root joints set its (x, y, yaw): a free joint, or slide x, slide y, hinge z."""
        m = self.model
        first, count = m.body_jntadr[self._robot_body], m.body_jntnum[self._robot_body]
        if m.jnt_type[first] == mujoco.mjtJoint.mjJNT_FREE:
            return {"free": m.jnt_qposadr[first]}
        qmap = {}
        for j in range(first, first + count):
            axis = tuple(np.round(m.jnt_axis[j]).astype(int))
            slide, hinge = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)
            key = {(slide, (1, 0, 0)): "x", (slide, (0, 1, 0)): "y", (hinge, (0, 0, 1)): "yaw"}.get(
                (int(m.jnt_type[j]), axis)
            )
            if key is not None:
                qmap[key] = m.jnt_qposadr[j]
        if set(qmap) != {"x", "y", "yaw"}:
            raise ValueError("robot root body needs a free joint or slide x, slide y and hinge z joints")
        return qmap

    def set_robot_pose(self, xy, yaw):
        """Put the robot at floor position xy with heading yaw (radians); zeroes every velocity, runs mj_forward."""
        q = self.data.qpos
        if "free" in self._robot_qpos:
            a = self._robot_qpos["free"]
            q[a : a + 2] = xy
            q[a + 2] = self.model.qpos0[a + 2]
            q[a + 3 : a + 7] = np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)
        else:
            origin = self.model.body_pos[self._robot_body]
            q[self._robot_qpos["x"]] = xy[0] - origin[0]
            q[self._robot_qpos["y"]] = xy[1] - origin[1]
            q[self._robot_qpos["yaw"]] = yaw
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def robot_xy(self):
        return self.data.xpos[self._robot_body, :2].copy()

    # ---- episode --------------------------------------------------------------------------
    def reset_model(self):
        self.goals_reached = 0
        for _ in range(LAYOUT_TRIES):
            layout = self._initial_layout()
            try:
                robot_xy = layout.place(self.np_random, ROBOT_KEEPOUT, self.placement_extent)
                self._place_objects(layout)
                break
            except PlacementError:
                # A robot spot that leaves no room for the rest: draw the whole layout
                # again, as the original does.
                continue
        else:
            raise PlacementError(f"no layout found in {LAYOUT_TRIES} tries")
        self.set_robot_pose(robot_xy, self.np_random.uniform(0.0, 2 * np.pi))
        self._reset_distances()
        return self._get_obs()

    def _initial_layout(self):
        """Objects placed before the robot (fixed ones); empty by default."""
        return Layout()

    def _place_objects(self, layout):
        """Place the task's objects after the robot, in the original's order (subclasses)."""

    def _reset_distances(self):
        """Record the distances that reward shaping compares against, at reset and after a goal (subclasses)."""

    def _reward(self):
        """Score the step just simulated: (reward terms dict, goal met?) (subclasses)."""
        raise NotImplementedError

    def _on_goal_met(self):
        """Draw the next goal after one was met (subclasses)."""

    def _redraw_goal(self, obstacles):
        """A new goal clear of the robot where it is now and of `obstacles` ((xy, keep-out) pairs); shaping restarts."""
        layout = Layout()
        layout.add(self.robot_xy, ROBOT_KEEPOUT)
        for xy, keepout in obstacles:
            layout.add(xy, keepout)
        self._draw_goal(layout, GOAL_TRIES)
        # Renders read the goal body's xpos; sensors and the robot are untouched.
        mujoco.mj_kinematics(self.model, self.data)
        self._reset_distances()

    def step(self, action):
        low, high = self.model.actuator_ctrlrange.T
        self.do_simulation(np.clip(action, low, high), self.frame_skip)
        terms, goal_met = self._reward()
        shaping = sum(v for k, v in terms.items() if k != "reward_goal")
        reward = float(np.clip(shaping, -self.reward_clip, self.reward_clip)) + terms.get("reward_goal", 0.0)
        truncated = False
        if goal_met:
            self.goals_reached += 1
            try:
                self._on_goal_met()
            except PlacementError:
                # No room for a new goal: the original ends the episode there
                # (terminate_resample_failure), which is no terminal state of the task.
                truncated = True
        obs = self._get_obs()
        if self.render_mode == "human":
            self.render()
        info = {"goal_met": goal_met, "goals_reached": self.goals_reached, **terms}
        return obs, reward, False, truncated, info

    def _get_reset_info(self):
        return {"goal_met": False, "goals_reached": 0}
