"""capsule_inertia="cylinder" (envs/capsule_inertia.py) and the -v1 ids; gymnasium's own envs untouched."""

import json
import os
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from envs.capsule_inertia import capsule_bodies, cylinder_capsule_inertia, take_inertials
from envs.engine import ASSETS

DATA = os.path.join(os.path.dirname(__file__), "data")
GYM_ASSETS = os.path.join(os.path.dirname(gym.__file__), "envs", "mujoco", "assets")
# Each -v1 id and its -v0 (or gymnasium) twin.
V1 = {
    "AntZeroContacts-v1": "AntZeroContacts-v0",
    "AntContacts-v1": "AntContacts-v0",
    "HumanoidZeroContacts-v1": "HumanoidZeroContacts-v0",
    "HumanoidContacts-v1": "Humanoid-v4",
    "AntPush-v1": "AntPush-v0",
    "DoggoGoal-v1": "DoggoGoal-v0",
    "DoggoButton-v1": "DoggoButton-v0",
    "DoggoColumns-v1": "DoggoColumns-v0",
    "CarPush-v1": "CarPush-v0",
}


def model_of(env_id):
    return gym.make(env_id).unwrapped.model


def fields(model):
    return {k: getattr(model, k) for k in dir(model) if isinstance(getattr(model, k, None), np.ndarray)}


# inertiafromgeom="true" (antpush.xml's compiler) ignores a body's own <inertial>: the box weighs 8, not 7.
TRUE_WITH_INERTIAL = """<mujoco><compiler inertiafromgeom="true"/><worldbody>
<body name="capsule" pos="0 0 1"><freejoint/><geom type="capsule" size="0.05 0.2" density="1000"/></body>
<body name="box" pos="1 0 1"><freejoint/><inertial pos="0 0 0" mass="7" diaginertia="1 1 1"/>
  <geom type="box" size="0.1 0.1 0.1" density="1000"/></body>
<body name="empty" pos="2 0 1"/>
</worldbody></mujoco>"""


def spec_and_model(source):
    if source.endswith(".xml"):
        return mujoco.MjSpec.from_file(source), mujoco.MjModel.from_xml_path(source)
    return mujoco.MjSpec.from_string(source), mujoco.MjModel.from_xml_string(source)


@pytest.mark.parametrize(
    "source",
    [
        os.path.join(GYM_ASSETS, "humanoid.xml"),
        str(ASSETS / "doggo.xml"),
        str(ASSETS / "antpush.xml"),
        TRUE_WITH_INERTIAL,
    ],
    ids=["humanoid", "doggo", "antpush", "true-with-inertial"],
)
def test_explicit_inertials_taken_from_a_compile_reproduce_it(source):
    # The mechanism alone (no capsule replaced): every array of the model is bit for bit the plain compile's.
    spec, plain = spec_and_model(source)
    bodies = capsule_bodies(spec)
    assert bodies
    take_inertials(spec, spec.copy().compile(), bodies)
    ours, plain = fields(spec.compile()), fields(plain)
    assert [k for k in plain if not np.array_equal(plain[k], ours[k], equal_nan=True)] == []


def test_under_inertiafromgeom_true_only_the_capsules_change():
    spec = mujoco.MjSpec.from_string(TRUE_WITH_INERTIAL)
    assert cylinder_capsule_inertia(spec) == ["capsule"]
    model = spec.compile()
    plain = mujoco.MjModel.from_xml_string(TRUE_WITH_INERTIAL)
    assert model.body("box").mass[0] == plain.body("box").mass[0] == pytest.approx(8.0)  # its geom's 1000 * 0.2**3
    r, length = 0.05, 2 * 0.2 + 0.05
    assert model.body("capsule").mass[0] == pytest.approx(1000 * np.pi * r**2 * length, rel=1e-12)


def test_settotalmass_scales_the_cylinder_masses_once():
    spec = mujoco.MjSpec.from_string(
        """<mujoco><compiler settotalmass="20"/><worldbody>
        <body name="a"><freejoint/><geom type="capsule" size="0.05 0.2" density="1000"/></body>
        <body name="b" pos="1 0 0"><freejoint/><geom type="box" size="0.1 0.1 0.1" density="1000"/></body>
        </worldbody></mujoco>"""
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # MuJoCo: settotalmass is deprecated
        cylinder_capsule_inertia(spec)
        model = spec.compile()
    masses = np.array([1000 * np.pi * 0.05**2 * (0.4 + 0.05), 8.0])  # the cylinder and the box, then scaled to 20
    np.testing.assert_allclose(model.body_mass[1:], masses * 20 / masses.sum(), rtol=1e-12)


def test_fusestatic_is_refused_in_one_line():
    spec = mujoco.MjSpec.from_string(
        """<mujoco><compiler fusestatic="true"/><worldbody><body name="a"><freejoint/>
        <geom type="capsule" size="0.05 0.2"/><body name="static"><geom type="capsule" size="0.05 0.2"/></body>
        </body></worldbody></mujoco>"""
    )
    with pytest.raises(ValueError, match='^capsule_inertia="cylinder" of a model with fusestatic="true" is not'):
        cylinder_capsule_inertia(spec)


def test_a_capsule_weighs_as_a_cylinder_of_length_2h_plus_r():
    # Ant: the body aux_1 holds one capsule, fromto (0,0,0)-(0.2,0.2,0), radius 0.08, density 5 (ant.xml).
    spec = mujoco.MjSpec.from_file(os.path.join(GYM_ASSETS, "ant.xml"))
    names = cylinder_capsule_inertia(spec)
    model = spec.compile()
    assert "aux_1" in names
    r, h, rho = 0.08, np.hypot(0.2, 0.2) / 2, 5.0
    length = 2 * h + r
    mass = rho * np.pi * r**2 * length
    body = model.body("aux_1")
    assert body.mass[0] == pytest.approx(mass, rel=1e-12)
    assert sorted(body.inertia) == pytest.approx(sorted([mass * r**2 / 2, *[mass * (3 * r**2 + length**2) / 12] * 2]))
    exact = mujoco.MjModel.from_xml_path(os.path.join(GYM_ASSETS, "ant.xml")).body("aux_1").mass[0]
    assert exact == pytest.approx(rho * np.pi * r**2 * (2 * h + 4 * r / 3), rel=1e-12)  # MuJoCo >= 2.1.1


def test_a_capsule_given_by_size_and_one_with_a_mass_are_cylinders_too():
    # size="r h" (no fromto): half-length h + r/2; a geom with a mass keeps it, spread as the cylinder's inertia.
    spec = mujoco.MjSpec.from_string(
        """<mujoco><worldbody>
        <body name="a"><freejoint/><geom type="capsule" size="0.1 0.3" density="2"/></body>
        <body name="b" pos="1 0 0"><freejoint/><geom type="capsule" size="0.1 0.3" mass="0.5"/></body>
        </worldbody></mujoco>"""
    )
    assert cylinder_capsule_inertia(spec) == ["a", "b"]
    model = spec.compile()
    r, length = 0.1, 2 * 0.3 + 0.1
    assert model.body("a").mass[0] == pytest.approx(2 * np.pi * r**2 * length, rel=1e-12)
    assert model.body("b").mass[0] == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(model.body("b").inertia, 0.5 * np.array([(3 * r**2 + length**2) / 12] * 2 + [r**2 / 2]))


def test_humanoid_v1_has_the_body_masses_of_the_authors_humanoid():
    with open(os.path.join(DATA, "authors_humanoid_body_mass.json")) as f:
        authors = json.load(f)
    v1, v0 = model_of("HumanoidZeroContacts-v1"), model_of("HumanoidZeroContacts-v0")
    assert [v1.body(i).name for i in range(v1.nbody)] == authors["body_names"]
    # float32 in their checkpoints: equal to 1e-7 relative.
    np.testing.assert_allclose(v1.body_mass, authors["body_mass"], rtol=1e-7)
    # Exact capsules are 2.6-13 % heavier on the 11 bodies with a capsule; the feet (spheres) are the same.
    gap = v0.body_mass[1:] / np.array(authors["body_mass"][1:]) - 1
    assert np.sum(gap > 0.02) == 11 and np.sum(np.abs(gap) < 1e-6) == 2


@pytest.mark.parametrize("v1", sorted(V1))
def test_v1_changes_only_the_bodies_with_capsules(v1):
    new, old = model_of(v1), model_of(V1[v1])
    capsule = [
        b
        for b in range(old.nbody)
        if any(old.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in range(old.ngeom) if old.geom_bodyid[g] == b)
    ]
    others = [b for b in range(old.nbody) if b not in capsule]
    np.testing.assert_array_equal(new.body_mass[others], old.body_mass[others])
    np.testing.assert_array_equal(new.body_inertia[others], old.body_inertia[others])
    assert all(new.body_mass[capsule] < old.body_mass[capsule])
    # Shapes, contacts, joints, actuators and the time step are the -v0 model's.
    for k in ("geom_size", "geom_pos", "geom_type", "geom_friction", "jnt_range", "actuator_gear", "body_pos"):
        np.testing.assert_array_equal(getattr(new, k), getattr(old, k))
    assert new.opt.timestep == old.opt.timestep


def test_car_and_push_box_have_no_capsule():
    # CarPush-v1's physics is CarPush-v0's: car.xml and the box are boxes, cylinders and spheres.
    new, old = model_of("CarPush-v1"), model_of("CarPush-v0")
    assert mujoco.mjtGeom.mjGEOM_CAPSULE not in set(old.geom_type)
    np.testing.assert_array_equal(new.body_mass, old.body_mass)
    np.testing.assert_array_equal(new.body_inertia, old.body_inertia)


# acm_ob_idx of the authors' notebook (github MIMUW-RL/spp-rl at 939f56b, notebooks/load_and_evaluate_agents.ipynb,
# the cells of DoggoGoal, DoggoButton, CarPush, DoggoColumns), the dims their released checkpoints plan.
NOTEBOOK_ACM_OB_IDX = {
    "DoggoGoal-v1": [*range(3, 46), 58, 59, 60, 69, 70, 71],
    "DoggoButton-v1": [*range(3, 62), 74, 75, 76, 85, 86, 87],
    "CarPush-v1": list(range(3, 50)),
    "DoggoColumns-v1": [*range(3, 40), *range(52, 68)],
}


@pytest.mark.parametrize("env_id", sorted(NOTEBOOK_ACM_OB_IDX))
def test_v1_plans_the_dims_the_authors_planned(env_id):
    v1 = gym.make(env_id).unwrapped
    assert list(v1.spp_target_dims) == NOTEBOOK_ACM_OB_IDX[env_id]
    v0 = gym.make(env_id.replace("-v1", "-v0")).unwrapped
    if env_id == "CarPush-v1":  # -v0 plans the magnetometer and velocimeter too (53 dims)
        layout = v0.obs_layout
        assert list(v0.spp_target_dims) == [*range(3, 50), *range(layout["magnetometer"].start, 56)]
    else:
        assert v0.spp_target_dims == v1.spp_target_dims


def test_bad_capsule_inertia_is_refused_in_one_line():
    with pytest.raises(ValueError, match="capsule_inertia must be one of 'exact', 'cylinder', got 'old'"):
        gym.make("DoggoGoal-v0", capsule_inertia="old")


@pytest.mark.parametrize("env_id", ["Ant-v4", "Humanoid-v4"])
def test_gymnasiums_own_envs_are_untouched(env_id):
    with open(os.path.join(DATA, "gymnasium_v4_models.json")) as f:
        before = json.load(f)[env_id]
    env = gym.make(env_id)
    model = env.unwrapped.model
    np.testing.assert_allclose(model.body_mass, before["body_mass"], rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia, before["body_inertia"], rtol=1e-12)
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    observations, reward = [obs], 0.0
    for _ in range(50):
        obs, r, terminated, truncated, _ = env.step(env.action_space.sample())
        observations.append(obs)
        reward += r
        if terminated or truncated:
            observations.append(env.reset(seed=1)[0])
    # A 3 % lighter robot moves these far more than another CPU's rounding can.
    assert float(np.abs(observations).sum()) == pytest.approx(before["obs_abs_sum"], rel=1e-7)
    assert reward == pytest.approx(before["reward_sum"], rel=1e-7)


# The -v0 ids as they were before the -v1 ids came (commit 76bc232): tests/data/v0_models_76bc232.json holds, for
# each, what `v0_run` gives with the envs/ of that commit (`git archive 76bc232 envs`, imported in place of ours).
V0_IDS = [
    "AntZeroContacts-v0",
    "AntContacts-v0",
    "HumanoidZeroContacts-v0",
    "AntPush-v0",
    "DoggoGoal-v0",
    "DoggoButton-v0",
    "DoggoColumns-v0",
    "CarPush-v0",
    "PointGoal-v0",
    "CarGoal-v0",
]


def v0_run(env_id):
    """An env's body masses and inertias, and per step of a seeded 30-step random run, the sum of |obs| and of obs
    weighted 1..2 along its dims (a reordering of dims shows), and the reward."""
    env = gym.make(env_id)
    model = env.unwrapped.model
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    weights = np.linspace(1.0, 2.0, obs.size)
    steps = [[float(np.abs(obs).sum()), float(obs @ weights), 0.0]]
    for _ in range(30):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        steps.append([float(np.abs(obs).sum()), float(obs @ weights), float(reward)])
        if terminated or truncated:
            obs, _ = env.reset(seed=1)
    return {"body_mass": model.body_mass.tolist(), "body_inertia": model.body_inertia.tolist(), "steps": steps}


def test_the_v0_ids_are_what_they_were_before_the_v1_ids():
    with open(os.path.join(DATA, "v0_models_76bc232.json")) as f:
        before = json.load(f)
    assert sorted(before) == sorted(V0_IDS)
    for env_id in V0_IDS:
        now = v0_run(env_id)
        np.testing.assert_allclose(now["body_mass"], before[env_id]["body_mass"], rtol=1e-12, err_msg=env_id)
        np.testing.assert_allclose(now["body_inertia"], before[env_id]["body_inertia"], rtol=1e-12, err_msg=env_id)
        # As for gymnasium's envs above: a physics change moves these far more than another CPU's rounding can.
        np.testing.assert_allclose(now["steps"], before[env_id]["steps"], rtol=1e-7, atol=1e-9, err_msg=env_id)


@pytest.mark.parametrize("env_id", ["AntZeroContacts-v1", "AntContacts-v1", "HumanoidZeroContacts-v1"])
def test_v1_observes_what_its_v0_does(env_id):
    new, old = gym.make(env_id), gym.make(V1[env_id])
    assert new.observation_space == old.observation_space and new.action_space == old.action_space
    obs, _ = new.reset(seed=0)
    contacts = [obs[-84:]]
    for a in np.random.default_rng(0).uniform(-0.4, 0.4, (20, new.action_space.shape[0])):
        contacts.append(new.step(a)[0][-84:])
    live = np.abs(contacts).max() > 0
    assert live == (env_id == "AntContacts-v1")
