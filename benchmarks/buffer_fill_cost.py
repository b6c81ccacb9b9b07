"""Does SPP-TD3's learning cost per frame grow with the replay buffer's fill? (issue 31: DoggoGoal's long runs ran
1.7-1.9 times slower than their probe.)

    python benchmarks/buffer_fill_cost.py --fills 10000 400000 700000 2000000

SPP-TD3 on DoggoGoal-v0 under the authors' protocol with a 3M buffer, as the 300k grid ran it; the buffer's rows
are filled with random numbers of the real shapes (what the updates cost does not depend on the values), then at
each fill `--frames` frames of the learning loop's updates are timed in CPU seconds of this process, so that other
work on the machine does not enter: the critic/actor update block every update_every frames and the CM's update
every cm_update_every frames. The env steps and the evaluations, which the buffer does not touch, are left out.
The fills are interleaved, forwards then backwards, `--rounds` times: the spread between rounds is the noise.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import torch
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import spp_td3  # noqa: E402


@dataclass
class Args:
    fills: tuple[int, ...] = (10_000, 400_000, 700_000, 2_000_000)
    """transitions in the buffer at each timing"""
    frames: int = 1000
    """frames of updates timed per fill and round"""
    rounds: int = 3


def main(args: Args) -> None:
    torch.set_num_threads(1)
    flags = ["--env", "DoggoGoal-v0", "--protocol", "authors", "--buffer-size", "3000000"]
    run_args = spp_td3.resolve_args(spp_td3.harness.parse_cli(flags, spp_td3.Args))
    learner = spp_td3.make_learners(run_args, torch.device("cpu"))[0][0]
    agent, buffer = learner.agent, learner.buffer
    if max(args.fills) >= buffer.slots:
        sys.exit(f"error: --fills must be below the buffer's {buffer.slots - 1} transitions")
    generator = torch.Generator().manual_seed(0)
    buffer.rows[: max(args.fills) + 1] = torch.randn(max(args.fills) + 1, buffer.rows.shape[1], generator=generator)
    print(
        f"update block every {run_args.update_every} frames ({run_args.gradient_steps} steps of "
        f"{run_args.batch_size}), CM every {run_args.cm_update_every} ({run_args.cm_update_batches} batches of "
        f"{run_args.cm_batch_size})"
    )
    print("| round | " + " | ".join(f"{fill:,}" for fill in args.fills) + " |")
    print("|---|" + "---|" * len(args.fills))
    for round_ in range(args.rounds):
        cells = {}
        for fill in args.fills if round_ % 2 == 0 else args.fills[::-1]:
            buffer.ptr, buffer.size, buffer.added = fill, fill, fill
            start = time.process_time()
            for frame in range(1, args.frames + 1):
                if frame % run_args.cm_update_every == 0:
                    spp_td3.train_cm(agent, buffer, run_args)
                if frame % run_args.update_every == 0:
                    spp_td3.harness.to_floats(spp_td3.update_block(agent, buffer, run_args, frame))
            cells[fill] = 1000 * (time.process_time() - start) / args.frames
        print(f"| {round_ + 1} | " + " | ".join(f"{cells[fill]:.2f}" for fill in args.fills) + " |", flush=True)
    print("(ms of CPU per frame, the updates only)")


if __name__ == "__main__":
    main(tyro.cli(Args))
