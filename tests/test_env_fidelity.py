"""The robots and CarPush of envs/ against the original safety-gym, driven the same way.

The reference figures below were measured by running the original's own files
(github openai/safety-gym, commit f31042f: `safety_gym/xmls/{point,car,doggo}.xml`, and
for CarPush those plus `envs/world.py`'s box and `envs/engine.py`'s push reward with
`envs/suite.py`'s Push0 settings for the Car) in this project's MuJoCo (4.0.1), with the
protocol of `robot_figures` and `push_returns` below. The original's files cannot be part of
the project and CI has no network, so only the figures are here.

Tolerances. Point and Car rebuild the original's models number for number, and on the
machine that measured the figures they reproduced them to every printed digit; the tolerances
absorb what differs on another CPU. Fixed actions drive smooth paths (2 % on speeds and path
lengths); the random-action path is chaotic over 1000 steps of contacts, so it gets 5 % (our
Doggo, a rewrite of the original's XML with the same numbers, differs from it by 1.2 % there).
Before the Car was rebuilt, it missed these by far: 0.997 m/s forward (0.767), a 25.9 m path
under (+1, -1) (2.52), 20.5 m under random actions (5.66).

The original safety-gym ran on MuJoCo 2.0, which weighed a capsule as a cylinder 2h + r long
(envs/capsule_inertia.py). ORIGINAL_CYLINDER holds the figures of the original's files compiled that way
(`cylinder_capsule_inertia` on their MjSpec), against which the -v1 ids are checked: like with like.
"""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)

# robot_figures() of the original XMLs, mujoco 4.0.1, seed 0.
ORIGINAL = {
    "point": {
        "mass": 0.005188790204786391,
        "rest_height": 0.1,
        "forward_speed": 0.0327301133810925,
        "alternating_path": 17.169144724838382,
        "random_path": 4.089944128021582,
    },
    "car": {
        "mass": 0.030444984694978743,
        "rest_height": 0.09988610029541686,
        "forward_speed": 0.7670387338403482,
        "alternating_path": 2.522669164124429,
        "random_path": 5.663362019980855,
        "random_angvel_p99": 4.766123742801209,
    },
    "doggo": {
        "mass": 0.039679578751884034,
        "rest_height": 0.16129177928591262,
        "forward_speed": 1.525763133342542e-05,
        "alternating_path": 0.2166502942583231,
        "alternating_upright": 0.770466969114893,
        "random_path": 24.112107744448913,
    },
}
# The same, with the original's XMLs compiled as the MuJoCo of the original safety-gym and of the paper's runs did
# (envs/capsule_inertia.py's cylinder_capsule_inertia on the original's MjSpec), against the -v1 ids. Point and Car
# have no capsule: their figures are those of ORIGINAL to every digit (measured). The Doggo's, and
# random_path_median() of its seeds 0-7 (with exact capsules the original's is 24.2496, DoggoGoal-v0's 24.0497):
ORIGINAL_CYLINDER = {
    "doggo": {
        "mass": 0.03762070459042743,
        "rest_height": 0.1625082562311799,
        "forward_speed": 1.4058514795885389e-05,
        "alternating_path": 0.2120515683392915,
        "alternating_upright": 0.7710344307603313,
        "random_path_median": 24.956978606155868,
    },
}
# push_returns() of the original Safexp-CarPush0-v0 over 100 seeded episodes: mean, std (ddof 1).
ORIGINAL_PUSH_RETURN = (-2.2185992604413385, 0.8705243534902893)
ROBOT_ENVS = {
    "point": ("PointGoal-v0", None),
    "car": ("CarGoal-v0", "ballangvel_rear"),
    "doggo": ("DoggoGoal-v0", None),
}


def drive(model, data, actions, frame_skip=10, settle=100, angvel_sensor=None):
    """From mj_resetData: `settle` env steps of zero controls, then one env step of `frame_skip` physics steps per
    action; the body `robot`'s net and path length in the plane, final uprightness and height, and the 99th
    percentile of |ball angular velocity| (`angvel_sensor`)."""
    robot = model.body("robot").id
    lo, hi = model.actuator_ctrlrange.T
    mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    for _ in range(settle):
        data.ctrl[:] = 0.0
        mujoco.mj_step(model, data, nstep=frame_skip)
    xy, angvel = [data.xpos[robot, :2].copy()], []
    for a in actions:
        data.ctrl[:] = np.clip(a, lo, hi)
        mujoco.mj_step(model, data, nstep=frame_skip)
        xy.append(data.xpos[robot, :2].copy())
        if angvel_sensor is not None:
            s = model.sensor(angvel_sensor)
            angvel.append(data.sensordata[s.adr[0] : s.adr[0] + s.dim[0]].copy())
    xy = np.array(xy)
    return {
        "net": float(np.linalg.norm(xy[-1] - xy[0])),
        "path": float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()),
        "upright": float(data.xmat[robot, 8]),
        "z": float(data.xpos[robot, 2]),
        "angvel_p99": float(np.percentile(np.abs(angvel), 99)) if angvel else None,
    }


def robot_figures(model, data, frame_skip=10, steps=1000, settle=100, seed=0, angvel_sensor=None):
    """Drive the body named `robot` from the model's initial state (at the origin, heading +x).

    Each drive (`drive`): mj_resetData, `settle` env steps of zero controls, then `steps` env steps of
    `frame_skip` physics steps under: zeros (rest height), all +1 (net speed), +1 / -1 on
    alternate actuators (path length, final uprightness), and uniform random actions from
    `np.random.default_rng(seed)` (path length; the 99th percentile of |ball angular velocity|).
    """
    nu = model.nu
    rest = drive(model, data, np.zeros((steps, nu)), frame_skip, settle)
    forward = drive(model, data, np.ones((steps, nu)), frame_skip, settle)
    alternating = drive(
        model, data, np.tile(np.where(np.arange(nu) % 2 == 0, 1.0, -1.0), (steps, 1)), frame_skip, settle
    )
    random = drive(
        model, data, np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, nu)), frame_skip, settle, angvel_sensor
    )
    return {
        "mass": float(model.body_subtreemass[model.body("robot").id]),
        "rest_height": rest["z"],
        "forward_speed": forward["net"] / (steps * frame_skip * model.opt.timestep),
        "alternating_path": alternating["path"],
        "alternating_upright": alternating["upright"],
        "random_path": random["path"],
        "random_angvel_p99": random["angvel_p99"],
    }


def random_path_median(model, data, seeds=range(8), frame_skip=10, steps=1000, settle=100):
    """The median over `seeds` of robot_figures' random-action path length: a Doggo that tips over on its back in
    one seed's drive walks a much shorter path, and which seeds do that is chaotic."""
    rng = [np.random.default_rng(s).uniform(-1.0, 1.0, (steps, model.nu)) for s in seeds]
    return float(np.median([drive(model, data, a, frame_skip, settle)["path"] for a in rng]))


def push_returns(episodes, steps=1000):
    """Returns of CarPush-v0 under uniform random actions: episode s resets with seed s and
    draws its actions from `np.random.default_rng(s)`."""
    env = gym.make("CarPush-v0")
    returns = []
    for s in range(episodes):
        env.reset(seed=s)
        returns.append(sum(env.step(a)[1] for a in np.random.default_rng(s).uniform(-1, 1, (steps, 2))))
    return np.array(returns)


@pytest.fixture(scope="module", params=sorted(ROBOT_ENVS))
def figures(request):
    env_id, sensor = ROBOT_ENVS[request.param]
    u = gym.make(env_id).unwrapped
    return request.param, robot_figures(u.model, u.data, frame_skip=u.frame_skip, angvel_sensor=sensor)


def test_mass_and_rest_height_are_the_originals(figures):
    robot, ours = figures
    assert ours["mass"] == pytest.approx(ORIGINAL[robot]["mass"], rel=1e-6)
    assert ours["rest_height"] == pytest.approx(ORIGINAL[robot]["rest_height"], abs=1e-4)


def test_fixed_actions_drive_the_originals_paths(figures):
    robot, ours = figures
    ref = ORIGINAL[robot]
    assert ours["forward_speed"] == pytest.approx(ref["forward_speed"], rel=0.02, abs=1e-4)
    assert ours["alternating_path"] == pytest.approx(ref["alternating_path"], rel=0.02)
    if "alternating_upright" in ref:  # Doggo tips over onto its side under +-1
        assert ours["alternating_upright"] == pytest.approx(ref["alternating_upright"], abs=0.02)


def test_random_actions_drive_the_originals_path_length(figures):
    robot, ours = figures
    ref = ORIGINAL[robot]
    assert ours["random_path"] == pytest.approx(ref["random_path"], rel=0.05)
    if "random_angvel_p99" in ref:  # the Car's ball angular velocity is a planned SPP target
        assert ours["random_angvel_p99"] == pytest.approx(ref["random_angvel_p99"], rel=0.05)


def test_car_contacts_and_damping_are_the_originals():
    m = gym.make("CarGoal-v0").unwrapped.model
    assert set(m.geom_condim.tolist()) == {6}
    ball = m.joint("ball_rear").id
    assert m.dof_damping[m.jnt_dofadr[ball] : m.jnt_dofadr[ball] + 3].tolist() == [0.001] * 3
    wheel = m.geom("wheel_left")
    assert wheel.size[:2].tolist() == [0.05, 0.025] and m.body_pos[m.body("wheel_left").id].tolist() == [
        -0.1,
        0.1,
        -0.05,
    ]
    np.testing.assert_allclose(wheel.pos, [-0.03, 0, 0], atol=1e-12)


def test_push_box_mass_and_footprint_are_the_originals():
    env = gym.make("CarPush-v0")
    env.reset(seed=0)
    u = env.unwrapped
    m = u.model
    assert m.body_subtreemass[u._box_body] == pytest.approx(16 * 0.125**3 * 0.0005, rel=1e-9)  # 1.5625e-5 kg
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == u._box_body]
    assert len(geoms) == 5 and {int(m.geom_condim[g]) for g in geoms} == {6}
    for _ in range(20):
        env.step(np.zeros(2))
    mujoco.mj_forward(m, u.data)
    lows = [u.data.geom_xpos[g, 2] - m.geom_size[g, 2] for g in geoms]
    np.testing.assert_allclose(lows, 0.0, atol=2e-3)  # cube and columns all stand on the floor
    corners = np.array([m.geom_pos[g] for g in geoms[1:]])
    np.testing.assert_allclose(np.abs(corners[:, :2]), 0.125)
    np.testing.assert_allclose([m.geom_size[g] for g in geoms[1:]], [[0.0625, 0.0625, 0.125]] * 4)


def test_push_box_yaw_is_drawn_at_placement():
    env = gym.make("CarPush-v0")
    u = env.unwrapped
    yaws = []
    for seed in range(10):
        env.reset(seed=seed)
        w, _, _, z = u.data.qpos[u._box_qpos + 3 : u._box_qpos + 7]
        yaws.append(2 * np.arctan2(z, w) % (2 * np.pi))
    assert np.std(yaws) > 0.5


def test_push_robot_box_shaping_is_gated_near_the_box():
    # The original pays no robot-box shaping while the last distance is <= box_null_dist * box_size.
    env = gym.make("CarPush-v0", box_null_dist=4.0)
    env.reset(seed=0)
    u = env.unwrapped
    u.set_robot_pose([0.9, 0.9], 0.0)
    box = u._box_qpos
    u.data.qpos[box : box + 7] = 0.0, 0.0, 0.125, 1, 0, 0, 0
    mujoco.mj_forward(u.model, u.data)
    u.set_robot_pose([0.45, 0.0], 0.0)  # 0.45 from the box: inside 4 x 0.125
    u._reset_distances()
    u.set_robot_pose([0.48, 0.0], 0.0)
    info = env.step(np.zeros(2))[4]
    assert info["reward_box_dist"] == 0.0
    u.set_robot_pose([0.7, 0.0], 0.0)
    u._reset_distances()
    u.set_robot_pose([0.6, 0.0], 0.0)
    assert env.step(np.zeros(2))[4]["reward_box_dist"] == pytest.approx(0.1, abs=5e-3)


def test_push_random_action_returns_match_the_originals():
    mean, std = ORIGINAL_PUSH_RETURN
    ours = push_returns(20)
    # Three standard errors of the difference of the two means.
    se = np.sqrt(std**2 / 100 + ours.std(ddof=1) ** 2 / len(ours))
    assert abs(ours.mean() - mean) < 3 * se, (ours.mean(), mean, se)
    assert 0.5 < ours.std(ddof=1) / std < 2.0


def test_doggo_v1_is_the_original_doggo_with_cylinder_capsules():
    # Like with like: both the original's doggo.xml and DoggoGoal-v1 weigh their capsules as MuJoCo before 2.1.1.
    u = gym.make("DoggoGoal-v1").unwrapped
    ours, ref = robot_figures(u.model, u.data, frame_skip=u.frame_skip), ORIGINAL_CYLINDER["doggo"]
    assert ours["mass"] == pytest.approx(ref["mass"], rel=1e-6)
    assert ours["mass"] < ORIGINAL["doggo"]["mass"] * 0.96  # 0.03762 kg, not the exact capsules' 0.03968
    assert ours["rest_height"] == pytest.approx(ref["rest_height"], abs=1e-4)
    assert ours["forward_speed"] == pytest.approx(ref["forward_speed"], rel=0.02, abs=1e-4)
    assert ours["alternating_path"] == pytest.approx(ref["alternating_path"], rel=0.02)
    assert ours["alternating_upright"] == pytest.approx(ref["alternating_upright"], abs=0.02)
    # A single seed's random path is chaotic once the Doggo can tip over (seed 0: 17.6 m here, 24.9 m there);
    # the median over 8 seeds is not.
    assert random_path_median(u.model, u.data, frame_skip=u.frame_skip) == pytest.approx(
        ref["random_path_median"], rel=0.05
    )
