"""Ant and Humanoid with the observations and rewards the authors' runs had (gym's -v3 envs on mujoco-py).

The authors (github MIMUW-RL/spp-rl at 939f56b, `train/mujoco/run_experiment.py`) trained on gym's `Ant-v3` and
`Humanoid-v3`. Their observation ends with the 84 external contact forces (`cfrc_ext`, 14 bodies x 6): Ant 111
dims, Humanoid 376. Under MuJoCo 2.0, which their TD3 and SAC runs used, mujoco-py never filled `cfrc_ext`, so
those dims were always zero, and so was the contact cost that gym's -v3 reward subtracts. Their released
checkpoints show it (`models/*.pkl`: min and max of those dims both 0), except the Ant SPP-DDPG one, whose
contact forces were live and clipped to [-1, 1]. gymnasium 1.x's -v4 envs compute the forces (after
mj_rnePostConstraint), so each run's observation is rebuilt here:

- `AntZeroContacts-v0`: observation: Ant-v4's 27 dims, then 84 zeros (111); reward: Ant-v4's: forward + healthy -
  control (the contact cost of zero forces is 0); their runs: SPP-TD3, SPP-SAC, TD3, SAC on Ant
- `AntContacts-v0`: observation: Ant-v4 with `use_contact_forces=True`: 27 dims, then the 84 forces clipped to [-1, 1]
  (111); reward: forward + healthy - control - 5e-4 sum(clipped forces^2); their runs: SPP-DDPG, DDPG on Ant
- `HumanoidZeroContacts-v0`: observation: Humanoid-v4's 376 dims, the last 84 (cfrc_ext) zeroed; reward: Humanoid-v4's
  (it has no contact cost); their runs: every Humanoid run

Physics: each takes `capsule_inertia`: "exact" (gymnasium's -v4 model, the -v0 ids) or "cylinder", the capsule masses
and inertias of the MuJoCo before 2.1.1 that the authors' runs had (envs/capsule_inertia.py; the -v1 ids). The Ant
weighs 0.9109 kg with exact capsules and 0.8787 kg with cylinders, the Humanoid 42.116 and 39.646 kg.
`HumanoidContactsEnv` is Humanoid-v4 as it is (live cfrc_ext) with that option, for the paper's D3G runs on MuJoCo 1.5.

The vanilla baselines' observations are inferred from their SPP counterparts (the released checkpoints are SPP
runs only). Everything else (dynamics, reset noise, termination, 1000-step episodes) is gymnasium's -v4 env.
"""

import numpy as np
from gymnasium.envs.mujoco.ant_v4 import AntEnv
from gymnasium.envs.mujoco.humanoid_v4 import HumanoidEnv
from gymnasium.spaces import Box

from envs.capsule_inertia import check_capsule_inertia, simulation

CONTACT_DIMS = 84  # cfrc_ext: 14 bodies x 6 (torque and force); both robots have 14 bodies with the world


class CapsuleInertia:
    """Mixin of a gymnasium MujocoEnv: the keyword `capsule_inertia` ("exact" or "cylinder") picks how its model's
    capsule masses and inertias are compiled (envs/capsule_inertia.py); "exact" loads the XML as gymnasium does."""

    def __init__(self, *args, capsule_inertia="exact", **kwargs):
        self.capsule_inertia = check_capsule_inertia(capsule_inertia)
        super().__init__(*args, **kwargs)

    def _initialize_simulation(self):
        if self.capsule_inertia == "exact":
            return super()._initialize_simulation()
        return simulation(self)


class AntZeroContactsEnv(CapsuleInertia, AntEnv):
    """Ant-v4 observed as the authors' MuJoCo 2.0 runs saw it: 27 dims, then 84 contact-force dims, always 0."""

    def __init__(self, **kwargs):
        super().__init__(use_contact_forces=False, **kwargs)
        self.observation_space = Box(-np.inf, np.inf, (27 + CONTACT_DIMS,), np.float64)
        self._zeros = np.zeros(CONTACT_DIMS)

    def _get_obs(self):
        return np.concatenate((super()._get_obs(), self._zeros))


class AntContactsEnv(CapsuleInertia, AntEnv):
    """Ant-v4 with its live contact forces (clipped to [-1, 1]) observed and their cost in the reward."""

    def __init__(self, **kwargs):
        super().__init__(use_contact_forces=True, **kwargs)


class HumanoidZeroContactsEnv(CapsuleInertia, HumanoidEnv):
    """Humanoid-v4 with its last 84 observation dims (cfrc_ext) zero, as under the authors' MuJoCo 2.0."""

    def _get_obs(self):
        obs = super()._get_obs()
        obs[-CONTACT_DIMS:] = 0.0
        return obs


class HumanoidContactsEnv(CapsuleInertia, HumanoidEnv):
    """Humanoid-v4 as it is (cfrc_ext live), with `capsule_inertia`: the paper's D3G runs (MuJoCo 1.5)."""
