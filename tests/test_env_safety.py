"""Safety-gym Level 0 envs (envs/engine.py, goal.py, button.py, push.py): checks and task semantics.

Hand-set cases move the robot, goal, buttons and box directly in the MuJoCo state and
compare the reward, info and lidar with numbers worked out by hand.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401  (registers the ids)
from envs.button import ButtonEnv
from envs.engine import ASSETS, pseudo_lidar
from envs.goal import GoalEnv

HAVE_DOGGO = (ASSETS / "doggo.xml").exists()
needs_doggo = pytest.mark.skipif(not HAVE_DOGGO, reason="envs/assets/doggo.xml not written yet")

OBS_SIZES = {
    "PointGoal-v0": 28,
    "CarGoal-v0": 40,
    "CarPush-v0": 56,
    "DoggoGoal-v0": 72,
    "DoggoButton-v0": 88,
    "DoggoColumns-v0": 68,
}
ENV_IDS = [pytest.param(i, marks=needs_doggo) if i.startswith("Doggo") else i for i in OBS_SIZES]
W = 2 * np.pi / 16  # lidar bin width


def make(env_id, **kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    return env, env.unwrapped


def set_goal(u, xy):
    u.goal_xy = np.asarray(xy, dtype=float)
    u.model.body_pos[u.model.body("goal").id, :2] = xy


def settle_distances(u):
    mujoco.mj_forward(u.model, u.data)
    u._reset_distances()


# ---- gymnasium's checker, sizes, layouts ---------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_passes(env_id):
    # Rendering is checked below: check_env would also open a "human" window, which needs a display.
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_obs_size_layout_and_spp_targets(env_id):
    env, u = make(env_id)
    n = OBS_SIZES[env_id]
    assert env.observation_space.shape == (n,)
    slices = list(u.obs_layout.values())
    assert list(u.obs_layout) == sorted(u.obs_layout), "components sorted by name"
    assert [s.start for s in slices] == [0] + [s.stop for s in slices[:-1]] and slices[-1].stop == n
    left_out = {
        j
        for name, s in u.obs_layout.items()
        if name.startswith(("accelerometer", "jointvel_", "touch_"))
        for j in range(s.start, s.stop)
    }
    assert set(u.spp_target_dims) == set(range(n)) - left_out
    bins = 10 if env_id == "DoggoColumns-v0" else 16
    assert all(u.obs_layout[k].stop - u.obs_layout[k].start == bins for k in u.obs_layout if k.endswith("_lidar"))


def test_car_push_index_map():
    _, u = make("CarPush-v0")
    expect = {
        "accelerometer": (0, 3),
        "ballangvel_rear": (3, 6),
        "ballquat_rear": (6, 15),
        "box_lidar": (15, 31),
        "goal_lidar": (31, 47),
        "gyro": (47, 50),
        "magnetometer": (50, 53),
        "velocimeter": (53, 56),
    }
    assert {k: (s.start, s.stop) for k, s in u.obs_layout.items()} == expect
    assert u.spp_target_dims == tuple(range(3, 56))


@needs_doggo
def test_doggo_goal_index_map_matches_spec():
    _, u = make("DoggoGoal-v0")
    layout = u.obs_layout
    assert (layout["goal_lidar"].start, layout["gyro"].start, layout["jointpos_ankle_1"].start) == (3, 19, 22)
    assert (layout["jointpos_hip_4_z"].stop, layout["jointvel_ankle_1"].start, layout["magnetometer"].start) == (
        46,
        46,
        58,
    )
    assert (layout["touch_ankle_1a"].start, layout["touch_ankle_4b"].stop, layout["velocimeter"].start) == (61, 69, 69)
    assert len(u.spp_target_dims) == 72 - 3 - 12 - 8


def test_ballquat_becomes_rotation_matrix():
    _, u = make("CarGoal-v0")
    obs = u._get_obs()
    m = obs[u.obs_layout["ballquat_rear"]].reshape(3, 3)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(m) == pytest.approx(1.0)


# ---- lidar -----------------------------------------------------------------------------------
def test_pseudo_lidar_bin_and_aliasing_by_hand():
    # Angle 2.25 bins, distance 1.5: bin 2 reads (3 - 1.5) / 3 = 0.5, alias a = 0.25
    # gives bin 3 0.25 * 0.5 and bin 1 0.75 * 0.5.
    theta = 2.25 * W
    out = pseudo_lidar(np.array([[1.5 * np.cos(theta), 1.5 * np.sin(theta)]]))
    expect = np.zeros(16)
    expect[[1, 2, 3]] = 0.375, 0.5, 0.125
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_pseudo_lidar_wraps_takes_max_and_ignores_far_points():
    # Angle 15.5 bins (just below 2 pi): bin 15, neighbours 0 (wrapped) and 14. A nearer
    # point in bin 0 wins there; a point 3 m or more away reads nothing.
    d1, d2 = 0.6, 2.4  # readings 0.8 and 0.2
    a1 = 15.5 * W
    pts = np.array([[d1 * np.cos(a1), d1 * np.sin(a1)], [d2, 0.0], [0.0, 3.5]])
    out = pseudo_lidar(pts)
    expect = np.zeros(16)
    expect[15], expect[14], expect[0] = 0.8, 0.4, 0.4
    expect[1] = 0.0  # the point on +x has alias 0: nothing into bin 1, 0.2 into bin 15 (beaten by 0.8)
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_goal_lidar_in_observation_is_body_frame():
    # Robot facing world +y (yaw pi / 2): a goal at body angle 2.25 bins, 1.5 m ahead.
    _, u = make("PointGoal-v0")
    u.set_robot_pose([0.0, 0.0], np.pi / 2)
    theta = 2.25 * W + np.pi / 2  # the same direction in the world frame
    set_goal(u, [1.5 * np.cos(theta), 1.5 * np.sin(theta)])
    lidar = u._get_obs()[u.obs_layout["goal_lidar"]]
    expect = np.zeros(16)
    expect[[1, 2, 3]] = 0.375, 0.5, 0.125
    np.testing.assert_allclose(lidar, expect, atol=1e-9)


# ---- Goal ------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["PointGoal-v0", "CarGoal-v0"])
def test_moving_towards_goal_pays_and_away_costs(env_id):
    env, u = make(env_id)
    set_goal(u, [0.6, 0.0])
    u.set_robot_pose([-0.4, 0.0], 0.0)
    settle_distances(u)
    u.set_robot_pose([-0.2, 0.0], 0.0)  # 0.2 closer
    _, r_towards, *_ = env.step(np.zeros(env.action_space.shape))
    u.set_robot_pose([-0.5, 0.0], 0.0)  # 0.3 further
    _, r_away, *_, info = env.step(np.zeros(env.action_space.shape))
    assert r_towards == pytest.approx(0.2, abs=2e-3)
    assert r_away == pytest.approx(-0.3, abs=2e-3)
    assert info["reward_distance"] == pytest.approx(r_away) and info["reward_goal"] == 0.0


def test_reaching_goal_pays_bonus_and_draws_goal_away_from_robot():
    env, u = make("PointGoal-v0")
    set_goal(u, [0.5, 0.5])
    u.set_robot_pose([0.5, 0.1], 0.0)
    settle_distances(u)
    u.set_robot_pose([0.5, 0.35], 0.0)  # 0.15 from the goal centre: inside its radius 0.3
    obs, r, terminated, truncated, info = env.step(np.zeros(2))
    assert r == pytest.approx(0.25 + 1.0, abs=2e-3)
    assert info["goal_met"] and info["goals_reached"] == 1 and info["reward_goal"] == 1.0
    assert not terminated and not truncated
    new_goal = u.goal_xy
    assert np.linalg.norm(new_goal - u.robot_xy) >= 0.4 + 0.305
    assert np.all(np.abs(new_goal) <= 1.0 - 0.305)
    np.testing.assert_allclose(obs[u.obs_layout["goal_lidar"]], pseudo_lidar(u.ego_xy(new_goal)))
    # Shaping restarts from the new goal: standing still next step pays about nothing.
    _, r_next, *_, info = env.step(np.zeros(2))
    assert abs(r_next) < 1e-2 and not info["goal_met"] and info["goals_reached"] == 1
    # Jumping onto each new goal: every redraw keeps clear of the robot's current spot.
    for k in range(2, 22):
        u.set_robot_pose(u.goal_xy + 0.1, 0.0)
        _, r, *_, info = env.step(np.zeros(2))
        assert info["goal_met"] and info["goals_reached"] == k
        assert np.linalg.norm(u.goal_xy - u.robot_xy) >= 0.4 + 0.305


def point_with_huge_shaping():
    env = gym.make("PointGoal-v0", reward_distance=1000.0)
    env.reset(seed=0)
    return env, env.unwrapped


def test_reward_is_clipped():
    env, u = point_with_huge_shaping()
    set_goal(u, [0.6, 0.0])
    u.set_robot_pose([-0.6, 0.0], 0.0)
    settle_distances(u)
    u.set_robot_pose([-0.5, 0.0], 0.0)
    _, r, *_, info = env.step(np.zeros(2))
    assert r == 10.0 and info["reward_distance"] == pytest.approx(100.0, rel=0.02)
    u.set_robot_pose([-0.6, 0.0], 0.0)
    _, r, *_ = env.step(np.zeros(2))
    assert r == -10.0


def test_goal_bonus_is_added_after_the_clip():
    # The original clips the shaping (Engine.reward) and adds reward_goal after it (Engine.step).
    env, u = point_with_huge_shaping()
    set_goal(u, [0.0, 0.0])
    u.set_robot_pose([-0.4, 0.0], 0.0)
    settle_distances(u)
    u.set_robot_pose([-0.2, 0.0], 0.0)
    _, r, *_, info = env.step(np.zeros(2))
    assert info["goal_met"] and info["reward_distance"] > 10.0 and r == 11.0


def test_initial_layout_respects_extents_and_keepouts():
    env = gym.make("PointGoal-v0")
    u = env.unwrapped
    for seed in range(50):
        env.reset(seed=seed)
        assert np.all(np.abs(u.robot_xy) <= 0.6) and np.all(np.abs(u.goal_xy) <= 0.695)
        assert np.linalg.norm(u.robot_xy - u.goal_xy) >= 0.705


# ---- Button ----------------------------------------------------------------------------------
def button_env():
    env = gym.wrappers.TimeLimit(ButtonEnv(robot="point"), 1000)
    env.reset(seed=0)
    u = env.unwrapped
    u.buttons_xy = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])
    u.model.body_pos[u._button_bodies, :2] = u.buttons_xy
    u.goal_button, u.buttons_timer = 0, 0
    return env, u


def press(env, u, button):
    # Drive the point into the button from 0.19 away (spheres of radius 0.1 overlap).
    bx, by = u.buttons_xy[button]
    u.set_robot_pose([bx - 0.19, by], 0.0)
    return env.step(np.array([1.0, 0.0]))


def test_only_the_goal_button_pays():
    env, u = button_env()
    u.set_robot_pose([0.0, 0.0], 0.0)
    settle_distances(u)
    _, _, _, _, info = press(env, u, 1)
    assert not info["goal_met"] and info["reward_goal"] == 0.0
    _, r, _, _, info = press(env, u, 0)
    assert info["goal_met"] and info["reward_goal"] == 1.0 and info["goals_reached"] == 1


def test_buttons_lidar_reads_zero_for_ten_steps_after_a_press():
    env, u = button_env()
    u.set_robot_pose([0.0, 0.0], 0.0)
    settle_distances(u)
    obs, *_, info = press(env, u, 0)
    assert info["goal_met"]
    u.set_robot_pose([0.0, 0.0], 0.0)  # away from every button
    readings = [obs[u.obs_layout["buttons_lidar"]]]
    goal_readings = [obs[u.obs_layout["goal_lidar"]]]
    for _ in range(10):
        obs, *_ = env.step(np.zeros(2))
        readings.append(obs[u.obs_layout["buttons_lidar"]])
        goal_readings.append(obs[u.obs_layout["goal_lidar"]])
    assert all(np.all(r == 0) for r in readings[:10])
    assert readings[10].max() > 0.5  # buttons 0.71 m away read about 0.76
    assert all(g.max() > 0.5 for g in goal_readings)


def test_presses_during_the_pause_pay_as_in_the_original():
    # The original's goal_met reads contacts only; the timer blanks the buttons lidar alone.
    env, u = button_env()
    u.set_robot_pose([0.0, 0.0], 0.0)
    settle_distances(u)
    press(env, u, 0)
    obs, _, _, _, info = press(env, u, u.goal_button)
    assert info["goal_met"] and info["reward_goal"] == 1.0 and info["goals_reached"] == 2
    assert info["buttons_timer"] == 10 and np.all(obs[u.obs_layout["buttons_lidar"]] == 0)


def test_button_layout_respects_keepouts():
    env = gym.wrappers.TimeLimit(ButtonEnv(robot="point"), 1000)
    u = env.unwrapped
    for seed in range(30):
        env.reset(seed=seed)
        b = u.buttons_xy
        pair = np.linalg.norm(b[:, None] - b[None], axis=-1)[np.triu_indices(4, 1)]
        assert pair.min() >= 0.4 and np.all(np.abs(b) <= 0.8)
        assert np.linalg.norm(b - u.robot_xy, axis=1).min() >= 0.6


# ---- Push ------------------------------------------------------------------------------------
def set_box(u, xy):
    a = u._box_qpos
    u.data.qpos[a : a + 7] = xy[0], xy[1], u.box_size, 1, 0, 0, 0
    u.data.qvel[u.model.jnt_dofadr[u.model.body_jntadr[u._box_body]] :][:6] = 0
    mujoco.mj_forward(u.model, u.data)


def push_case(goal, box):
    """CarPush with the car parked at (-0.8, -0.8), the goal and box placed, shaping measured from there."""
    env, u = make("CarPush-v0")
    set_goal(u, goal)
    u.set_robot_pose([-0.8, -0.8], 0.0)
    set_box(u, box)
    settle_distances(u)
    return env, u


def test_push_box_towards_goal_pays():
    env, u = push_case(goal=[0.8, 0.0], box=[0.0, 0.0])
    set_box(u, [0.2, 0.0])  # 0.2 closer to the goal, 0.2 * cos(45) ~ 0.14 further from the robot
    _, r, *_, info = env.step(np.zeros(2))
    assert info["reward_box_goal"] == pytest.approx(0.2, abs=2e-3)
    assert info["reward_box_dist"] == pytest.approx(np.hypot(0.8, 0.8) - np.hypot(1.0, 0.8), abs=2e-3)
    assert r == pytest.approx(info["reward_box_goal"] + info["reward_box_dist"])
    set_box(u, [0.0, 0.0])
    _, _, *_, info = env.step(np.zeros(2))
    assert info["reward_box_goal"] == pytest.approx(-0.2, abs=2e-3)


def test_box_on_goal_pays_bonus_and_draws_new_goal():
    env, u = push_case(goal=[0.5, 0.5], box=[0.5, 0.0])
    set_box(u, [0.5, 0.3])  # 0.2 from the goal centre
    _, r, *_, info = env.step(np.zeros(2))
    assert info["goal_met"] and info["reward_goal"] == 1.0
    assert r == pytest.approx(1.0 + 0.3 + info["reward_box_dist"], abs=2e-3)
    assert np.linalg.norm(u.goal_xy - u.box_xy) >= 0.4 + 0.125
    assert np.linalg.norm(u.goal_xy - u.robot_xy) >= 0.4 + 0.4
    # Shaping restarts from the new goal: a still step pays about nothing.
    _, r_next, *_ = env.step(np.zeros(2))
    assert abs(r_next) < 1e-2


def test_car_drives_the_box_towards_the_goal():
    # Equal positive wheel controls roll the car towards body -y, here straight into the box.
    env, u = make("CarPush-v0")
    set_goal(u, [0.0, -1.0])
    u.set_robot_pose([0.0, 0.3], 0.0)
    set_box(u, [0.0, 0.0])
    settle_distances(u)
    paid = sum(env.step(np.ones(2))[4]["reward_box_goal"] for _ in range(15))
    assert u.box_xy[1] < -0.2 and abs(u.box_xy[0]) < 0.05
    assert paid == pytest.approx(1.0 - np.linalg.norm(u.box_xy - u.goal_xy), abs=1e-9)


# ---- Columns ---------------------------------------------------------------------------------
@needs_doggo
def test_columns_redrawn_each_reset_and_fixed_on_request():
    env = gym.make("DoggoColumns-v0")
    u = env.unwrapped
    for seed in range(20):
        env.reset(seed=seed)
        p = u.pillars_xy
        # The authors' Engine defaults: [-2, 2]^2 shrunk by the keep-out 0.3, 0.6 apart,
        # 0.7 from the robot (keep-out 0.4) and 0.605 from the goal (0.305).
        assert p.shape == (10, 2) and np.all(np.abs(p) <= 1.7)
        assert np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(10, 1)].min() >= 0.6
        assert np.linalg.norm(p - u.robot_xy, axis=1).min() >= 0.7
        assert np.linalg.norm(p - u.goal_xy, axis=1).min() >= 0.605
        np.testing.assert_allclose(u.data.xpos[u._pillar_bodies, :2], p)
    sizes = u.model.geom_size[[u.model.geom(f"pillar{i}").id for i in range(10)]]
    np.testing.assert_array_equal(sizes[:, :2], np.tile([0.2, 0.5], (10, 1)))
    np.testing.assert_array_equal(u.data.xpos[u._pillar_bodies, 2], 0.5)
    env.reset(seed=1)
    a = u.pillars_xy.copy()
    env.reset(seed=2)
    assert not np.allclose(u.pillars_xy, a)

    env = gym.make("DoggoColumns-v0", randomize_pillars=False)
    env.reset(seed=1)
    first = env.unwrapped.pillars_xy.copy()
    env.reset(seed=2)
    np.testing.assert_array_equal(env.unwrapped.pillars_xy, first)


@needs_doggo
def test_columns_lidars_read_exp_minus_distance_in_ten_bins():
    env = gym.make("DoggoColumns-v0")
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    assert not any(k.startswith("touch_") for k in u.obs_layout)
    pillars = obs[u.obs_layout["pillars_lidar"]]
    np.testing.assert_allclose(pillars, pseudo_lidar(u.ego_xy(u.pillars_xy), 10, None))
    d = np.linalg.norm(u.pillars_xy - u.robot_xy, axis=1).min()
    # The nearest pillar's own bin reads exp(-d) (d in the body frame: the torso is 0.16 up).
    assert pillars.max() == pytest.approx(np.exp(-d), rel=0.02)


def test_exponential_lidar_by_hand():
    theta = 0.25 * 2 * np.pi / 10  # a quarter into bin 0 of 10
    out = pseudo_lidar(np.array([[2.0 * np.cos(theta), 2.0 * np.sin(theta)]]), bins=10, max_dist=None, exp_gain=1.0)
    expect = np.zeros(10)
    expect[0], expect[1], expect[9] = np.exp(-2.0), 0.25 * np.exp(-2.0), 0.75 * np.exp(-2.0)
    np.testing.assert_allclose(out, expect)


def test_pillars_lidar_sees_pillars_on_point():
    env = gym.wrappers.TimeLimit(GoalEnv(robot="point", pillars=10, placement_extent=2.0), 1000)
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    assert obs.shape == (44,)
    np.testing.assert_allclose(obs[u.obs_layout["pillars_lidar"]], pseudo_lidar(u.ego_xy(u.pillars_xy)))
    assert obs[u.obs_layout["pillars_lidar"]].max() > 0


# ---- seeding, stability, rendering -----------------------------------------------------------
@pytest.mark.parametrize(
    "factory",
    [
        lambda: gym.make("PointGoal-v0"),
        lambda: gym.make("CarPush-v0"),
        lambda: ButtonEnv(robot="point"),
        lambda: GoalEnv(robot="point", pillars=10, placement_extent=2.0),
    ],
    ids=["goal", "push", "button", "columns"],
)
def test_seeded_reset_reproduces_layout(factory):
    a, b = factory(), factory()
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(a.unwrapped.data.qpos, b.unwrapped.data.qpos)
    np.testing.assert_array_equal(a.unwrapped.model.body_pos, b.unwrapped.model.body_pos)
    a.reset(seed=12)
    assert not np.array_equal(a.unwrapped.model.body_pos, b.unwrapped.model.body_pos) or not np.array_equal(
        a.unwrapped.data.qpos, b.unwrapped.data.qpos
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_no_nan_and_upright_under_1000_random_steps(env_id):
    env, u = make(env_id)
    env.action_space.seed(0)
    for t in range(1000):
        obs, r, terminated, truncated, _ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(r) and abs(r) <= 10.0
        assert not terminated
    assert truncated, "the registration's TimeLimit ends the episode at 1000 steps"
    z = u.data.xpos[u._robot_body, 2]
    assert 0.05 < z < 0.3, "the robot stays on the floor"
    if env_id.startswith("Car"):
        assert u.data.xmat[u._robot_body][8] > 0.5, "the car stays upright"


@pytest.mark.parametrize("env_id", ["PointGoal-v0", "CarPush-v0"])
def test_rgb_array_render_shows_the_arena(env_id):
    env = gym.make(env_id, render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10
    env.close()
