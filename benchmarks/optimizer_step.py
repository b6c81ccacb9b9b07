"""What the scripts' FusedAdam saves over the plain torch.optim.Adam(fused=True): the optimiser steps of one
update block, timed interleaved (the machine's speed drifts), on the networks of SPP-TD3 on Ant-v4's dims.

    python benchmarks/optimizer_step.py --rounds 30

A round times, for each optimiser class, the steps of one update block as the scripts take them: 50 critic
steps (the twin critic's Adam), 25 actor-and-lambda steps (TD3's policy delay 2), and one CM update's 200 steps,
on gradients that are set once and left in place (what is timed is the step, not the backward pass). Both
classes run the same fused kernel on the same state, so their parameters stay bitwise equal; it prints the
median round of each, and checks that equality.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import spp_td3  # noqa: E402


def networks(obs_dim: int = 27, action_dim: int = 8) -> list[list[torch.nn.Parameter]]:
    torch.manual_seed(0)
    actor = spp_td3.Actor(obs_dim, obs_dim)
    critic = spp_td3.TwinQNetwork(obs_dim, action_dim)
    cm = spp_td3.ControlModel(
        obs_dim, obs_dim, -torch.ones(action_dim).numpy(), torch.ones(action_dim).numpy(), "paper"
    )
    lam = torch.zeros((), requires_grad=True)
    groups = [list(critic.parameters()), [*actor.parameters(), lam], list(cm.parameters())]
    for params in groups:
        for p in params:
            p.grad = torch.randn_like(p) * 1e-3
    return groups


def optimisers(kind, groups):
    lr = [1e-4, 1e-4, 1e-3]
    if kind == "FusedAdam":
        return [spp_td3.harness.FusedAdam(params, rate) for params, rate in zip(groups, lr)]
    return [torch.optim.Adam(params, lr=rate, fused=True) for params, rate in zip(groups, lr)]


def block(opts) -> float:
    start = time.perf_counter()
    for _ in range(50):
        opts[0].step()
    for _ in range(25):
        opts[1].step()
    for _ in range(200):
        opts[2].step()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    kinds = ["FusedAdam", "Adam(fused=True)"]
    nets = {kind: networks() for kind in kinds}
    opts = {kind: optimisers(kind, nets[kind]) for kind in kinds}
    for kind in kinds:  # the first step creates the moments (FusedAdam hands it to Adam itself)
        block(opts[kind])
    times = {kind: [] for kind in kinds}
    for _ in range(args.rounds):
        for kind in kinds:
            times[kind].append(block(opts[kind]))
    same = all(torch.equal(a, b) for ga, gb in zip(*(nets[k] for k in kinds)) for a, b in zip(ga, gb))
    base = statistics.median(times[kinds[1]])
    for kind in kinds:
        med = statistics.median(times[kind])
        print(
            f"{kind:18s} median {1000 * med:7.2f} ms per block's optimiser steps ({med / base:.2f} of the plain form)"
        )
    print(f"parameters bitwise equal after {args.rounds + 1} blocks: {same}")


if __name__ == "__main__":
    main()
