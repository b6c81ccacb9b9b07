"""What a checkpoint costs with a 1M-transition Ant-v4 buffer: seconds and disk, at several fill levels.

    python benchmarks/checkpoint_cost.py                      # SPP-TD3's agent, Ant-v4 dims, 1M buffer
    python benchmarks/checkpoint_cost.py --script spp_sac.py --every 5000

It fills a ReplayBuffer of the script (Ant-v4's 27 obs and 8 action dims, 1000-step episodes) with random
transitions and takes a checkpoint every --every steps, as a run with --checkpoint-every does, with the agent's
full state (networks, Adam moments) and the RNGs. It prints the time of the checkpoints taken at a few fill
levels (each writes the --every rows stored since the one before), the size of the checkpoint directory, and
the time to load it all back, which is what a resume pays once.
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@dataclass
class Args:
    script: str = "spp_td3.py"
    """which script's buffer, agent and checkpoint code"""
    env: str = "Ant-v4"
    """env whose dims the buffer and agent take"""
    capacity: int = 1_000_000
    """buffer capacity (Table 3: the run's 1M steps)"""
    every: int = 10_000
    """rows between checkpoints (--checkpoint-every's default)"""
    out: str = ""
    """checkpoint directory's parent; default a new temporary directory (deleted after)"""


def du(path: str) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(path) for f in files)


def main(args: Args) -> None:
    torch.set_num_threads(1)
    spp = importlib.import_module(args.script.removesuffix(".py"))
    env = gym.make(args.env)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    run_args = spp.resolve_args(spp.Args(env=args.env, total_timesteps=args.capacity))
    agent = spp.SPPTD3 if hasattr(spp, "SPPTD3") else spp.SPPDDPG if hasattr(spp, "SPPDDPG") else spp.SPPSAC
    agent = agent(run_args, obs_dim, env.action_space, list(range(obs_dim)), torch.device("cpu"))
    buffer = spp.harness.ReplayBuffer(args.capacity, obs_dim, action_dim, "stop", torch.device("cpu"))
    out = args.out or tempfile.mkdtemp(prefix="spp-checkpoint-cost-")
    checkpoints = spp.harness.Checkpoints(out, spp.__name__)
    rng = np.random.default_rng(0)
    block_obs = rng.normal(size=(args.every, obs_dim))
    block_actions = rng.uniform(-1, 1, size=(args.every, action_dim)).astype(np.float32)
    report = {args.every, args.capacity // 2, args.capacity}
    print(
        f"{args.script}, {args.env} dims ({obs_dim} obs, {action_dim} actions), buffer of {args.capacity} "
        f"transitions, a checkpoint every {args.every} steps"
    )
    print(f"{'stored':>9}  {'checkpoint s':>12}  {'written MB':>10}  {'checkpoint dir MB':>17}")
    while buffer.added < args.capacity:
        for k in range(min(args.every, args.capacity - buffer.added)):
            ended = (buffer.added + 1) % 1000 == 0
            buffer.add(block_obs[k], block_actions[k], 0.0, block_obs[(k + 1) % args.every], ended, False)
        began = time.perf_counter()
        state = {
            "step": buffer.added,
            "agent": spp.harness.agent_state(agent),
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},
        }
        checkpoints.save(state, {"replay": buffer})
        seconds = time.perf_counter() - began
        if buffer.added in report:
            chunk = os.path.join(checkpoints.chunk_dir, checkpoints.chunks["replay"][-1][0])
            written = os.path.getsize(checkpoints.state_path) + os.path.getsize(chunk)
            print(
                f"{buffer.added:>9}  {seconds:>12.3f}  {written / 1e6:>10.1f}  {du(checkpoints.dir) / 1e6:>17.1f}",
                flush=True,
            )
    began = time.perf_counter()
    rebuilt = spp.harness.ReplayBuffer(args.capacity, obs_dim, action_dim, "stop", torch.device("cpu"))
    spp.harness.Checkpoints(out, spp.__name__).load({"replay": rebuilt})
    print(
        f"loading it all back (a resume, once): {time.perf_counter() - began:.2f} s; "
        f"buffer rows in memory {buffer.rows.numel() * 4 / 1e6:.0f} MB; rebuilt identical: "
        f"{torch.equal(rebuilt.rows, buffer.rows)}"
    )
    if not args.out:
        shutil.rmtree(out)


if __name__ == "__main__":
    main(tyro.cli(Args))
