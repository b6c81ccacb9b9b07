"""Env steps per second of every env registered by `envs`, next to gymnasium's Ant-v4 at the same physics cost.

    python benchmarks/env_speed.py                      # all ids of envs/
    python benchmarks/env_speed.py --ids AntPush-v0 --steps 20000

For each id whose entry point lies in `envs.` (ids whose module does not import yet are
listed as such), it makes the env with `gym.make`, runs --warmup steps, then times --steps
steps under uniform random actions drawn beforehand (so sampling is not timed), resetting
whenever the episode ends; the best of --repeats timings is kept, as the least disturbed by
other processes on the machine. The reference is Ant-v4 from `gym.make` too, with its
`frame_skip` set on the unwrapped env to the custom env's physics steps per env step
(Ant-v4 fixes frame_skip = 5 in its constructor and takes no frame_skip argument; its step()
reads the attribute). Ant-v4 integrates with RK4 at 0.01 s, four dynamics evaluations per
physics step; the integrator column shows each custom env's, since an Euler env does a
quarter of that work per physics step. The issue's target: ratio >= 1 for every env.
"""

import argparse
import os
import sys
import time
import warnings

import gymnasium as gym
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import envs  # noqa: E402,F401  (registers the ids)

INTEGRATORS = {int(v): k.removeprefix("mjINT_") for k, v in mujoco.mjtIntegrator.__members__.items()}


def custom_ids() -> list[str]:
    return sorted(
        env_id
        for env_id, spec in gym.registry.items()
        if isinstance(spec.entry_point, str) and spec.entry_point.startswith("envs.")
    )


def physics_steps(env: gym.Env) -> int | None:
    """MuJoCo steps per env step: `frame_skip` where the env has one, else dt / timestep."""
    unwrapped = env.unwrapped
    if hasattr(unwrapped, "frame_skip"):
        return int(unwrapped.frame_skip)
    if hasattr(unwrapped, "dt") and hasattr(unwrapped, "model"):
        return int(round(unwrapped.dt / unwrapped.model.opt.timestep))
    return None


def play(env: gym.Env, actions: np.ndarray) -> None:
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()


def steps_per_second(env: gym.Env, steps: int, warmup: int, repeats: int, seed: int) -> float:
    env.action_space.seed(seed)
    actions = np.stack([env.action_space.sample() for _ in range(warmup + steps)])
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=seed)
        play(env, actions[:warmup])
        start = time.perf_counter()
        play(env, actions[warmup:])
        best = max(best, steps / (time.perf_counter() - start))
    return best


def ant_reference(frame_skip: int, args) -> float:
    with warnings.catch_warnings():  # Ant-v4 is deprecated in favour of v5; v4 is the paper's reference
        warnings.simplefilter("ignore")
        env = gym.make("Ant-v4")
    env.unwrapped.frame_skip = frame_skip
    rate = steps_per_second(env, args.steps, args.warmup, args.repeats, args.seed)
    env.close()
    return rate


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ids", nargs="*", default=None, help="env ids to time (default: every id of envs/)")
    parser.add_argument("--steps", type=int, default=5000, help="timed env steps per repeat")
    parser.add_argument("--warmup", type=int, default=200, help="untimed env steps before each timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings per env; the best is reported")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    ant_rates: dict[int, float] = {}  # Ant-v4 steps/s by frame_skip, each timed once
    header = ("env id", "physics/step", "integrator", "steps/s", "Ant-v4 steps/s", "ratio")
    rows = []
    for env_id in args.ids or custom_ids():
        try:
            env = gym.make(env_id)
        except Exception as error:  # a module another engineer has not finished is a row, not a crash
            rows.append((env_id, f"not available: {type(error).__name__}: {error}".splitlines()[0]))
            continue
        try:
            rate = steps_per_second(env, args.steps, args.warmup, args.repeats, args.seed)
        except Exception as error:
            rows.append((env_id, f"failed while stepping: {type(error).__name__}: {error}".splitlines()[0]))
            continue
        finally:
            env.close()
        n = physics_steps(env)
        model = getattr(env.unwrapped, "model", None)
        integrator = int(model.opt.integrator) if model is not None else None
        name = INTEGRATORS.get(integrator, "?")
        if n is None:
            rows.append((env_id, "?", name, f"{rate:.0f}", "-", "-"))
            continue
        if n not in ant_rates:
            ant_rates[n] = ant_reference(n, args)
        rows.append((env_id, str(n), name, f"{rate:.0f}", f"{ant_rates[n]:.0f}", f"{rate / ant_rates[n]:.2f}"))

    widths = [max(len(header[i]), *(len(r[i]) for r in rows if len(r) == len(header))) for i in range(len(header))]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
    for row in rows:
        if len(row) == len(header):
            print("  ".join(c.ljust(w) for c, w in zip(row, widths)))
        else:
            print(f"{row[0].ljust(widths[0])}  {row[1]}")
    print(
        f"(best of {args.repeats} x {args.steps} random-action steps after {args.warmup} warm-up; "
        "Ant-v4: RK4, frame_skip set to the env's physics steps)"
    )


if __name__ == "__main__":
    main()
