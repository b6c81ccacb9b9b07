"""SPP-RL's environments, registered with gymnasium on import.

    import envs, gymnasium as gym
    env = gym.make("AntPush-v0")

AntPush-v0 is HIRO's maze with a movable block (Nachum et al. 2018);
AntZeroContacts-v0, AntContacts-v0 and HumanoidZeroContacts-v0 are gymnasium's Ant-v4
and Humanoid-v4 with the observations the authors' runs had (envs/mujoco_authors.py); the others
are safety-gym's Level 0 tasks (Ray et al. 2019; github openai/safety-gym at
f31042f) rebuilt on gymnasium 1.x and the `mujoco` bindings, the authors'
DoggoColumns (github MIMUW-RL/spp-rl at 939f56b), plus two cheap ones
(PointGoal-v0, CarGoal-v0). Every env declares, on its unwrapped instance,
`obs_layout` (observation component name -> slice, in observation order) and
`spp_target_dims` (the observation dims an SPP planner targets).

The -v1 ids are the paper's tasks with the physics of the paper's runs: capsule masses and inertias as MuJoCo
before 2.1.1 computed them (`capsule_inertia="cylinder"`, envs/capsule_inertia.py), and on the safety tasks the
dims the authors' training planned (`authors_target_dims=True`; it differs from -v0 on CarPush only). The -v0
ids are unchanged. HumanoidContacts-v1 is Humanoid-v4 with that physics (the paper's D3G runs).
"""

from gymnasium.envs.registration import register

register(id="AntPush-v0", entry_point="envs.antpush:AntPushEnv", max_episode_steps=500)

# Ant and Humanoid observed as the authors' runs saw them (envs/mujoco_authors.py).
for _id, _entry in [
    ("AntZeroContacts-v0", "AntZeroContactsEnv"),
    ("AntContacts-v0", "AntContactsEnv"),
    ("HumanoidZeroContacts-v0", "HumanoidZeroContactsEnv"),
]:
    register(id=_id, entry_point=f"envs.mujoco_authors:{_entry}", max_episode_steps=1000)
    register(
        id=_id.replace("-v0", "-v1"),
        entry_point=f"envs.mujoco_authors:{_entry}",
        kwargs={"capsule_inertia": "cylinder"},
        max_episode_steps=1000,
    )
register(
    id="HumanoidContacts-v1",
    entry_point="envs.mujoco_authors:HumanoidContactsEnv",
    kwargs={"capsule_inertia": "cylinder"},
    max_episode_steps=1000,
)
register(
    id="AntPush-v1",
    entry_point="envs.antpush:AntPushEnv",
    kwargs={"capsule_inertia": "cylinder"},
    max_episode_steps=500,
)

# Safety-gym Level 0: 1000 steps an episode (the Engine's num_steps).
for _id, _entry, _kwargs in [
    ("PointGoal-v0", "envs.goal:GoalEnv", {"robot": "point"}),
    ("CarGoal-v0", "envs.goal:GoalEnv", {"robot": "car"}),
    ("DoggoGoal-v0", "envs.goal:GoalEnv", {"robot": "doggo"}),
    # The authors' Engine config: everything not set here is the safety-gym Engine's default.
    (
        "DoggoColumns-v0",
        "envs.goal:GoalEnv",
        {
            "robot": "doggo",
            "pillars": 10,
            "placement_extent": 2.0,
            "lidar_bins": 10,
            "lidar_max_dist": None,
            "exclude_sensors": ("touch_",),
        },
    ),
    ("DoggoButton-v0", "envs.button:ButtonEnv", {"robot": "doggo"}),
    ("CarPush-v0", "envs.push:PushEnv", {"robot": "car"}),
]:
    register(id=_id, entry_point=_entry, kwargs=_kwargs, max_episode_steps=1000)
    if _id not in ("PointGoal-v0", "CarGoal-v0"):  # the paper's tasks: the physics and the plan of its runs
        register(
            id=_id.replace("-v0", "-v1"),
            entry_point=_entry,
            kwargs={**_kwargs, "capsule_inertia": "cylinder", "authors_target_dims": True},
            max_episode_steps=1000,
        )
