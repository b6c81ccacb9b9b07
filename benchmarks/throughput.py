"""Throughput of the three scripts against a plain eager reference, on the paper's schedule.

    python benchmarks/throughput.py --env Ant-v4
    python benchmarks/throughput.py --env Humanoid-v4 --train-steps 3000

The machine's speed drifts (a shared VM), so figures that are compared are measured interleaved: per
algorithm one subprocess (one torch thread) times, round after round, the reference, then the script's
vanilla and SPP updates on a 10k and a 1M buffer, and reports each one's median round; the end-to-end runs
alternate vanilla and SPP. Three kinds of measurement:

- reference: a plain eager TD3 / DDPG / SAC update written the usual way (CleanRL style: separate critic
  networks, default Adam, a Python loop for Polyak averaging, a numpy replay buffer sampled per gradient
  step, `.item()` on every loss). It lives in this file, for comparison only.
- update: the script's own agent and `update_block` (50 gradient steps on batch 100, one host sync per
  block, as the training loop does), on replay buffers filled with random transitions; a round is 10
  blocks, and SPP also does the CM update (200 batches) that those 500 env steps bring and its share (a tenth
  for TD3 and DDPG, a half for SAC) of one update of the normaliser's percentiles (every 5000 / 1000 env
  steps), which reads the transitions stored since the one before: each round moves the buffer's ring on by
  that many (random) rows.
- end-to-end: the script itself as a subprocess, `--total-timesteps random + train`, with the env stepping,
  acting, storing and updating; env steps per second of the training phase from its charts/SPS events,
  evaluation left out (one 1-episode evaluation at the very end, after the last SPS point); its peak RSS.
  Vanilla and SPP runs alternate; "SPP/vanilla" is the median over the pairs of an SPP run's rate over the
  rate of the vanilla run just before it.

"""

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = {"ddpg": ("spp_ddpg.py", "SPPDDPG"), "td3": ("spp_td3.py", "SPPTD3"), "sac": ("spp_sac.py", "SPPSAC")}


# ----------------------------------------------------------------------------- the plain eager reference
def reference_update(algo: str, obs_dim: int, action_dim: int, buffer_size: int):
    """One gradient step of the plain eager version of `algo`, as a function of the step index."""
    import numpy as np
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    def net(i, o):
        return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o))

    class Q(nn.Module):
        def __init__(self):
            super().__init__()
            self.net = net(obs_dim + action_dim, 1)

        def forward(self, s, a):
            return self.net(torch.cat([s, a], 1))

    rng = np.random.default_rng(0)
    data = {
        "obs": rng.standard_normal((buffer_size, obs_dim), dtype=np.float32),
        "next_obs": rng.standard_normal((buffer_size, obs_dim), dtype=np.float32),
        "actions": rng.uniform(-1, 1, (buffer_size, action_dim)).astype(np.float32),
        "rewards": rng.standard_normal((buffer_size, 1), dtype=np.float32),
        "dones": np.zeros((buffer_size, 1), dtype=np.float32),
    }

    def sample():
        idx = np.random.randint(0, buffer_size, size=100)
        return [torch.tensor(data[k][idx]) for k in ("obs", "actions", "next_obs", "rewards", "dones")]

    def polyak(target, online, tau=0.005):
        for tp, p in zip(target.parameters(), online.parameters()):
            tp.data.copy_(tau * p.data + (1 - tau) * tp.data)

    gamma = 0.99
    qf1, qf2 = Q(), Q()
    qf1_t, qf2_t = Q(), Q()
    qf1_t.load_state_dict(qf1.state_dict())
    qf2_t.load_state_dict(qf2.state_dict())
    if algo == "sac":
        actor = net(obs_dim, 2 * action_dim)
        log_alpha = torch.zeros(1, requires_grad=True)
        a_opt = torch.optim.Adam([log_alpha], lr=1e-3)

        def policy(s):
            mean, log_std = actor(s).chunk(2, -1)
            std = log_std.clamp(-20, 2).exp()
            x = mean + std * torch.randn_like(mean)
            u = torch.tanh(x)
            logp = torch.distributions.Normal(mean, std).log_prob(x) - torch.log(1 - u.pow(2) + 1e-6)
            return u, logp.sum(1, keepdim=True)
    else:
        actor, actor_t = net(obs_dim, action_dim), net(obs_dim, action_dim)
        actor_t.load_state_dict(actor.state_dict())
    q_opt = torch.optim.Adam(list(qf1.parameters()) + ([] if algo == "ddpg" else list(qf2.parameters())), lr=1e-4)
    pi_opt = torch.optim.Adam(actor.parameters(), lr=1e-4)

    def step(i):
        s, a, s2, r, d = sample()
        with torch.no_grad():
            if algo == "sac":
                a2, logp2 = policy(s2)
                q2 = torch.min(qf1_t(s2, a2), qf2_t(s2, a2)) - log_alpha.exp() * logp2
            elif algo == "td3":
                a2 = (torch.tanh(actor_t(s2)) + (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)).clamp(-1, 1)
                q2 = torch.min(qf1_t(s2, a2), qf2_t(s2, a2))
            else:
                q2 = qf1_t(s2, torch.tanh(actor_t(s2)))
            y = r + gamma * (1 - d) * q2
        q1_loss = F.mse_loss(qf1(s, a), y)
        q_loss = q1_loss if algo == "ddpg" else q1_loss + F.mse_loss(qf2(s, a), y)
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        q1_loss.item()
        if algo == "sac":
            u, logp = policy(s)
            pi_loss = (log_alpha.exp().detach() * logp - torch.min(qf1(s, u), qf2(s, u))).mean()
            pi_opt.zero_grad()
            pi_loss.backward()
            pi_opt.step()
            with torch.no_grad():
                _, logp = policy(s)
            alpha_loss = (-log_alpha.exp() * (logp + (-action_dim))).mean()
            a_opt.zero_grad()
            alpha_loss.backward()
            a_opt.step()
            pi_loss.item(), alpha_loss.item()
            polyak(qf1_t, qf1), polyak(qf2_t, qf2)
        elif algo == "ddpg" or i % 2 == 0:
            pi_loss = -qf1(s, torch.tanh(actor(s))).mean()
            pi_opt.zero_grad()
            pi_loss.backward()
            pi_opt.step()
            pi_loss.item()
            polyak(actor_t, actor), polyak(qf1_t, qf1)
            if algo == "td3":
                polyak(qf2_t, qf2)

    return step


# ----------------------------------------------------------------------------- the scripts' own update
def load_script(algo: str):
    sys.path.insert(0, ROOT)
    return importlib.import_module(os.path.splitext(SCRIPTS[algo][0])[0])


def advance(buffer, steps: int) -> None:
    """As if `steps` more transitions had been stored: the ring moves on over rows already holding random ones,
    and the oldest drop out (what the normaliser reads between two updates)."""
    buffer.ptr = (buffer.ptr + steps) % buffer.slots
    buffer.added += steps


def updates_per_second(algo: str, env_id: str, fills: list[int], rounds: int, reference_updates: int) -> dict:
    """Updates per second of the reference and of the script's update block, vanilla and SPP, per buffer size.

    Each agent trains on buffers holding each of `fills` transitions in turn, a round of 10 blocks (500
    gradient steps, and for SPP the one CM update that 500 env steps bring) on each, interleaved with a
    round of the reference, `rounds` times; every figure is its median round, so the machine's drift hits
    all of them alike and the ratios between them hold.
    """
    import numpy as np
    import torch

    mod = load_script(algo)
    probe = mod.harness.make_env(env_id)
    target_dims = mod.planning_target_dims(probe)
    obs_dim, action_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    device = torch.device("cpu")
    buffers = []
    for fill in fills:
        buffer = mod.harness.ReplayBuffer(fill, obs_dim, action_dim, "stop", device)
        # Random transitions written straight into the preallocated rows (every page of them touched), as
        # if `fill` steps of one endless episode had been stored.
        buffer.rows.normal_(generator=torch.Generator().manual_seed(0))
        buffer.terminations.zero_()
        buffer.size = buffer.added = buffer.ptr = fill
        buffers.append(buffer)

    def make_round(vanilla: bool):
        args = mod.resolve_args(
            mod.Args(
                env=env_id,
                vanilla=vanilla,
                total_timesteps=max(fills) + 1,
                random_samples=min(fills),
                buffer_size=max(fills),
            )
        )
        agent = getattr(mod, SCRIPTS[algo][1])(args, obs_dim, probe.action_space, target_dims, device)
        normalizers = {}
        for buffer in [] if vanilla else buffers:  # a normaliser for each buffer, with its first bounds (untimed)
            agent.normalizer = normalizers[id(buffer)] = mod.TargetNormalizer(len(target_dims), device)
            mod.renormalize(SimpleNamespace(agent=agent, buffer=buffer, loop=mod.Loop()))
        blocks = args.cm_update_every // args.update_every
        normalizer_share = blocks * args.update_every / args.normalize_every  # of one normaliser update per round

        def one_round(buffer) -> float:
            agent.normalizer = normalizers.get(id(buffer))
            start = time.perf_counter()
            for i in range(blocks):
                if not vanilla and i == 0:
                    mod.train_cm(agent, buffer, args).item()
                stats = mod.update_block(agent, buffer, args)
                torch.stack(list(stats.values())).tolist()  # the loop's one host sync per block
            elapsed = time.perf_counter() - start
            if not vanilla:  # the bounds' update once per normalize_every env steps, its share of it
                advance(buffer, args.normalize_every)
                start = time.perf_counter()
                mod.renormalize(SimpleNamespace(agent=agent, buffer=buffer, loop=mod.Loop()))
                elapsed += (time.perf_counter() - start) * normalizer_share
            return blocks * args.gradient_steps / elapsed

        return one_round

    reference = reference_update(algo, obs_dim, action_dim, 100_000)
    rounds_of = {"vanilla": make_round(True), "SPP": make_round(False)}
    timed = {"reference": [], **{(mode, fill): [] for mode in rounds_of for fill in fills}}
    for r in range(rounds + 1):  # the first round warms up
        start = time.perf_counter()
        for i in range(reference_updates):
            reference(i)
        if r:
            timed["reference"].append(reference_updates / (time.perf_counter() - start))
        for mode, one_round in rounds_of.items():
            for fill, buffer in zip(fills, buffers):
                rate = one_round(buffer)
                if r:
                    timed[(mode, fill)].append(rate)
    result = {"reference": float(np.median(timed["reference"]))}
    for mode in rounds_of:
        result[mode] = [float(np.median(timed[(mode, fill)])) for fill in fills]
    return result


# ----------------------------------------------------------------------------- end to end, the script itself
def end_to_end(algo: str, env_id: str, vanilla: bool, random_samples: int, train_steps: int) -> dict:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    total = random_samples + train_steps
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = os.path.join(tmp, "run")
        cmd = [
            sys.executable,
            os.path.join(ROOT, SCRIPTS[algo][0]),
            "--env",
            env_id,
            "--quiet",
            "--run-dir",
            run_dir,
            "--total-timesteps",
            str(total),
            "--random-samples",
            str(random_samples),
            "--buffer-size",
            str(total),
            "--eval-every",
            str(total),
            "--eval-episodes",
            "1",
            *(["--vanilla"] if vanilla else []),
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        peak_kb = 0
        # The child's own high-water mark (VmHWM starts afresh at exec; getrusage would count the parent's
        # pages the child had before exec). It only grows, so the last reading is the peak up to the end.
        while proc.poll() is None:
            try:
                with open(f"/proc/{proc.pid}/status") as f:
                    peak_kb = max([peak_kb] + [int(line.split()[1]) for line in f if line.startswith("VmHWM:")])
            except OSError:
                pass
            time.sleep(0.2)
        stderr = proc.stderr.read()
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {stderr.strip().splitlines()[-1:]}")
        acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
        acc.Reload()
        events = acc.Scalars("charts/SPS")
    first, last = events[0], events[-1]
    return {"sps": (last.step - first.step) / (last.wall_time - first.wall_time), "rss_mb": peak_kb / 1024}


# ----------------------------------------------------------------------------- driver
def worker(spec: dict) -> dict:
    import torch

    torch.set_num_threads(1)
    result = updates_per_second(spec["algo"], spec["env"], spec["fills"], spec["rounds"], spec["reference_updates"])
    with open("/proc/self/status") as f:  # VmHWM: this process's own peak since exec
        peak_kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    return {**result, "rss_mb": peak_kb / 1024}


def in_subprocess(spec: dict) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--worker", json.dumps(spec)],
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    if out.returncode != 0:
        raise RuntimeError(f"worker {spec} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def buffer_megabytes(env_id: str, capacity: int) -> float:
    """What the replay buffer of a `capacity` run allocates: its rows, index and side table of final states."""
    import torch

    mod = load_script("td3")
    env = mod.harness.make_env(env_id)
    buffer = mod.harness.ReplayBuffer(
        capacity, env.observation_space.shape[0], env.action_space.shape[0], "stop", torch.device("cpu")
    )
    return (
        sum(t.nbytes for t in (buffer.rows, buffer.final_of, buffer.finals)) / 2**20 + buffer.final_host.nbytes / 2**20
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Ant-v4")
    parser.add_argument("--algos", nargs="+", default=list(SCRIPTS), choices=list(SCRIPTS))
    parser.add_argument(
        "--rounds", type=int, default=3, help="timed rounds (10 update blocks per buffer, and the reference)"
    )
    parser.add_argument("--reference-updates", type=int, default=500, help="reference gradient steps per round")
    parser.add_argument("--fills", type=int, nargs=2, default=[10_000, 1_000_000], help="buffer sizes compared")
    parser.add_argument("--random-samples", type=int, default=5000, help="end to end: the random phase")
    parser.add_argument("--train-steps", type=int, default=5000, help="end to end: env steps after the random phase")
    parser.add_argument(
        "--repeats", type=int, default=2, help="end-to-end runs per mode, vanilla and SPP in turn (median)"
    )
    parser.add_argument("--no-end-to-end", action="store_true")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return

    import gymnasium as gym
    import numpy as np

    probe = gym.make(args.env)
    obs_dim, action_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    print(
        f"{args.env}: S={obs_dim} A={action_dim}, batch 100, 50 updates every 50 env steps; a 1M-transition "
        f"replay buffer allocates {buffer_megabytes(args.env, 1_000_000):.0f} MB (float32, each state once)"
    )
    rows = []
    for algo in args.algos:
        res = in_subprocess(
            {
                "kind": "update",
                "algo": algo,
                "env": args.env,
                "fills": args.fills,
                "rounds": args.rounds,
                "reference_updates": args.reference_updates,
            }
        )
        print(f"  {algo}: {res}", file=sys.stderr)
        rows.append({"algo": algo.upper(), "mode": "reference", "ups_small": res["reference"]})
        runs = {True: [], False: []}
        for _ in range(0 if args.no_end_to_end else args.repeats):
            for vanilla in (True, False):
                runs[vanilla].append(end_to_end(algo, args.env, vanilla, args.random_samples, args.train_steps))
                print(f"  {algo} {'vanilla' if vanilla else 'SPP'} end to end: {runs[vanilla][-1]}", file=sys.stderr)
        for vanilla in (True, False):
            mode = "vanilla" if vanilla else "SPP"
            row = {
                "algo": algo.upper(),
                "mode": mode,
                "ups_small": res[mode][0],
                "ups_large": res[mode][1],
                "ref_ratio": res[mode][0] / res["reference"],
                "rss_update": res["rss_mb"],
            }
            if runs[vanilla]:
                row["sps"] = float(np.median([r["sps"] for r in runs[vanilla]]))
                row["rss"] = max(r["rss_mb"] for r in runs[vanilla])
            rows.append(row)
        if runs[False]:
            # each SPP run over the vanilla run just before it: the machine's drift between pairs cancels
            rows[-1]["spp_ratio"] = float(
                np.median([spp["sps"] / van["sps"] for van, spp in zip(runs[True], runs[False])])
            )

    def fmt(value, spec):
        return format(value, spec) if value is not None else "-"

    small, large = (f"{n // 1000}k" if n < 1_000_000 else f"{n // 1_000_000}M" for n in args.fills)
    print(
        f"| algorithm | mode | updates/s ({small} buffer) | updates/s ({large} buffer) | {large}/{small} | "
        f"env steps/s | x reference | SPP/vanilla | peak RSS MB of a run |"
    )
    print("|" + "---|" * 9)
    for r in rows:
        flat = r["ups_large"] / r["ups_small"] if "ups_large" in r else None
        print(
            f"| {r['algo']} | {r['mode']} | {fmt(r['ups_small'], '.0f')} | {fmt(r.get('ups_large'), '.0f')} | "
            f"{fmt(flat, '.2f')} | {fmt(r.get('sps'), '.0f')} | {fmt(r.get('ref_ratio'), '.2f')} | "
            f"{fmt(r.get('spp_ratio'), '.2f')} | {fmt(r.get('rss'), '.0f')} |"
        )
    peaks = ", ".join(f"{r['algo']} {r['rss_update']:.0f}" for r in rows if r["mode"] == "SPP")
    print(
        f"(the update measurements ran in one process per algorithm holding both modes' agents and a {small} "
        f"and a {large} buffer: peak RSS {peaks} MB)"
    )


if __name__ == "__main__":
    main()
