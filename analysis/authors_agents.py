"""The authors' released agents (github MIMUW-RL/spp-rl at 939f56b, `models/*.pkl`), run in our envs as their notebook
runs them.

    git -C SPP_RL_REPO show 939f56b:models/Ant_spp-td3_model.pkl > Ant_spp-td3_model.pkl
    python analysis/authors_agents.py Ant_spp-td3_model.pkl                      # 20 episodes on AntZeroContacts-v1
    python analysis/authors_agents.py Ant_spp-td3_model.pkl --env AntZeroContacts-v0 --capture-video
    python analysis/authors_agents.py DoggoGoal_spp-td3_model.pkl --policy random  # the random-action floor

The file is read by analysis/authors_pkl.py, which runs no pickle code. The file name picks the env (`--env`
overrides it): Ant -> AntZeroContacts-v1 (AntContacts-v1 for SPP-DDPG, whose contact forces were live),
Humanoid -> HumanoidZeroContacts-v1, DoggoGoal, DoggoButton, DoggoColumns, CarPush, AntPush -> ours of that name,
-v1: the ids with the physics of the paper's runs (capsule masses and inertias as MuJoCo before 2.1.1 computed
them; docs/envs.md, "The -v1 ids"). `--env X-v0` runs the same agent on today's physics.
The observation, action and plan sizes of the file are checked against the env and the planned dims, and what was
found is printed. It prints the mean +- std of the returns, the episode lengths and early ends (terminations
before the time limit), the goals reached (safety tasks, our `info["goals_reached"]`) or the success rate (AntPush,
`info["success"]`); `--json` writes them all. `--capture-video` films the first episode (MP4, at most 1 MB);
`--save-trajectories` writes OUT/trajectories/step_000000000.npz and OUT/config.json, which `python
analysis/paths.py OUT` draws.

What is rebuilt, from their code (rltoolkit/rltoolkit/..., file:line at 939f56b):
- the file: `rl.py:290-299` RL.save pickles `collect_params_dict` (rl.py:272-280, ddpg.py:359-367): `actor`,
  `critic` or `critic_1`/`critic_2`, `obs_mean`, `obs_std`, `min_obs`, `max_obs`, and `acm` (ddpg_acm.py:138-141);
- the actor: `algorithms/ddpg/models.py:5-28` (DDPG, TD3: S -> 256 ReLU -> 256 ReLU -> K tanh, times ac_lim) and
  `algorithms/sac/models.py:8-54` (SAC: the same trunk, `fc_prob` the mean and `fc_scale` the log std;
  deterministic: tanh(mean) times ac_lim); ac_lim is 1.0 under min_max_denormalize (acm.py:100-106);
- the CM: `acm/models/basic_acm.py:11-28` BasicAcM, built with in_dim = S + K (acm.py:138, 144): h1 = tanh(fc1 x),
  h2 = tanh(fc2 h1 + t * fc21 x), a = t1 * tanh(fc3 h2). Our scripts' `--cm-arch authors` (spp_td3.py
  ControlModel) is the same network: fc21 is `skip`, t `skip_gain`, t1 `out_scale`, fc3 `out`;
- the planned dims K (acm_ob_idx): every dim for Ant and Humanoid (acm.py:92-94; the notebook sets none), the
  notebook's lists for the safety tasks (notebooks/load_and_evaluate_agents.ipynb, json lines 598, 687, 766, 860:
  DoggoGoal 49, DoggoButton 65, CarPush 47, DoggoColumns 53), 0..29 for AntPush
  (train/antpush/configs/spp_td3_optimal_antpush.yaml:36);
- the plan's bounds: the checkpoint's `min_obs`/`max_obs`, the buffer's 1st and 99th percentiles, only widened
  (buffer/replay_buffer.py:83-96), read at acm_ob_idx: z = (max + min) / 2 + u (max - min) / 2
  (buffer/memory.py:102-139);
- the test path, what the notebook's `algo.test(5)` runs (algorithms/ddpg/ddpg.py:413-451, TD3 and SAC inherit it):
  the observation as a float32 row (ddpg.py:386-397); `replay_buffer.normalize`, a no-op with the notebook's
  obs_norm=False (replay_buffer.py:77-81); the deterministic actor with zero noise, clipped to +-1.1 ac_lim, then
  denormalised (acm/off_policy/ddpg_acm.py:79-89); CM([raw obs, z]) (acm/off_policy/off_policy.py:111-128); its
  action straight to env.step, unclipped (the env clips it: MuJoCo's ctrlrange; safety-gym at f31042f
  `safety_gym/envs/engine.py:1245-1247`, as our envs/engine.py step); the
  episode ends at done or after max_episode_steps (1000; AntPush 500), and AntPush counts a success where the last
  reward is above -5 (train/antpush/environments/env_with_goal.py:30-31, 56-57), i.e. our info["success"].

Where their test-time path differs from what our scripts compute at evaluation under `--protocol authors`:
- observation into the CM (and the actor): raw in both; their obs_norm=False (the notebook; every
  train/*/configs/spp_*_optimal_*.yaml) leaves the observation unnormalised, and our scripts never normalise it;
- the 1.1 clip: theirs clips the deterministic plan to +-1.1 (ddpg_acm.py:83-85) at test as in training, a no-op on a
  tanh output; ours applies `--exploration-clip 1.1` to the noisy plan only, which at evaluation is the same;
- the bounds: theirs are a checkpoint's, over the whole observation, percentiles of the observations s_t
  (replay_buffer.py:83-96); ours (spp_td3.py TargetNormalizer) are over the planned dims, percentiles of the
  reached states s_{t+1}; at test both map a constant dim (min == max) onto its constant, so the two agree given
  the same bounds. This script uses the checkpoint's bounds, never recomputes them;
- the planned dims: CarPush's checkpoint plans 47 (the notebook's list), as CarPush-v1 does; CarPush-v0 declares
  53 (see the planned-dims line this script prints). Everything else is the same computation.
"""

from __future__ import annotations

import json
import os
import re
import sys
import warnings
from dataclasses import dataclass
from typing import Annotated, Literal, Optional

import numpy as np
import torch
import torch.nn as nn
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run as `python analysis/authors_agents.py`: envs/ is one level up
    sys.path.insert(0, ROOT)

from analysis import fail, parse_cli  # noqa: E402
from analysis.authors_pkl import PklError, load  # noqa: E402

VIDEO_LIMIT = 1_000_000  # bytes per video

# File name (models/{Task}_spp-{algo}_model.pkl) -> our env id (the -v1 ids: the paper's physics). Ant SPP-DDPG
# observed live, clipped contact forces (MuJoCo 1.5), the others zeros (MuJoCo 2.0): envs/mujoco_authors.py.
ENV_IDS = {
    ("Ant", "ddpg"): "AntContacts-v1",
    ("Ant", "td3"): "AntZeroContacts-v1",
    ("Ant", "sac"): "AntZeroContacts-v1",
    ("Humanoid", "ddpg"): "HumanoidZeroContacts-v1",
    ("Humanoid", "td3"): "HumanoidZeroContacts-v1",
    ("Humanoid", "sac"): "HumanoidZeroContacts-v1",
    ("DoggoGoal", "td3"): "DoggoGoal-v1",
    ("DoggoButton", "td3"): "DoggoButton-v1",
    ("DoggoColumns", "td3"): "DoggoColumns-v1",
    ("CarPush", "td3"): "CarPush-v1",
    ("AntPush", "td3"): "AntPush-v1",
}
# acm_ob_idx of each task (module docstring); None: every observation dim.
_RANGE = list(range(3, 46))
PLANNED_DIMS = {
    "Ant": None,
    "Humanoid": None,
    "DoggoGoal": _RANGE + [58, 59, 60, 69, 70, 71],
    "DoggoButton": list(range(3, 62)) + [74, 75, 76, 85, 86, 87],
    "CarPush": list(range(3, 50)),
    "DoggoColumns": list(range(3, 40)) + list(range(52, 68)),
    "AntPush": list(range(30)),
}
# Their notebook's algo.test(5) outputs (notebooks/load_and_evaluate_agents.ipynb at 939f56b); AntPush has none.
NOTEBOOK_SCORES = {
    ("Ant", "ddpg"): 3801.1826285817892,
    ("Ant", "td3"): 4475.021016954563,
    ("Ant", "sac"): 5020.19748570042,
    ("Humanoid", "ddpg"): 1803.2411549311523,
    ("Humanoid", "td3"): 4604.432088032661,
    ("Humanoid", "sac"): 5419.397874089076,
    ("DoggoGoal", "td3"): 84.22915104259616,
    ("DoggoButton", "td3"): 110.95810908929859,
    ("CarPush", "td3"): 9.289146669802264,
    ("DoggoColumns", "td3"): 56.36596631256388,
}
NAME = re.compile(r"^(?P<task>[A-Za-z]+)_spp-(?P<algo>ddpg|td3|sac)_model$")


@dataclass
class Args:
    """Run one of the authors' released SPP agents (models/*.pkl) in our env, as their notebook's algo.test does."""

    model: tyro.conf.Positional[Annotated[str, tyro.conf.arg(metavar="MODEL.pkl")]]
    """the authors' file, named as in their models/ ({Task}_spp-{ddpg,td3,sac}_model.pkl)"""
    episodes: int = 20
    """episodes to run (their notebook: 5)"""
    seed: int = 0
    """the first reset's seed (later resets go on from its stream); --policy random also seeds the action space"""
    env: Optional[str] = None
    """the env id; default: picked from the file name (the -v1 ids; e.g. AntZeroContacts-v0 for today's physics)"""
    policy: Literal["agent", "random", "zero"] = "agent"
    """agent: the file's actor and CM; random: uniform random actions; zero: the zero action (the two floors)"""
    capture_video: bool = False
    """film the first episode to OUT/video.mp4 (at most 1 MB; headless: MUJOCO_GL=egl)"""
    save_trajectories: bool = False
    """write every step's s_t, plan z_t, s_{t+1} to OUT/trajectories/step_000000000.npz (analysis/paths.py reads it)"""
    out: Optional[str] = None
    """where videos and trajectories go; default runs/authors-agents/{file}__{env}__{policy}__{seed}"""
    json: Optional[str] = None
    """also write the results (every episode's return, length, goals) to this JSON file"""


# ----------------------------------------------------------------------------- their networks
class Actor(nn.Module):
    """Their DDPG/TD3 actor (algorithms/ddpg/models.py:5-28): S -> 256 ReLU -> 256 ReLU -> K tanh."""

    def __init__(self, obs_dim: int, plan_dim: int):
        super().__init__()
        self.fc1, self.fc2, self.fc3 = nn.Linear(obs_dim, 256), nn.Linear(256, 256), nn.Linear(256, plan_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.fc3(torch.relu(self.fc2(torch.relu(self.fc1(obs))))))


class SACActor(nn.Module):
    """Their SAC actor (algorithms/sac/models.py:8-54), deterministic: tanh of the Gaussian's mean `fc_prob`."""

    def __init__(self, obs_dim: int, plan_dim: int):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(obs_dim, 256), nn.Linear(256, 256)
        self.fc_prob, self.fc_scale = nn.Linear(256, plan_dim), nn.Linear(256, plan_dim)  # fc_scale: unused here

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.fc_prob(torch.relu(self.fc2(torch.relu(self.fc1(obs))))))


class BasicAcM(nn.Module):
    """Their CM (acm/models/basic_acm.py:11-28) on x = [s, z]: h1 = tanh(fc1 x), h2 = tanh(fc2 h1 + t fc21 x),
    a = t1 * tanh(fc3 h2)."""

    def __init__(self, in_dim: int, action_dim: int):
        super().__init__()
        self.fc1, self.fc2, self.fc21 = nn.Linear(in_dim, 100), nn.Linear(100, 50), nn.Linear(in_dim, 50)
        self.fc3 = nn.Linear(50, action_dim)
        self.t, self.t1 = nn.Parameter(torch.ones(1)), nn.Parameter(torch.ones(action_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.tanh(self.fc2(torch.tanh(self.fc1(x))) + self.t * self.fc21(x))
        return self.t1 * torch.tanh(self.fc3(h))


class AuthorsAgent:
    """Their test-time policy (ddpg.py:413-451 with ddpg_acm.py:79-89, off_policy.py:111-128), on a float32 row."""

    def __init__(self, actor: nn.Module, cm: BasicAcM, lo: torch.Tensor, hi: torch.Tensor):
        self.actor, self.cm = actor.eval(), cm.eval()
        self.mid, self.half = (hi + lo) / 2, (hi - lo) / 2  # memory.py:137-139

    @torch.no_grad()
    def plan_and_act(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
        u = self.actor(s).clamp(-1.1, 1.1)  # ac_lim 1.0; ddpg_acm.py:83-85
        z = self.mid + u * self.half
        a = self.cm(torch.cat([s, z], 1))
        return z[0].numpy(), a[0].numpy()


# ----------------------------------------------------------------------------- the file
def parse_name(path: str) -> tuple[str, str]:
    stem = os.path.basename(path).removesuffix(".pkl")
    match = NAME.match(stem)
    if match is None or (match["task"], match["algo"]) not in ENV_IDS:
        known = ", ".join(f"{t}_spp-{a}_model.pkl" for t, a in ENV_IDS)
        fail(f"{os.path.basename(path)}: not one of the authors' file names ({known})")
    return match["task"], match["algo"]


def shape_of(params: dict, part: str, key: str) -> tuple[int, ...]:
    try:
        return tuple(params[part][key].shape)
    except (KeyError, TypeError, AttributeError):
        fail(f"the file has no {part}.{key} tensor (not an SPP agent's parameters)")


def read_agent(path: str, algo: str) -> tuple[dict, dict]:
    """The file's tensors and its sizes, each checked against the others."""
    if not os.path.isfile(path):
        fail(f"{path}: no such file")
    try:
        params = load(path)
    except PklError as error:
        fail(str(error))
    if not isinstance(params, dict):
        fail(f"{path}: holds a {type(params).__name__}, not the dict of state dicts their RL.save writes")
    head = "fc_prob" if algo == "sac" else "fc3"
    plan, hidden = shape_of(params, "actor", f"{head}.weight")
    _, obs_dim = shape_of(params, "actor", "fc1.weight")
    action_dim, _ = shape_of(params, "acm", "fc3.weight")
    _, cm_in = shape_of(params, "acm", "fc1.weight")
    bounds = [
        tuple(params[k].shape) if isinstance(params.get(k), torch.Tensor) else None for k in ("min_obs", "max_obs")
    ]
    sizes = dict(obs=obs_dim, plan=plan, action=action_dim, cm_in=cm_in)
    if cm_in != obs_dim + plan or bounds != [(obs_dim,), (obs_dim,)] or hidden != 256:
        fail(
            f"{path}: sizes do not fit together (actor {obs_dim} -> {plan}, CM input {cm_in}, min/max_obs {bounds}): "
            f"not one of their SPP agents"
        )
    return params, sizes


def build(params: dict, algo: str, sizes: dict, planned: list[int]) -> AuthorsAgent:
    actor = (SACActor if algo == "sac" else Actor)(sizes["obs"], sizes["plan"])
    cm = BasicAcM(sizes["cm_in"], sizes["action"])
    try:
        actor.load_state_dict(params["actor"])
        cm.load_state_dict(params["acm"])
    except (RuntimeError, TypeError) as error:
        fail(f"the file's actor or CM does not load into their networks ({(str(error).splitlines() or [''])[0]})")
    index = torch.tensor(planned)
    lo, hi = params["min_obs"].float()[index], params["max_obs"].float()[index]
    return AuthorsAgent(actor, cm, lo, hi)


# ----------------------------------------------------------------------------- the env
def make_env(env_id: str, render: bool):
    import gymnasium as gym

    import envs  # noqa: F401  (registers our envs)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return gym.make(env_id, render_mode="rgb_array" if render else None)
    except Exception as error:  # an unknown id, a missing module: one line
        fail(f"cannot make env {env_id!r} ({type(error).__name__}: {(str(error).splitlines() or [''])[0]})")


def check_sizes(env, env_id: str, task: str, sizes: dict) -> list[int]:
    """The planned dims; every size of the file against the env's, printed."""
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    planned = PLANNED_DIMS[task] or list(range(sizes["obs"]))
    print(
        f"file: observation {sizes['obs']}, plan {sizes['plan']} dims, action {sizes['action']}, "
        f"CM input {sizes['cm_in']} = observation + plan"
    )
    print(f"env {env_id}: observation {obs_dim}, action {action_dim}")
    if (obs_dim, action_dim) != (sizes["obs"], sizes["action"]):
        fail(
            f"{env_id} has observation {obs_dim} and action {action_dim}, the file {sizes['obs']} and "
            f"{sizes['action']}: not this agent's env (give --env)"
        )
    if len(planned) != sizes["plan"]:
        fail(f"the authors' planned dims for {task} are {len(planned)}, the file plans {sizes['plan']}")
    declared = getattr(env.unwrapped, "spp_target_dims", None)
    declared = list(range(obs_dim)) if declared is None else [int(i) for i in declared]
    same = "the same" if declared == planned else f"differs: the env declares {len(declared)}"
    print(f"planned dims: the authors' {len(planned)} ({_span(planned)}); the env's spp_target_dims {same}")
    return planned


def _span(dims: list[int]) -> str:
    runs, start = [], dims[0]
    for a, b in zip(dims, dims[1:] + [None]):
        if b != a + 1:
            runs.append(f"{start}-{a}" if a > start else f"{start}")
            start = b
    return ", ".join(runs)


# ----------------------------------------------------------------------------- episodes
def open_video(path: str, env, steps: int):
    """An MP4 whose bit rate keeps `steps` frames at the env's frame rate under VIDEO_LIMIT."""
    import imageio.v2 as imageio

    fps = env.metadata.get("render_fps", 30)
    bitrate = int(0.7 * 8 * VIDEO_LIMIT * fps / max(steps, 1))
    return imageio.get_writer(path, fps=fps, bitrate=bitrate, macro_block_size=1)


def frame(env) -> np.ndarray:
    return np.ascontiguousarray(env.render()[::2, ::2])  # half size: 240 x 240 for our 480 x 480 renders


def run(env, agent: Optional[AuthorsAgent], args: Args, planned: list[int], bounds: tuple, out: str) -> dict:
    """The episodes; for each its return, length, whether it ended early, its goals or success."""
    limit = env.spec.max_episode_steps
    if args.policy == "random":
        env.action_space.seed(args.seed)
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    returns, lengths, early, goals, successes, rows = [], [], [], [], [], []
    outside = np.zeros(env.observation_space.shape[0])  # steps at which each dim lay outside the file's min/max
    for episode in range(args.episodes):
        obs, info = env.reset(seed=args.seed if episode == 0 else None)
        film = open_video(os.path.join(out, "video.mp4"), env, limit) if args.capture_video and episode == 0 else None
        if film is not None:
            film.append_data(frame(env))
        total, steps, done = 0.0, 0, False
        while not done:
            if agent is not None:
                z, action = agent.plan_and_act(obs)
            else:
                z = np.full(len(planned), np.nan, np.float32)
                action = env.action_space.sample() if args.policy == "random" else zero
            next_obs, reward, terminated, truncated, info = env.step(action)
            seen = next_obs.astype(np.float32)  # as their buffer held it (ddpg.py:395)
            outside += (seen < bounds[0]) | (seen > bounds[1])
            if args.save_trajectories:
                rows.append((episode, obs, z, next_obs))
            if film is not None:
                film.append_data(frame(env))
            total, steps, obs, done = total + float(reward), steps + 1, next_obs, terminated or truncated
        if film is not None:
            film.close()
        returns.append(total)
        lengths.append(steps)
        early.append(bool(terminated) or steps < limit)
        if "goals_reached" in info:
            goals.append(int(info["goals_reached"]))
        if "success" in info:
            successes.append(bool(info["success"]))
    if rows:
        write_trajectories(out, env.spec.id, rows, planned)
    return dict(
        returns=returns,
        lengths=lengths,
        early_ends=early,
        goals_reached=goals or None,
        success=successes or None,
        outside=(outside / sum(lengths)).tolist(),
    )


def write_trajectories(out: str, env_id: str, rows: list, planned: list[int]) -> None:
    episode, obs, z, next_obs = zip(*rows)
    os.makedirs(os.path.join(out, "trajectories"), exist_ok=True)
    np.savez_compressed(
        os.path.join(out, "trajectories", "step_000000000.npz"),
        obs=np.array(obs, dtype=np.float64),
        next_obs=np.array(next_obs, dtype=np.float64),
        targets=np.array(z, dtype=np.float32),
        target_dims=np.array(planned, dtype=np.int64),
        episode=np.array(episode, dtype=np.int64),
    )
    with open(os.path.join(out, "config.json"), "w") as f:  # what analysis/paths.py reads of a run's config
        json.dump({"args": {"env": env_id}}, f)


def report(result: dict, notebook: Optional[float]) -> None:
    r, n = np.array(result["returns"]), len(result["returns"])
    lengths, early = result["lengths"], sum(result["early_ends"])
    print(f"return: {r.mean():.1f} +- {r.std():.1f} over {n} episodes (min {r.min():.1f}, max {r.max():.1f})")
    if notebook is not None:
        print(f"their notebook (algo.test(5), their stack): {notebook:.1f}")
    print(
        f"episode length: mean {np.mean(lengths):.0f}, min {min(lengths)}, max {max(lengths)}; early ends {early}/{n}"
    )
    if result["goals_reached"] is not None:
        g = np.array(result["goals_reached"])
        print(f"goals reached: {g.mean():.2f} +- {g.std():.2f} an episode (total {g.sum()})")
    if result["success"] is not None:
        print(f"success rate: {np.mean(result['success']):.2f} ({sum(result['success'])}/{n})")


def report_outside(outside: list[float], layout: Optional[dict]) -> None:
    """The dims our env's observations most often left the file's [min_obs, max_obs] at (its 1st and 99th
    percentiles, widened: a few % outside is what their own buffer had), by component where the env names them."""
    names = {}
    for name, part in (layout or {}).items():
        for i in range(part.start, part.stop):
            names[i] = f"{name}[{i - part.start}]"
    top = np.argsort(outside)[::-1][:5]
    shown = ", ".join(f"{i} {names.get(i, '')} {outside[i]:.0%}".replace("  ", " ") for i in top if outside[i] > 0)
    print(f"observation dims most often outside the file's min/max: {shown or 'none'}")


def main(argv: Optional[list[str]] = None) -> dict:
    args = parse_cli(Args, sys.argv[1:] if argv is None else argv, __doc__)
    if args.episodes < 1:
        fail(f"--episodes {args.episodes}: need at least 1")
    task, algo = parse_name(args.model)
    params, sizes = read_agent(args.model, algo)
    env_id = args.env or ENV_IDS[task, algo]
    out = args.out or os.path.join(
        ROOT, "runs", "authors-agents", f"{task}_spp-{algo}__{env_id}__{args.policy}__{args.seed}"
    )
    torch.set_num_threads(1)
    env = make_env(env_id, args.capture_video)
    planned = check_sizes(env, env_id, task, sizes)
    agent = build(params, algo, sizes, planned) if args.policy == "agent" else None
    if args.capture_video or args.save_trajectories:
        os.makedirs(out, exist_ok=True)
    if args.capture_video:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                env.reset(seed=args.seed)
                env.render()
        except Exception as error:
            fail(f"--capture-video: {env_id} cannot render here ({type(error).__name__}); set MUJOCO_GL=egl")
    print(f"policy: {args.policy}; {args.episodes} episodes from seed {args.seed}")
    bounds = params["min_obs"].float().numpy(), params["max_obs"].float().numpy()
    result = run(env, agent, args, planned, bounds, out)
    report(result, NOTEBOOK_SCORES.get((task, algo)) if args.policy == "agent" else None)
    report_outside(result["outside"], getattr(env.unwrapped, "obs_layout", None))
    video = os.path.join(out, "video.mp4")
    if args.capture_video:
        size = os.path.getsize(video)
        if size > VIDEO_LIMIT:
            os.remove(video)
            fail(f"the video came out at {size} bytes, over {VIDEO_LIMIT}: removed")
        print(f"wrote {video} ({size} bytes)")
    if args.save_trajectories:
        print(f"wrote {os.path.join(out, 'trajectories', 'step_000000000.npz')} (python analysis/paths.py {out})")
    summary = dict(model=os.path.basename(args.model), env=env_id, policy=args.policy, seed=args.seed, **result)
    if args.json:
        try:
            with open(args.json, "w") as f:
                json.dump(summary, f)
        except OSError as error:
            fail(f"--json {args.json}: {error.strerror or error}")
    return summary


if __name__ == "__main__":
    main()
