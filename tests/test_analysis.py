"""analysis/: the buffer study of App. E.2 (Fig. 8) and the planned-path plots of Fig. 5c/5d.

Two tiny InvertedPendulum-v5 runs (SPP-TD3 and TD3, 600 steps, ~5 s each) give real checkpointed buffers; the
trajectory files that --save-eval-trajectories writes are made here as fixtures.
"""

import json
import os
import shutil
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

import envs  # noqa: F401
import harness
from analysis import buffer_distribution as bd
from analysis import paths

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = [
    "--env",
    "InvertedPendulum-v5",
    "--total-timesteps",
    "600",
    "--random-samples",
    "200",
    "--eval-every",
    "200",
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
    "--seed",
    "1",
]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_one_error_line(capsys, exit_info, *phrases):
    err = capsys.readouterr().err
    assert exit_info.value.code not in (0, None)
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: "), err
    assert "Traceback" not in err
    for phrase in phrases:
        assert phrase in err, err


def is_png(path):
    with open(path, "rb") as f:
        return f.read(8) == PNG_MAGIC and os.path.getsize(path) > 10_000


# ----------------------------------------------------------------------------- encoder and entropies
def test_encoder_is_deterministic_and_leaves_the_callers_rng_alone():
    x = torch.randn(64, 7)
    before = torch.get_rng_state()
    same = [bd.make_encoder(7, seed=3)(x) for _ in range(2)]
    assert torch.equal(torch.get_rng_state(), before)
    other = bd.make_encoder(7, seed=4)(x)
    assert same[0].shape == (64, 2)
    assert torch.equal(same[0], same[1])
    assert not torch.allclose(same[0], other)
    layers = [m for m in bd.make_encoder(7, seed=3) if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in layers] == [(7, 20), (20, 10), (10, 2)]
    # PyTorch's default init: every weight and bias within +-1/sqrt(fan_in)
    assert all(
        m.weight.abs().max() <= m.in_features**-0.5 and m.bias.abs().max() <= m.in_features**-0.5 for m in layers
    )


def test_cross_entropy_of_a_distribution_with_itself_is_its_entropy():
    rng = np.random.default_rng(0)
    counts = rng.integers(0, 5, size=400).astype(float)
    counts[:50] = 0  # empty cells, which the smoothing fills
    p = bd.smoothed(counts, 1e-6)
    assert p.sum() == pytest.approx(1.0) and p.min() > 0
    assert bd.cross_entropy(p, p) == pytest.approx(bd.entropy(p), rel=1e-12)
    assert bd.entropy(p) == pytest.approx(-np.sum(p * np.log(p)), rel=1e-12)
    uniform = bd.smoothed(np.ones(256), 1e-6)
    assert bd.entropy(uniform) == pytest.approx(np.log(256), rel=1e-9)


def test_cross_entropy_with_another_distribution_exceeds_the_entropy_by_the_kl_divergence():
    rng = np.random.default_rng(1)
    p = bd.smoothed(rng.integers(0, 9, size=100).astype(float), 1e-6)
    for _ in range(5):
        q = bd.smoothed(rng.integers(0, 9, size=100).astype(float), 1e-6)
        kl = np.sum(p * np.log(p / q))
        assert bd.cross_entropy(p, q) > bd.entropy(p)
        assert bd.cross_entropy(p, q) - bd.entropy(p) == pytest.approx(kl, rel=1e-9)
    # a cell q never visited costs about log(1/epsilon)
    point, elsewhere = np.zeros(100), np.zeros(100)
    point[0], elsewhere[1] = 1, 1
    unseen = bd.cross_entropy(bd.smoothed(point, 1e-6), bd.smoothed(elsewhere, 1e-6))
    assert unseen == pytest.approx(np.log(1e6), rel=1e-3)


def test_cells_agree_with_numpys_2d_histogram():
    points = np.random.default_rng(2).normal(size=(500, 2))
    edges = bd.grid([points[:250], points[250:]], bins=7)
    counts = np.bincount(bd.cells(points, edges), minlength=49).reshape(7, 7)
    assert np.array_equal(counts, np.histogram2d(*points.T, bins=edges)[0])
    assert edges[0][0] == points[:, 0].min() and edges[1][-1] == points[:, 1].max()


def test_amounts_are_evenly_spaced_and_end_with_all():
    assert bd.amounts(400, 4) == [100, 200, 300, 400]
    assert bd.amounts(3, 20) == [1, 2, 3]


# ----------------------------------------------------------------------------- buffer loading
def write_run(run_dir, buffer, env="ToyPoint-v0", random_samples=0, **args):
    """A run directory as spp_td3.py leaves it: config.json and a checkpoint of `buffer`."""
    os.makedirs(run_dir, exist_ok=True)
    config = {
        "args": {
            "env": env,
            "exp_name": "spp_td3",
            "vanilla": False,
            "seed": 1,
            "buffer_size": buffer.capacity,
            "buffer_mode": buffer.mode,
            "random_samples": random_samples,
            **args,
        },
        "obs_dim": buffer.obs.shape[1],
        "action_dim": buffer.actions.shape[1],
        "target_dims": [0],
    }
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(config, f)
    harness.Checkpoints(str(run_dir), "spp_td3").save({"step": buffer.added}, {bd.BUFFER: buffer})


def counting_buffer(capacity, mode, transitions, episode_every=7):
    """A buffer whose transition k has s_t = (k, -k): collection order can be read off the states."""
    buffer = harness.ReplayBuffer(capacity, 2, 1, mode, torch.device("cpu"))
    for k in range(transitions):
        buffer.add(np.array([k, -k]), np.zeros(1), 0.0, np.array([k + 1, -k - 1]), (k + 1) % episode_every == 0, False)
    return buffer


@pytest.mark.parametrize(
    "mode, capacity, random_samples, first_kept, start",
    [("stop", 30, 5, 0, 5), ("fifo", 10, 18, 15, 3), ("fifo", 10, 4, 15, 0)],
)
def test_loader_gives_the_states_in_collection_order_after_the_random_phase(
    tmp_path, mode, capacity, random_samples, first_kept, start
):
    write_run(tmp_path / "run", counting_buffer(capacity, mode, 25), random_samples=random_samples)
    run = bd.load_run(str(tmp_path / "run"), include_random_phase=False)
    kept = 25 - first_kept
    assert (run.buffer.size, run.buffer.added, run.overwritten, run.start) == (kept, 25, first_kept, start)
    got = torch.cat(list(bd.chunks(run, size=4)))  # several chunks, in order
    expected = torch.arange(first_kept + start, 25, dtype=torch.float32)
    assert torch.equal(got, torch.stack([expected, -expected], 1))
    assert bd.load_run(str(tmp_path / "run"), include_random_phase=True).start == 0


def test_runs_are_labelled_and_read_by_the_script_that_wrote_them():
    cases = {
        ("spp_td3", False): ("SPP-TD3", "spp_td3"),
        ("td3", True): ("TD3", "spp_td3"),
        ("ddpg", True): ("DDPG", "spp_ddpg"),
        ("spp_sac", False): ("SPP-SAC", "spp_sac"),
        ("spp_td3_no_consistency", False): ("spp_td3_no_consistency", "spp_td3"),
        ("my_experiment", False): ("my_experiment", "spp_td3"),
    }
    for (exp_name, vanilla), (label, script) in cases.items():
        args = {"exp_name": exp_name, "vanilla": vanilla}
        assert (bd.label_of(args), bd.script_of({"args": args}).__name__) == (label, script)


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """A real SPP-TD3 run and its vanilla twin, one at a time (the machine is shared)."""
    root = tmp_path_factory.mktemp("runs")
    dirs = {}
    for name, extra in (("spp", []), ("vanilla", ["--vanilla"])):
        dirs[name] = str(root / name)
        subprocess.run(
            [sys.executable, "spp_td3.py", *TINY, *extra, "--run-dir", dirs[name]], cwd=ROOT, check=True, timeout=120
        )
    return dirs


def test_loader_reads_a_real_runs_buffer_exactly(tiny_runs):
    spp, vanilla = (bd.load_run(tiny_runs[name], include_random_phase=True) for name in ("spp", "vanilla"))
    assert (spp.buffer.size, spp.buffer.added, spp.buffer.ptr) == (600, 600, 600)
    assert (spp.label, vanilla.label) == ("SPP-TD3", "TD3")
    states = [torch.cat(list(bd.chunks(run))) for run in (spp, vanilla)]
    # the first state is the seeded reset's, as float32
    first, _ = gym.make("InvertedPendulum-v5").reset(seed=1)
    assert torch.equal(states[0][0], torch.tensor(first, dtype=torch.float32))
    # one seed, one random phase: the two scripts collected the same 200 transitions, then their own
    assert torch.equal(states[0][:200], states[1][:200])
    assert not torch.equal(states[0][200:], states[1][200:])
    # a stop buffer keeps s_t of transition k in row k
    assert torch.equal(states[0], spp.buffer.obs[:600])
    assert bd.load_run(tiny_runs["spp"], include_random_phase=False).start == 200


def test_buffer_distribution_writes_the_figure_and_the_numbers(tiny_runs, tmp_path, capsys):
    out = bd.main(
        [
            tiny_runs["spp"],
            tiny_runs["vanilla"],
            "--out",
            str(tmp_path),
            "--curve-points",
            "4",
            "--fractions",
            "0.5",
            "1",
        ]
    )
    assert out["png"] == str(tmp_path / "buffer_distribution_spp_vs_vanilla.png")
    assert is_png(out["png"])
    with open(out["csv"]) as f:
        rows = [
            dict(zip(header, map(float, line.split(",")))) for header in [f.readline().strip().split(",")] for line in f
        ]
    assert [r["transitions"] for r in rows] == [100, 200, 300, 400]
    assert all(r["cross_entropy_ab"] > r["entropy_a"] > 0 and r["cross_entropy_ba"] > r["entropy_b"] for r in rows)
    assert all(r["entropy_a"] <= np.log(50 * 50) for r in rows)
    printed = capsys.readouterr().out
    assert "| 400 | 1.00 |" in printed and open(out["md"]).read() in printed


def test_buffer_distribution_of_a_run_with_itself_is_its_entropy(tiny_runs, tmp_path, capsys):
    out = bd.main(
        [
            tiny_runs["spp"],
            tiny_runs["spp"],
            "--out",
            str(tmp_path),
            "--curve-points",
            "3",
            "--standardize",
            "--bins",
            "20",
        ]
    )
    with open(out["csv"]) as f:
        header = f.readline().strip().split(",")
        rows = [dict(zip(header, map(float, line.split(",")))) for line in f]
    assert len(rows) == 3
    assert all(r["cross_entropy_ab"] == pytest.approx(r["entropy_a"], rel=1e-5) for r in rows)


def test_buffer_distribution_of_a_shadow_run_compares_its_two_buffers(tmp_path, capsys):
    run = str(tmp_path / "shadow")
    subprocess.run(
        [
            sys.executable,
            "spp_td3.py",
            *TINY,
            "--total-timesteps",
            "300",
            "--eval-episodes",
            "1",
            "--shadow",
            "--run-dir",
            run,
        ],
        cwd=ROOT,
        check=True,
        timeout=120,
    )
    out = bd.main([run, "--curve-points", "2", "--fractions", "1"])
    assert out["png"] == str(tmp_path / "buffer_distribution_shadow.png") and is_png(out["png"])
    printed = capsys.readouterr().out
    assert "SPP-TD3 (" + run + ", buffer spp_td3" in printed and "TD3 (" + run + ", buffer td3" in printed
    spp, vanilla = (bd.load_run(run, True, name) for name, _ in bd.SHADOW_BUFFERS)
    assert spp.buffer.size == vanilla.buffer.size == 300
    first, second = (torch.cat(list(bd.chunks(r))) for r in (spp, vanilla))
    assert torch.equal(first[:200], second[:200]) and not torch.equal(first[200:], second[200:])


@pytest.mark.parametrize(
    "case", ["missing", "no_config", "no_checkpoint", "damaged", "other_env", "bad_fraction", "only_random", "one_run"]
)
def test_buffer_distribution_bad_input_is_one_line(tiny_runs, tmp_path, capsys, case):
    spp, vanilla = tiny_runs["spp"], tiny_runs["vanilla"]
    copy = str(tmp_path / "copy")
    flags, phrase = (
        [],
        {
            "missing": "no such run directory",
            "no_config": "no config.json",
            "no_checkpoint": "no checkpoint",
            "damaged": "cannot read its replay buffer",
            "other_env": "different envs",
            "bad_fraction": "--fractions",
            "only_random": "after the random phase",
            "one_run": "not a --shadow run",
        }[case],
    )
    if case == "missing":
        vanilla = str(tmp_path / "nowhere")
    elif case == "no_config":
        vanilla = str(tmp_path)
    else:
        shutil.copytree(vanilla, copy)
        vanilla = copy
    if case == "no_checkpoint":
        shutil.rmtree(os.path.join(copy, "checkpoint"))
    elif case == "damaged":
        with open(os.path.join(copy, "checkpoint", "state.pt"), "r+b") as f:
            f.truncate(100)
    elif case in ("other_env", "only_random"):
        with open(os.path.join(copy, "config.json")) as f:
            config = json.load(f)
        if case == "other_env":
            config["args"]["env"] = "Hopper-v5"
        else:
            config["args"]["random_samples"] = 600
        with open(os.path.join(copy, "config.json"), "w") as f:
            json.dump(config, f)
    elif case == "bad_fraction":
        flags = ["--fractions", "0.5", "1.5"]
    runs = [spp] if case == "one_run" else [spp, vanilla]
    with pytest.raises(SystemExit) as exit_info:
        bd.main([*runs, "--out", str(tmp_path), *flags])
    assert_one_error_line(capsys, exit_info, phrase)


def test_scripts_run_from_the_command_line_and_fail_in_one_line(tmp_path):
    for script in ("analysis/buffer_distribution.py", "analysis/paths.py"):
        runs = [str(tmp_path / "nowhere")] * (2 if "buffer" in script else 1)
        result = subprocess.run([sys.executable, script, *runs], cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2
        assert result.stderr.startswith("error: ") and len(result.stderr.strip().splitlines()) == 1, result.stderr


# ----------------------------------------------------------------------------- planned paths
def trajectory_fixture(
    run_dir, env="AntPush-v0", obs_dim=32, target_dims=range(30), step=5000, episodes=2, steps=40, vanilla=False, seed=0
):
    """RUN/config.json and RUN/trajectories/step_N.npz in --save-eval-trajectories' format: the ant walks a
    noisy line, and every plan z_t aims 0.5 to the right (+x) of the s_{t+1} it led to."""
    rng = np.random.default_rng(seed)
    os.makedirs(os.path.join(run_dir, "trajectories"), exist_ok=True)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump({"args": {"env": env, "vanilla": vanilla}, "obs_dim": obs_dim, "target_dims": list(target_dims)}, f)
    obs, next_obs, episode = [], [], []
    for e in range(episodes):
        walk = np.cumsum(rng.normal(0.1, 0.05, size=(steps + 1, obs_dim)), axis=0)
        obs.append(walk[:-1])
        next_obs.append(walk[1:])
        episode.append(np.full(steps, e))
    obs, next_obs, episode = np.concatenate(obs), np.concatenate(next_obs), np.concatenate(episode)
    dims = np.array(list(target_dims), dtype=np.int64)
    targets = next_obs[:, dims].astype(np.float32)
    targets[:, dims == 0] += 0.5
    if vanilla:
        targets[:] = np.nan
    path = os.path.join(run_dir, "trajectories", f"step_{step:09d}.npz")
    np.savez(path, obs=obs, targets=targets, target_dims=dims, episode=episode.astype(np.int64), next_obs=next_obs)
    return path


def test_antpush_declares_the_torsos_position_dims():
    env = gym.make("AntPush-v0")
    assert env.unwrapped.position_dims == (0, 1)
    env.reset(seed=3)
    for _ in range(20):
        obs, *_ = env.step(env.action_space.sample())
    model, data = env.unwrapped.model, env.unwrapped.data
    mujoco.mj_kinematics(model, data)  # a step leaves xpos at the state before its last integration
    torso = data.body("torso").xpos[:2]
    assert np.allclose(obs[list(env.unwrapped.position_dims)], torso)
    assert abs(torso).max() > 0.01  # not trivially at the origin's zeros


def test_paths_plots_the_last_evaluation_with_the_maze(tmp_path, capsys):
    run = str(tmp_path / "run")
    trajectory_fixture(run, step=5000, seed=1)
    trajectory_fixture(run, step=10000, seed=2)
    out = paths.main([run])
    assert out == os.path.join(run, "paths_step_000010000.png") and is_png(out)
    printed = capsys.readouterr().out.splitlines()
    episode_lines = [line for line in printed if line.startswith("episode ")]
    assert len(episode_lines) == 2
    assert all(line.endswith("in the plane 0.500") for line in episode_lines)  # the fixture's +0.5 in x
    # the earlier evaluation and one episode, on request
    out = paths.main([run, "--step", "5000", "--episodes", "1", "--out", str(tmp_path / "one.png")])
    assert is_png(out) and "episode 1: 40 steps" in capsys.readouterr().out


def test_paths_draws_antpushs_walls_block_and_goal():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = paths.make_env("AntPush-v0")
    figure, axis = plt.subplots()
    paths.draw_antpush(axis, env)
    rectangles = [p for p in axis.patches if type(p).__name__ == "Rectangle"]
    assert len(rectangles) == 8  # the 7 merged wall boxes and the block
    block = [p for p in rectangles if p.get_label() == "block at the start"][0]
    centre = (block.get_x() + block.get_width() / 2, block.get_y() + block.get_height() / 2)
    assert centre == pytest.approx((0, 8))
    goal = [p for p in axis.patches if p.get_label() == "goal"][0]
    assert tuple(goal.center) == pytest.approx((0, 19)) and goal.radius == pytest.approx(5)
    plt.close(figure)


@pytest.mark.parametrize("kind, message", [("vanilla", "plans nothing"), ("unplanned", "cannot be drawn")])
def test_paths_without_a_plan_draws_the_actual_path_and_says_why(tmp_path, capsys, kind, message):
    run = str(tmp_path / "run")
    if kind == "vanilla":
        trajectory_fixture(run, vanilla=True)
    else:
        trajectory_fixture(run, target_dims=range(2, 30))  # x, y not planned
    out = paths.main([run])
    assert is_png(out)
    lines = [line for line in capsys.readouterr().out.splitlines() if message in line]
    assert len(lines) == 1


def test_paths_takes_position_dims_for_an_env_that_declares_none(tmp_path, capsys):
    run = str(tmp_path / "run")
    path = trajectory_fixture(run, env="InvertedPendulum-v5", obs_dim=4, target_dims=range(4))
    with pytest.raises(SystemExit) as exit_info:
        paths.main([run])
    assert_one_error_line(capsys, exit_info, "declares no position_dims", "--position-dims")
    out = paths.main([path, "--position-dims", "0", "1"])  # the .npz itself: the figure goes next to it
    assert out == os.path.join(os.path.dirname(path), "paths_step_000005000.png") and is_png(out)


@pytest.mark.parametrize(
    "case, phrase",
    [
        ("empty", "no trajectories"),
        ("step", "--step 7"),
        ("episode", "--episodes 9"),
        ("dims", "position dims"),
        ("fields", "lacks targets"),
    ],
)
def test_paths_bad_input_is_one_line(tmp_path, capsys, case, phrase):
    run = str(tmp_path / "run")
    path = trajectory_fixture(run)
    flags = {"step": ["--step", "7"], "episode": ["--episodes", "9"], "dims": ["--position-dims", "0", "32"]}.get(
        case, []
    )
    if case == "empty":
        os.remove(path)
    elif case == "fields":
        with np.load(path) as data:
            kept = {k: data[k] for k in data if k != "targets"}
        np.savez(path, **kept)
    with pytest.raises(SystemExit) as exit_info:
        paths.main([run, *flags])
    assert_one_error_line(capsys, exit_info, phrase)
