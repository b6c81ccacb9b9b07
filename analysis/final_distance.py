"""AntPush's final distance to the goal and success rate of a finished run's last model (Fig. 5a's second figure).

    python analysis/final_distance.py results/fig5-authors-300k/AntPush-v1__spp_td3__1 \
        results/fig5-authors-300k/AntPush-v1__hiro__1 --episodes 20

eval.csv holds each evaluation's return (on AntPush minus the sum of the per-step distances) and success rate, not
where an episode ended. This tool rebuilds the run's agent with its own script (spp_td3.py, spp_ddpg.py,
spp_sac.py or hiro.py, from the run's config.json), loads the model.pt the run wrote at its end, and runs
`--episodes` episodes of its deterministic policy on a fresh evaluation env made and seeded as the run made its own
(so the first episodes are those of the run's first evaluation, not of its last). It reports, per run, the mean and
std of the torso-to-goal distance at each episode's last step (the env's info["distance"], in the plane) and the
share of episodes whose last step counts as a success (info["success"], distance < 5), which is the success rate
the harness's evaluation logs.

A --shadow run has three models: the first (model.pt) is the one read. The run's config.json names the script by
its run directory's `__script__` part (`AntPush-v1__hiro__1`) or, where that is absent, by --script.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from dataclasses import dataclass
from typing import Annotated, Optional

import gymnasium as gym
import numpy as np
import torch
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
SCRIPTS = {"spp_td3": "spp_td3", "td3": "spp_td3", "spp_ddpg": "spp_ddpg", "ddpg": "spp_ddpg"}
SCRIPTS.update({"spp_sac": "spp_sac", "sac": "spp_sac", "hiro": "hiro"})


@dataclass
class Cli:
    runs: Annotated[tuple[str, ...], tyro.conf.Positional]
    """finished run directories (each with config.json and model.pt)"""
    episodes: int = 20
    """evaluation episodes per run"""
    script: Optional[str] = None
    """the training script (spp_td3, spp_ddpg, spp_sac, hiro) where a run's directory name does not say it"""


class LastInfo(gym.Wrapper):
    """Keeps the info of each episode's last step."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.last: list[dict] = []

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self.last.append(dict(info))
        return obs, reward, terminated, truncated, info


def fail(message: str) -> None:
    print(f"final_distance.py: {message}", file=sys.stderr)
    sys.exit(2)


def script_of(run_dir: str, given: Optional[str]) -> str:
    parts = os.path.basename(os.path.normpath(run_dir)).split("__")
    name = given or (parts[1] if len(parts) >= 3 else None)
    if name not in SCRIPTS:
        fail(f"{run_dir}: cannot tell its script from its name; give --script (one of {sorted(set(SCRIPTS))})")
    return SCRIPTS[name]


def load_model(agent, model: dict, run_dir: str) -> None:
    """model.pt's modules, normaliser bounds and tensors into the rebuilt agent (the names state_dict() wrote)."""
    for name, value in model.items():
        if name == "target_dims":
            if list(value) != agent.target_index.tolist():
                fail(f"{run_dir}: model.pt plans dims {list(value)}, the rebuilt agent {agent.target_index.tolist()}")
            continue
        part = getattr(agent, name, None)
        if part is None:
            fail(f"{run_dir}: model.pt holds {name!r}, which the rebuilt agent has not")
        if isinstance(value, dict):
            part.load_state_dict(value)
        else:
            with torch.no_grad():
                part.copy_(value)


def final_distances(run_dir: str, episodes: int, given: Optional[str]) -> dict:
    for name in ("config.json", "model.pt"):
        if not os.path.isfile(os.path.join(run_dir, name)):
            fail(f"{run_dir}: no {name} (a finished run writes both)")
    module = importlib.import_module(script_of(run_dir, given))
    args = module.harness.load_run_args(run_dir, module.Args)
    torch.set_num_threads(1)
    learners, _ = module.make_learners(args, torch.device("cpu"))
    learner = learners[0]
    load_model(learner.agent, torch.load(os.path.join(run_dir, "model.pt"), map_location="cpu"), run_dir)
    env = LastInfo(learner.eval_env)
    result = module.harness.evaluate(learner.agent, env, episodes)
    if not env.last or "distance" not in env.last[0]:
        fail(f"{run_dir}: {args.env} reports no info['distance'] (an AntPush env does)")
    distance = np.array([info["distance"] for info in env.last])
    with open(os.path.join(run_dir, "config.json")) as f:
        commit = json.load(f)["versions"].get("git_commit")
    return {
        "run": run_dir,
        "env": args.env,
        "episodes": episodes,
        "final_distance_mean": float(distance.mean()),
        "final_distance_std": float(distance.std()),
        "success_rate": result.success_rate,
        "return_mean": float(np.mean(result.returns)),
        "git_commit": commit,
    }


def main(argv: list[str]) -> None:
    cli = tyro.cli(Cli, args=argv, description=__doc__.split("\n\n")[0])
    if cli.episodes < 1:
        fail(f"--episodes {cli.episodes}: give at least 1")
    print("| run | episodes | final distance (mean ± std) | success rate | return (mean) |")
    print("|---|---|---|---|---|")
    for run_dir in cli.runs:
        row = final_distances(run_dir, cli.episodes, cli.script)
        print(
            f"| {os.path.basename(os.path.normpath(run_dir))} | {row['episodes']} | "
            f"{row['final_distance_mean']:.2f} ± {row['final_distance_std']:.2f} | {row['success_rate']:.2f} | "
            f"{row['return_mean']:.1f} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
