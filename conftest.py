"""Test fixtures: tiny registered envs whose behaviour the tests know exactly."""

import os
import signal

import gymnasium as gym
import numpy as np
import pytest


class ToyPointEnv(gym.Env):
    """A 1-D point mass: obs (x, v, goal), action a force in [-2, 2], reward -|x - goal|.

    It declares spp_target_dims = (0, 1): the goal is constant and not planned. With
    terminate_at set, the episode terminates once |x| exceeds it; nan_after makes the
    observation NaN once this instance has taken that many steps in all (non-finite checks).
    """

    metadata = {"render_modes": []}
    spp_target_dims = (0, 1)

    def __init__(self, terminate_at=None, nan_after=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.terminate_at, self.nan_after, self.total_steps = terminate_at, nan_after, 0

    def _obs(self):
        obs = np.array([self.x, self.v, 0.5])
        return obs * np.nan if self.nan_after is not None and self.total_steps >= self.nan_after else obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.v, self.t = float(self.np_random.uniform(-0.1, 0.1)), 0.0, 0
        return self._obs(), {}

    def step(self, action):
        self.v = 0.9 * self.v + 0.1 * float(np.clip(action[0], -2, 2))
        self.x += self.v
        self.t += 1
        self.total_steps += 1
        terminated = self.terminate_at is not None and abs(self.x) > self.terminate_at
        return self._obs(), -abs(self.x - 0.5), bool(terminated), False, {}


gym.register("ToyPoint-v0", entry_point=ToyPointEnv, max_episode_steps=25)
gym.register("ToyPointTerminating-v0", entry_point=ToyPointEnv, max_episode_steps=25, kwargs={"terminate_at": 1.0})
gym.register("ToyPointNaN-v0", entry_point=ToyPointEnv, max_episode_steps=25, kwargs={"nan_after": 300})


class SelfKilling(gym.Wrapper):
    """An env that SIGKILLs its own process inside env step $SPP_KILL_AT_STEP of the first instance a process
    makes (the scripts' training env): a kill point no code in the scripts can see coming. $SPP_TERM_AT_STEP sends
    SIGTERM there instead, a stop request the run answers at the end of that step."""

    instances = 0

    def __init__(self, env):
        super().__init__(env)
        SelfKilling.instances += 1
        kill_at = os.environ.get("SPP_KILL_AT_STEP") or os.environ.get("SPP_TERM_AT_STEP")
        self.signal = signal.SIGKILL if os.environ.get("SPP_KILL_AT_STEP") else signal.SIGTERM
        self.kill_at = int(kill_at) if kill_at and SelfKilling.instances == 1 else None
        self.steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps == self.kill_at:
            os.kill(os.getpid(), self.signal)
        return self.env.step(action)


def self_killing(env_id, **kwargs):
    return SelfKilling(gym.make(env_id, **kwargs).unwrapped)  # kwargs: a script's --env-kwargs


# `--env conftest:KillablePendulum-v0` in a script's command line: gymnasium imports this module first
gym.register("KillablePendulum-v0", entry_point=self_killing, kwargs={"env_id": "Pendulum-v1"}, max_episode_steps=200)
gym.register("KillableHopper-v4", entry_point=self_killing, kwargs={"env_id": "Hopper-v4"}, max_episode_steps=1000)


@pytest.fixture(autouse=True)
def one_torch_thread():
    import torch

    torch.set_num_threads(1)


# The tiers (README.md, docs/testing.md). `serial`: the tests that must have the machine to themselves, run by
# the test command after its parallel phase: those marked `serial` (the learning checks that run two trainings at once),
# the SLURM tests and those marked `timing` (they wait on wall-clock deadlines that a loaded machine can miss). The
# learning checks of d3g.py and hiro.py run one training each and share the machine like any other test. `quick`:
# every test but the learning checks, the SLURM tests and those marked `slow` (the long identity and reference runs).
SERIAL_MARKERS = {"serial", "slurm", "timing"}
NOT_QUICK_MARKERS = {"learning", "slurm", "slow"}


@pytest.hookimpl(tryfirst=True)  # before -m selects on the markers added here
def pytest_collection_modifyitems(config, items):
    # the learning checks first: in the parallel phase their files, the longest, start at once, not at the end
    items.sort(key=lambda item: item.get_closest_marker("learning") is None)
    for item in items:
        names = {mark.name for mark in item.iter_markers()}
        if names & SERIAL_MARKERS:
            item.add_marker(pytest.mark.serial)
        if not names & NOT_QUICK_MARKERS:
            item.add_marker(pytest.mark.quick)
