"""AntPush-v0: gymnasium's checker, then the task's semantics on hand-set states."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401  registers AntPush-v0

GOAL = np.array([0.0, 19.0])


@pytest.fixture
def env():
    env = gym.make("AntPush-v0")
    env.reset(seed=0)
    yield env
    env.close()


def place_ant(env, x, y, vx=0.0, vy=0.0):
    """Torso at (x, y, 0.75) in the XML's leg pose, at rest but for (vx, vy); the block in its cell."""
    u = env.unwrapped
    qpos, qvel = u.init_qpos.copy(), u.init_qvel.copy()
    qpos[:2] = x, y
    qvel[:2] = vx, vy
    u.set_state(qpos, qvel)


def step_zero(env, n=1):
    for _ in range(n):
        out = env.step(np.zeros(8, dtype=np.float32))
    return out


def block_xy(env):
    return env.unwrapped.data.qpos[15:17].copy()


def test_gymnasium_check_env_passes():
    with pytest.warns(UserWarning):  # the checker's advice on unbounded Box spaces and a +-30 action range
        check_env(gym.make("AntPush-v0").unwrapped, skip_render_check=True)


def test_rgb_array_shows_the_maze_from_above():
    # A fresh interpreter: MUJOCO_GL is read when mujoco's GL is first set up.
    code = (
        "import envs, gymnasium as gym\n"
        "env = gym.make('AntPush-v0', render_mode='rgb_array'); env.reset(seed=0)\n"
        "img = env.render(); h, w, _ = img.shape; c = img[h // 2, w // 2].astype(int)\n"
        "print(h, w, c[0], c[1], c[2])\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "MUJOCO_GL": "egl"},
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    if result.returncode != 0:
        pytest.skip(f"no EGL rendering here: {result.stderr.strip().splitlines()[-1:]}")
    h, w, r, g, b = map(int, result.stdout.split())
    assert (h, w) == (480, 480)
    # The top camera looks down on the maze centre (0, 8), where the red block B sits.
    assert r > 2 * g and r > 2 * b


def test_observation_is_32_dims_in_the_declared_layout(env):
    u = env.unwrapped
    assert env.observation_space.shape == (32,)
    assert list(u.obs_layout) == ["qpos", "qvel", "time", "goal"]
    covered = np.concatenate([np.arange(32)[s] for s in u.obs_layout.values()])
    np.testing.assert_array_equal(covered, np.arange(32))
    assert u.spp_target_dims == tuple(range(30))
    obs, *_ = step_zero(env, 3)
    np.testing.assert_array_equal(obs[u.obs_layout["qpos"]], u.data.qpos[:15])
    np.testing.assert_array_equal(obs[u.obs_layout["qvel"]], u.data.qvel[:14])
    assert obs[u.obs_layout["time"]] == pytest.approx([0.003])
    np.testing.assert_array_equal(obs[u.obs_layout["goal"]], GOAL)


def test_reset_noise_is_on_the_ant_only(env):
    u = env.unwrapped
    obs, _ = env.reset(seed=5)
    assert obs[29] == 0.0
    np.testing.assert_array_equal(u.data.qpos[15:], 0.0)
    np.testing.assert_array_equal(u.data.qvel[14:], 0.0)
    qpos_noise = u.data.qpos[:15] - u.init_qpos[:15]
    assert np.all(np.abs(qpos_noise) <= 0.1) and np.all(qpos_noise != 0.0)
    assert 0.0 < np.std(u.data.qvel[:14]) < 0.3


@pytest.mark.parametrize(
    "x, y, distance, success",
    [
        (0.0, 0.0, 19.0, False),
        (-8.0, 8.0, np.hypot(8.0, 11.0), False),
        (0.0, 13.9, 5.1, False),
        (0.0, 14.1, 4.9, True),
        (0.0, 16.0, 3.0, True),
    ],
)
def test_reward_is_minus_distance_and_success_within_5(env, x, y, distance, success):
    place_ant(env, x, y)
    _, reward, terminated, truncated, info = step_zero(env)
    # With zero torques and no velocity the torso drops straight down: its (x, y) stays put.
    assert reward == pytest.approx(-distance, abs=1e-3)
    assert info["distance"] == pytest.approx(distance, abs=1e-3)
    assert info["reward_distance"] == reward
    assert info["success"] is success
    assert not terminated and not truncated


def test_moving_towards_the_goal_raises_the_reward(env):
    place_ant(env, 0.0, 0.0)
    _, before, *_ = step_zero(env)
    for vy, sign in [(2.0, 1.0), (-2.0, -1.0)]:  # +y is towards (0, 19)
        place_ant(env, 0.0, 0.0, vy=vy)
        _, after, *_ = step_zero(env)
        assert sign * (after - before) > 0.1


def test_the_block_slides_when_the_ant_is_pushed_against_it(env):
    u = env.unwrapped
    torso = u.model.body("torso").id
    place_ant(env, -5.2, 8.0)  # cell (2, 1), the legs' tips just short of B's face at x = -3.96
    step_zero(env, 10)
    resting = block_xy(env)
    np.testing.assert_allclose(resting, 0.0, atol=1e-6)  # nothing touches B: it stays in its cell
    # More than the ~9 N of floor friction on the ant's feet, so that the ant does slide into B.
    u.data.xfrc_applied[torso, 0] = 12.0
    step_zero(env, 50)
    dx, dy = block_xy(env) - resting
    assert dx > 4.0 and abs(dy) < 0.01  # through the free cell (2, 3), guided by the walls beside it
    assert dx < 8.04 + 0.2  # up to wall (2, 4), face at x = 12, which holds it (soft contact: a few cm in)


def test_walls_hold_the_ant(env):
    u = env.unwrapped
    torso = u.model.body("torso").id
    place_ant(env, 0.0, 0.0)
    u.data.xfrc_applied[torso, 0] = 10.0  # towards wall (row 1, col 3), whose face is at x = 4
    xs = [step_zero(env)[0][0] for _ in range(50)]
    assert max(xs) < 3.8  # the torso sphere (radius 0.25) gets at most 5 cm into the wall
    assert xs[-1] > 2.5  # and it did get there


def test_walls_hold_the_block(env):
    u = env.unwrapped
    block = u.model.body("block").id
    u.data.xfrc_applied[block, 0] = -2.0  # left through free cell (2, 1) into wall (2, 0), face at x = -12
    xs = []
    for _ in range(150):
        step_zero(env)
        xs.append(block_xy(env)[0])
    assert min(xs) > -8.04 - 0.1  # B's left face (at -3.96 + x) stays out of the wall
    assert xs[-1] < -7.5  # and B did travel the whole free cell


def test_no_nan_and_truncation_at_500_under_random_actions():
    env = gym.make("AntPush-v0")
    env.reset(seed=1)
    env.action_space.seed(1)
    ends = []
    for t in range(1, 1001):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert not terminated
        if truncated:
            ends.append(t)
            env.reset()
    assert ends == [500, 1000]


def test_same_seed_gives_the_same_trajectory():
    actions = np.random.default_rng(0).uniform(-30, 30, size=(50, 8)).astype(np.float32)
    trajectories = []
    for seed in (7, 7, 8):
        env = gym.make("AntPush-v0")
        obs, _ = env.reset(seed=seed)
        trajectories.append(np.stack([obs] + [env.step(a)[0] for a in actions]))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])
    assert not np.array_equal(trajectories[0][0], trajectories[2][0])


MAP = ["11111", "10r11", "10B01", "11011", "11111"]


def test_wall_boxes_are_exactly_the_wall_cells_of_the_map():
    # The walls may merge cells into larger boxes; their union must still be the map's wall cells,
    # without overlaps (an overlap would double the contacts there).
    m = gym.make("AntPush-v0").unwrapped.model
    walls = [g for g in range(m.ngeom) if m.geom(g).name.startswith("wall")]
    boxes = [(m.geom_pos[g] + m.body_pos[m.geom_bodyid[g]], m.geom_size[g]) for g in walls]
    for centre, size in boxes:
        assert centre[2] == 2.0 and size[2] == 2.0
    # Sample each cell on a grid strictly inside it; each sample lies in one box or in none.
    offsets = np.linspace(-3.5, 3.5, 5)
    for i, row in enumerate(MAP):
        for j, cell in enumerate(row):
            for dx in offsets:
                for dy in offsets:
                    p = np.array([8 * j - 16 + dx, 8 * i - 8 + dy])
                    inside = sum(bool(np.all(np.abs(p - c[:2]) < s[:2])) for c, s in boxes)
                    assert inside == (1 if cell == "1" else 0), (i, j, dx, dy)
    assert sum(4 * s[0] * s[1] for _, s in boxes) == pytest.approx(19 * 64)  # no box reaches outside the maze
