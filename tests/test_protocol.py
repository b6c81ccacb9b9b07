"""--protocol paper|authors: the paper's algorithm unchanged, and each switch of the authors' code on a hand-made case.

The paper protocol must compute what the scripts computed before the switches existed: its eval.csv and model.pt
are compared byte for byte with those of the pinned commit below, run at test time from a git worktree of it, on
this machine and in this venv (CPUs differ in their floating point, so stored reference bytes would not do), on
gymnasium's own MuJoCo tasks (which this work does not change).
"""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import harness
import spp_ddpg
import spp_sac
import spp_td3

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PINNED = "e62acdf3578f0aa30bd4ce8223d3275a8c1255d5"  # the last commit before --protocol: the paper protocol's reference
SCRIPTS = {"spp_td3.py": spp_td3, "spp_ddpg.py": spp_ddpg, "spp_sac.py": spp_sac}
TINY = [
    "--total-timesteps",
    "600",
    "--random-samples",
    "250",
    "--eval-every",
    "100",
    "--eval-episodes",
    "2",
    "--batch-size",
    "32",
    "--cm-batch-size",
    "32",
    "--gradient-steps",
    "10",
    "--cm-update-every",
    "100",
    "--cm-update-batches",
    "5",
    "--quiet",
    "--env",
    "Hopper-v4",
    "--seed",
    "3",
]


def run(tree, script, run_dir, *flags, kill_at=None, expect=0):
    # Both trees under the same kernels: the pinned commit predates the portable mode, so the environment pins them
    # (what --portable sets) for both, and they compare like with like whatever CPU runs the test.
    env = dict(os.environ, OMP_NUM_THREADS="1", **harness.PORTABLE_SETTINGS)
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)  # conftest.SelfKilling: SIGKILL inside that env step
    command = ["--resume", str(run_dir)] if flags == ("--resume",) else [*TINY, "--run-dir", str(run_dir), *flags]
    done = subprocess.run(
        [sys.executable, os.path.join(tree, script), *command],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == expect, done.stderr[-2000:]
    return run_dir


def assert_same_files(ours, theirs, what):
    """Every eval*.csv and model*.pt the pinned commit's run wrote, byte for byte in ours."""
    written = sorted(p.name for p in theirs.iterdir() if p.name.startswith(("eval", "model")))
    assert {"eval.csv", "model.pt"} <= set(written)
    for name in written:
        assert (ours / name).read_bytes() == (theirs / name).read_bytes(), f"{what}: {name} differs"


@pytest.fixture(scope="module")
def pinned_tree(tmp_path_factory):
    """A worktree of the pinned commit, removed afterwards; skipped where the clone lacks the commit."""
    if shutil.which("git") is None:
        pytest.skip("no git on this machine: no reference to compare with")
    found = subprocess.run(["git", "-C", ROOT, "cat-file", "-e", f"{PINNED}^{{commit}}"], capture_output=True)
    if found.returncode != 0:
        pytest.skip(f"commit {PINNED} is not in this clone (a shallow clone?): no reference to compare with")
    tree = tmp_path_factory.mktemp("pinned") / "tree"
    subprocess.run(
        ["git", "-C", ROOT, "worktree", "add", "--detach", str(tree), PINNED], check=True, capture_output=True
    )
    yield str(tree)
    subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", str(tree)], capture_output=True)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
@pytest.mark.parametrize("mode", ["spp", "vanilla"])
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_paper_protocol_is_byte_identical_to_the_pinned_commit(tmp_path, pinned_tree, script, mode):
    flags = ["--vanilla"] if mode == "vanilla" else []
    ours = run(ROOT, script, tmp_path / "ours", *flags)
    theirs = run(pinned_tree, script, tmp_path / "pinned", *flags)
    assert_same_files(ours, theirs, f"{script} {mode}")


# App. E.1's "w/o state consistency" ablation, and the shadow experiment of Sec. 5.4 (three eval files, three models)
@pytest.mark.parametrize("flags", [["--no-consistency"], ["--shadow"]], ids=["ablation", "shadow"])
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_an_ablation_and_the_shadow_run_are_byte_identical_to_the_pinned_commit(tmp_path, pinned_tree, flags):
    ours = run(ROOT, "spp_td3.py", tmp_path / "ours", *flags)
    theirs = run(pinned_tree, "spp_td3.py", tmp_path / "pinned", *flags)
    assert_same_files(ours, theirs, " ".join(flags))


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_a_killed_and_resumed_run_is_byte_identical_to_the_pinned_commits_uninterrupted_one(tmp_path, pinned_tree):
    # killed at env step 430, inside an episode, after the random phase; resumed from the checkpoint at 400
    flags = ["--env", "conftest:KillableHopper-v4", "--checkpoint-every", "200"]
    ours = run(ROOT, "spp_td3.py", tmp_path / "ours", *flags, kill_at=430, expect=-signal.SIGKILL)
    assert not (ours / "model.pt").exists()
    run(ROOT, "spp_td3.py", ours, "--resume")
    theirs = run(pinned_tree, "spp_td3.py", tmp_path / "pinned", "--env", "conftest:KillableHopper-v4")
    assert_same_files(ours, theirs, "killed and resumed")


# ---- resolution: the protocol sets the switches, a flag given wins, config.json records them -------------------
SWITCHES = {
    "spp_td3.py": [
        "consistency_dims",
        "cm_arch",
        "vanilla_noise",
        "smoothing_noise",
        "target_updates",
        "policy_delay_unit",
        "exploration_clip",
        "frame_budget",
        "schedule",
    ],
    "spp_ddpg.py": ["consistency_dims", "cm_arch", "vanilla_noise", "exploration_clip", "frame_budget", "schedule"],
    "spp_sac.py": [
        "consistency_dims",
        "cm_arch",
        "vanilla_noise",
        "exploration_noise",
        "exploration_clip",
        "frame_budget",
        "schedule",
    ],
}


@pytest.mark.parametrize("script", sorted(SWITCHES))
def test_authors_protocol_sets_every_switch_and_a_flag_wins(script):
    spp = SCRIPTS[script]
    paper = spp.resolve_args(spp.Args(env="Ant-v4"))
    authors = spp.resolve_args(spp.Args(env="Ant-v4", protocol="authors"))
    for name in SWITCHES[script]:
        assert getattr(paper, name) == spp.PROTOCOLS["paper"]["all"][name]
        assert getattr(authors, name) == spp.PROTOCOLS["authors"]["all"][name] != getattr(paper, name)
    one = spp.resolve_args(spp.Args(env="Ant-v4", protocol="authors", cm_arch="paper"))
    assert one.cm_arch == "paper" and one.consistency_dims == "all"
    alone = spp.resolve_args(spp.Args(env="Ant-v4", cm_arch="authors"))  # one switch added to the paper protocol
    assert alone.cm_arch == "authors" and all(
        getattr(alone, n) == getattr(paper, n) for n in SWITCHES[script] if n != "cm_arch"
    )


def test_td3_authors_presets_follow_their_configs():
    r = spp_td3.resolve_args
    assert r(spp_td3.Args(env="AntPush-v0", protocol="authors")).consistency_threshold == 0.13
    assert r(spp_td3.Args(env="AntPush-v0")).consistency_threshold == 0.2
    ant = r(spp_td3.Args(env="Ant-v4", protocol="authors", vanilla=True))
    assert ant.random_samples == 0 and ant.learning_rate == 1e-4 and ant.exploration_noise == 0.2
    doggo = r(spp_td3.Args(env="DoggoGoal-v0", protocol="authors", vanilla=True))
    assert (doggo.learning_rate, doggo.exploration_noise, doggo.random_samples) == (3e-4, 0.2, 25_000)
    assert r(spp_td3.Args(env="DoggoGoal-v0", protocol="authors")).random_samples == 400_000


def test_ddpg_and_sac_authors_presets_follow_their_configs():
    d = spp_ddpg.resolve_args
    assert d(spp_ddpg.Args(protocol="authors")).cm_update_batches == 200 and d(spp_ddpg.Args()).cm_update_batches == 100
    v = d(spp_ddpg.Args(protocol="authors", vanilla=True))  # inferred from td3_base.yaml (no DDPG baseline config)
    assert (v.learning_rate, v.exploration_noise, v.random_samples) == (1e-4, 0.2, 0)
    sac = spp_sac.resolve_args(spp_sac.Args(protocol="authors"))
    assert (sac.learning_rate, sac.critic_learning_rate, sac.random_samples, sac.cm_update_every) == (
        1e-3,
        5e-4,
        50_000,
        10_000,
    )
    assert (sac.eval_every, sac.eval_episodes, sac.normalize_every, sac.exploration_noise) == (5000, 3, 1000, 0.1)
    paper = spp_sac.resolve_args(spp_sac.Args())
    assert (paper.eval_every, paper.eval_episodes, paper.cm_update_every, paper.exploration_noise) == (
        1000,
        10,
        1000,
        0.0,
    )
    vs = spp_sac.resolve_args(spp_sac.Args(protocol="authors", vanilla=True))
    assert (vs.random_samples, vs.eval_every, vs.eval_episodes, vs.critic_learning_rate) == (1000, 5000, 10, 1e-3)
    assert (vs.buffer_size, sac.buffer_size, paper.buffer_size) == (1_000_000,) * 3
    # train/safetygym/configs/sac_base.yaml: a 2M buffer for its 2M frames; SPP-SAC (no config there) follows it
    for vanilla in (False, True):
        doggo = spp_sac.resolve_args(spp_sac.Args(env="DoggoGoal-v1", protocol="authors", vanilla=vanilla))
        mujoco = spp_sac.resolve_args(spp_sac.Args(env="Ant-v4", protocol="authors", vanilla=vanilla))
        assert (doggo.preset, doggo.buffer_size, doggo.buffer_mode) == ("safety", 2_000_000, "stop")
        assert dataclasses.replace(doggo, env="Ant-v4", preset="mujoco", buffer_size=1_000_000) == mujoco
    table6 = spp_sac.resolve_args(spp_sac.Args(env="CarPush-v1"))
    assert dataclasses.replace(table6, env="Ant-v4", preset="mujoco") == paper


@pytest.mark.parametrize("script", [spp_ddpg, spp_td3, spp_sac])
def test_after_pretraining_budget_may_be_shorter_than_the_random_phase(script, capsys):
    """The safety preset's 400k random samples come on top of an authors' budget, so 300k frames is a run; under
    the paper's budget (every env step) it is not."""
    authors = script.resolve_args(
        script.Args(
            env="DoggoGoal-v0",
            protocol="authors",
            total_timesteps=300_000,
            buffer_size=3_000_000,
            random_samples=400_000,
        )
    )
    script.validate(authors)  # does not exit
    paper = script.resolve_args(
        script.Args(env="DoggoGoal-v0", total_timesteps=300_000, buffer_size=3_000_000, random_samples=400_000)
    )
    with pytest.raises(SystemExit):
        script.validate(paper)
    assert "must be below --total-timesteps" in capsys.readouterr().err


def test_config_json_records_the_protocol_and_every_switch(tmp_path):
    run(ROOT, "spp_td3.py", tmp_path / "a", "--protocol", "authors", "--smoothing-noise", "per-sample")
    args = json.loads((tmp_path / "a" / "config.json").read_text())["args"]
    assert args["protocol"] == "authors" and args["smoothing_noise"] == "per-sample"
    assert all(
        args[name] == spp_td3.PROTOCOLS["authors"]["all"][name]
        for name in SWITCHES["spp_td3.py"]
        if name != "smoothing_noise"
    )


# ---- each switch on a hand-made case ----------------------------------------------------------------------------
def test_consistency_over_all_dims_leaves_constant_dims_raw():
    # Three planned dims; the last is constant in D (lo == hi == 0.5), as the authors' Ant contact forces were.
    for spp in SCRIPTS.values():
        norm = spp.TargetNormalizer(3, torch.device("cpu"), all_dims=True)
        norm.update(torch.tensor([[0.0, -2.0, 0.5], [2.0, 2.0, 0.5]] * 50))
        u = torch.tensor([[0.5, -0.5, 0.3]])
        s_next = torch.tensor([[1.5, 0.0, 0.5]])
        lo, hi = norm.lo.numpy(), norm.hi.numpy()
        unit = [
            (1.5 - (hi[0] + lo[0]) / 2) / ((hi[0] - lo[0]) / 2),
            (0.0 - (hi[1] + lo[1]) / 2) / ((hi[1] - lo[1]) / 2),
            0.5,
        ]  # the constant dim: its raw value (their normalize() skips dims whose bounds are equal)
        expect = np.mean((np.array([0.5, -0.5, 0.3]) - np.array(unit)) ** 2)
        assert float(norm.consistency_distance(u, s_next)) == pytest.approx(expect, rel=1e-6)
        paper = spp.TargetNormalizer(3, torch.device("cpu"))
        paper.update(torch.tensor([[0.0, -2.0, 0.5], [2.0, 2.0, 0.5]] * 50))
        expect_paper = np.mean((np.array([0.5, -0.5]) - np.array(unit[:2])) ** 2)
        assert float(paper.consistency_distance(u, s_next)) == pytest.approx(expect_paper, rel=1e-6)


def test_authors_cm_is_their_basic_acm():
    for spp in SCRIPTS.values():
        torch.manual_seed(0)
        cm = spp.ControlModel(3, 2, -0.4 * np.ones(2), 0.4 * np.ones(2), arch="authors")
        assert (
            sum(p.numel() for p in cm.parameters()) == 5 * 100 + 100 + 100 * 50 + 50 + 5 * 50 + 50 + 50 * 2 + 2 + 1 + 2
        )
        with torch.no_grad():
            cm.out_scale.fill_(3.0)
            cm.skip_gain.fill_(0.5)
        x = torch.randn(4, 5)
        h = torch.tanh(cm.fc2(torch.tanh(cm.fc1(x))) + 0.5 * cm.skip(x))
        torch.testing.assert_close(cm(x[:, :3], x[:, 3:]), 3.0 * torch.tanh(cm.out(h)))
        assert cm(10 * x[:, :3], 10 * x[:, 3:]).abs().max() > 0.4, "not bounded to the action range"


def td3_agent(**overrides):
    args = spp_td3.resolve_args(spp_td3.Args(env="ToyPoint-v0", **{"random_samples": 100, **overrides}))
    env = gym.make("ToyPoint-v0")
    return args, spp_td3.SPPTD3(args, 3, env.action_space, [0, 1], torch.device("cpu")), env


def filled_buffer(args, n=300):
    buffer = harness.ReplayBuffer(1000, 3, 1, "stop", torch.device("cpu"))
    rng = np.random.default_rng(0)
    for t in range(n):
        buffer.add(
            rng.normal(size=3), rng.uniform(-2, 2, 1), float(rng.normal()), rng.normal(size=3), t % 25 == 24, False
        )
    return buffer


@pytest.mark.parametrize(
    "unit, delay, updates, expect_actor, expect_targets",
    [
        ("step", "actor-steps", 50, 25, 25),
        ("block", "critic-steps", 100, 50, 50),
        ("block", "critic-steps", 150, 0, 50),
        ("step", "critic-steps", 50, 25, 50),
    ],
)
def test_td3_actor_and_polyak_updates_per_block(monkeypatch, unit, delay, updates, expect_actor, expect_targets):
    args, agent, _ = td3_agent(policy_delay_unit=unit, target_updates=delay)
    buffer = filled_buffer(args)
    agent.normalizer.update(buffer.sample(200).next_obs[:, :2])
    counts = {"actor": 0, "targets": 0}
    actor, targets = agent.update_actor_and_lambda, agent.update_targets
    monkeypatch.setattr(
        agent, "update_actor_and_lambda", lambda b: counts.__setitem__("actor", counts["actor"] + 1) or actor(b)
    )
    monkeypatch.setattr(
        agent, "update_targets", lambda: counts.__setitem__("targets", counts["targets"] + 1) or targets()
    )
    spp_td3.update_block(agent, buffer, args, frame=updates)
    assert (counts["actor"], counts["targets"]) == (expect_actor, expect_targets)


@pytest.mark.parametrize("mode", ["per-sample", "per-batch"])
def test_td3_smoothing_noise_per_sample_or_one_for_the_batch(mode):
    args, agent, _ = td3_agent(smoothing_noise=mode, vanilla=True, random_samples=0)
    s = torch.zeros(64, 3)
    b = harness.Batch(s, torch.zeros(64, 1), torch.zeros(64), s, torch.zeros(64))
    y = agent.td_target(b)
    # identical rows give identical targets up to the matmul's rounding, which may differ by row position
    assert (y.std() < 1e-6) == (mode == "per-batch") and (y.std() > 1e-3) == (mode == "per-sample")


@pytest.mark.parametrize("script", ["spp_td3.py", "spp_ddpg.py"])
@pytest.mark.parametrize("mode, std", [("scaled", 0.2 * 2.0), ("absolute", 0.2)])
def test_vanilla_exploration_noise_scaled_or_in_action_units(script, mode, std):
    # ToyPoint's actions lie in [-2, 2]: scaled noise 0.2 is 0.4 in action units, absolute noise 0.2 is 0.2.
    spp = SCRIPTS[script]
    args = spp.resolve_args(
        spp.Args(env="ToyPoint-v0", vanilla=True, random_samples=0, vanilla_noise=mode, exploration_noise=0.2)
    )
    agent = (spp_td3.SPPTD3 if spp is spp_td3 else spp_ddpg.SPPDDPG)(
        args, 3, gym.make("ToyPoint-v0").action_space, [0, 1], torch.device("cpu")
    )
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.zero_()
    torch.manual_seed(0)
    actions = np.array([agent.explore(np.zeros(3)) for _ in range(4000)])
    assert actions.std() == pytest.approx(std, rel=0.05)


def test_sac_authors_noise_is_added_to_the_sample_and_clipped_at_1_1():
    args = spp_sac.resolve_args(spp_sac.Args(env="ToyPoint-v0", protocol="authors", random_samples=100))
    agent = spp_sac.SPPSAC(args, 3, gym.make("ToyPoint-v0").action_space, [0, 1], torch.device("cpu"))
    plans = []
    agent.to_action = lambda s, u: u.clone()  # look at the plan u itself
    with torch.no_grad():  # the sample pinned at tanh(5) ~ 1 (tiny std): the noise alone spreads it, past 1 too
        last = agent.actor.net[-1]
        last.weight.zero_()
        last.bias[:2].fill_(5.0)
        last.bias[2:].fill_(-20.0)
    torch.manual_seed(0)
    for _ in range(2000):
        plans.append(agent.explore(np.zeros(3)))
    plans = np.array(plans)
    assert plans.max() == pytest.approx(1.1) and plans.min() < 0.9
    assert plans[plans < 1.1].std() == pytest.approx(0.1, rel=0.3)


# ---- the authors' MuJoCo observations (envs/mujoco_authors.py) --------------------------------------------------
def rollout(env, steps=200, seed=0):
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-0.4, 0.4, (steps, env.action_space.shape[0]))
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if terminated or truncated:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize(
    "env_id, reference, kwargs, live",
    [
        ("AntZeroContacts-v0", "Ant-v4", {}, False),
        ("AntContacts-v0", "Ant-v4", {"use_contact_forces": True}, True),
        ("HumanoidZeroContacts-v0", "Humanoid-v4", {}, False),
    ],
)
def test_authors_mujoco_observations_and_rewards(env_id, reference, kwargs, live):
    import envs  # noqa: F401

    obs, rewards = rollout(gym.make(env_id))
    ref_obs, ref_rewards = rollout(gym.make(reference, **kwargs))
    assert obs.shape[1] == {"Ant-v4": 111, "Humanoid-v4": 376}[reference]
    np.testing.assert_array_equal(rewards, ref_rewards)  # the same dynamics and reward terms
    if live:
        np.testing.assert_array_equal(obs, ref_obs)
        assert np.abs(obs[:, -84:]).max() == 1.0  # clipped to [-1, 1], and some reach it
    else:
        assert np.all(obs[:, -84:] == 0)
        np.testing.assert_array_equal(obs[:, :-84], ref_obs[:, : obs.shape[1] - 84])
    if reference == "Ant-v4" and not live:  # Ant-v4's default reward has no contact cost, as theirs with zero forces
        np.testing.assert_array_equal(rewards, rollout(gym.make("Ant-v4"))[1])
