"""SPP-RL's environments, registered with gymnasium on import.

    import envs, gymnasium as gym
    env = gym.make("AntPush-v0")

AntPush-v0 is HIRO's maze with a movable block (Nachum et al. 2018); the others
are safety-gym's Level 0 tasks (Ray et al. 2019) rebuilt on gymnasium 1.x and
the `mujoco` bindings, plus two cheap ones (PointGoal-v0, CarGoal-v0). Every env
declares, on its unwrapped instance, `obs_layout` (observation component name ->
slice, in observation order) and `spp_target_dims` (the observation dims an SPP
planner targets; ../shared/SPEC.md, "observations").
"""

from gymnasium.envs.registration import register

register(id="AntPush-v0", entry_point="envs.antpush:AntPushEnv", max_episode_steps=500)

# Safety-gym Level 0: 1000 steps an episode (SPEC.md, "Arena").
for _id, _entry, _kwargs in [
    ("PointGoal-v0", "envs.goal:GoalEnv", {"robot": "point"}),
    ("CarGoal-v0", "envs.goal:GoalEnv", {"robot": "car"}),
    ("DoggoGoal-v0", "envs.goal:GoalEnv", {"robot": "doggo"}),
    ("DoggoColumns-v0", "envs.goal:GoalEnv", {"robot": "doggo", "pillars": 10}),
    ("DoggoButton-v0", "envs.button:ButtonEnv", {"robot": "doggo"}),
    ("CarPush-v0", "envs.push:PushEnv", {"robot": "car"}),
]:
    register(id=_id, entry_point=_entry, kwargs=_kwargs, max_episode_steps=1000)
