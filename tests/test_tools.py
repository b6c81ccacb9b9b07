"""The measuring tools of benchmarks/ on tiny runs: they run on the scripts' current code and print their figures."""

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(*cmd, timeout=600):
    out = subprocess.run([sys.executable, *cmd], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_throughput_prints_every_figure_for_each_mode():
    out = run(
        "benchmarks/throughput.py",
        "--env",
        "InvertedPendulum-v4",
        "--algos",
        "td3",
        "--rounds",
        "1",
        "--reference-updates",
        "20",
        "--fills",
        "1000",
        "2000",
        "--random-samples",
        "1000",
        "--train-steps",
        "500",
        "--repeats",
        "1",
    )
    rows = {
        tuple(cells[:2]): cells[2:]
        for cells in (
            [c.strip() for c in line.strip("|").split("|")] for line in out.splitlines() if line.startswith("| TD3")
        )
    }
    assert set(rows) == {("TD3", "reference"), ("TD3", "vanilla"), ("TD3", "SPP")}
    number = re.compile(r"^\d+(\.\d+)?$")
    for mode in ("vanilla", "SPP"):
        ups_small, ups_large, flat, sps, x_reference, _, rss = rows[("TD3", mode)]
        assert all(number.match(v) for v in (ups_small, ups_large, flat, sps, x_reference, rss)), rows[("TD3", mode)]
        assert float(ups_small) > 0 and float(sps) > 0 and float(rss) > 100
        # the ratio is of the unrounded rates, printed to 0.01, and each rate is printed to 1 update/s:
        # it must lie within what the rounded rates allow (CI once printed 76 and 63 updates/s with 0.84)
        small, large = float(ups_small), float(ups_large)
        assert (large - 0.5) / (small + 0.5) - 0.005 <= float(flat) <= (large + 0.5) / (small - 0.5) + 0.005
    assert number.match(rows[("TD3", "SPP")][5])  # SPP/vanilla
    assert "1M-transition replay buffer allocates" in out


@pytest.mark.parametrize("flags", [[], ["--vanilla"]])
def test_run_profile_times_the_pieces_of_a_real_run(flags):
    out = run(
        "benchmarks/run_profile.py",
        "spp_td3.py",
        "--env",
        "InvertedPendulum-v4",
        "--total-timesteps",
        "1500",
        "--random-samples",
        "1000",
        "--eval-every",
        "500",
        "--eval-episodes",
        "1",
        *flags,
    )
    pieces = {line.split()[0]: line.split()[1:] for line in out.splitlines()[2:] if not line.startswith("training")}
    assert int(pieces["update_block"][1]) == 10 and int(pieces["env_step"][1]) == 1500
    assert int(pieces["explore"][1]) == 500 and int(pieces["evaluate"][1]) == 2  # at 1000 and 1500
    assert ("train_cm" in pieces) == (not flags) and ("normaliser" in pieces) == (not flags)
    assert re.search(r"training phase: 500 env steps in [\d.]+ s, \d+ env steps/s", out)


def test_protocol_check_groups_runs_by_protocol_and_switch(tmp_path):
    import json

    import spp_td3

    def fake(root, name, returns, **overrides):
        d = tmp_path / root / name
        d.mkdir(parents=True)
        args = {**vars(spp_td3.resolve_args(spp_td3.Args(env="Ant-v4", **overrides)))}
        (d / "config.json").write_text(json.dumps({"args": args}))
        rows = "".join(f"{5000 * (i + 1)},{r},0.0,\n" for i, r in enumerate(returns))
        (d / "eval.csv").write_text("env_step,return_mean,return_std,success_rate\n" + rows)
        return d

    fake("p", "a1", [1, 2, 3, 4]).joinpath("model.pt").write_text("")
    fake("p", "a2", [3, 4, 5, 6])
    fake("p", "b1", [10, 20, 30, 40], cm_arch="authors")
    out = run("benchmarks/protocol_check.py", str(tmp_path / "p"), "--out", str(tmp_path / "out"), "--at", "10000")
    assert "| paper SPP-TD3 | 2 | 3 ± 1 (n=2) | 4 ± 1 |" in out
    assert "| paper SPP-TD3 + cm_arch=authors | 1 | 20 ± 0 (n=1) | 30 ± 0 |" in out
    assert (tmp_path / "out" / "check.png").exists() and (tmp_path / "out" / "runs" / "a1" / "FINISHED").exists()
    assert not (tmp_path / "out" / "runs" / "a2" / "FINISHED").exists()


def test_cost_reads_the_learning_phase_speed_from_the_event_files_and_scales_it(tmp_path):
    import hashlib
    import json

    from torch.utils.tensorboard import SummaryWriter

    def fake(name, args, evals, env="Ant-v4", root="grid"):
        d = tmp_path / root / name
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"args": {"env": env, "seed": 1, **args}}))
        rows = "".join(f"{step},0.0,0.0,\n" for step, _ in evals)
        (d / "eval.csv").write_text("env_step,return_mean,return_std,success_rate\n" + rows)
        digest = hashlib.sha256((d / "eval.csv").read_bytes()).hexdigest()
        (d / "FINISHED").write_text(json.dumps({"sha256": {"eval.csv": digest}}))  # as benchmark.py marks a run
        with SummaryWriter(str(d)) as writer:
            for step, wall in evals:
                writer.add_scalar("charts/eval_return", 0.0, step, walltime=1e9 + wall)

    # vanilla: the random phase (1000 frames) is on the x axis; only the intervals after it count: 30 s, 2000 frames
    fake(
        "td3",
        {"exp_name": "td3", "vanilla": True, "random_samples": 1000},
        [(1000, 0), (2000, 10), (3000, 20), (4000, 40)],
    )
    # SPP under the authors' protocol: the x axis starts after the pre-training samples: 6 s, 2000 frames
    args = {"exp_name": "spp_td3", "vanilla": False, "random_samples": 5000, "frame_budget": "after-pretraining"}
    fake("spp", args, [(1000, 100), (2000, 102), (3000, 106)])
    fake("unfinished", {"exp_name": "spp_ddpg", "random_samples": 0}, [(1000, 0), (2000, 1)])
    (tmp_path / "grid" / "unfinished" / "FINISHED").unlink()
    out = run("benchmarks/cost.py", str(tmp_path / "grid"), "--seeds", "10", "--frames", "3000000")
    assert "| Ant-v4 | TD3 | 1 | 15.0 (one run) | 125 |" in out  # 15 ms x 3M x 10 / 3600 s
    assert "| Ant-v4 | SPP-TD3 | 1 | 3.0 (one run) | 25 |" in out
    assert "SPP-DDPG" not in out and "| all | | | | 150 CPU-hours |" in out

    # the authors' fig4 grid at the measured rate: TD3 on DoggoGoal, 10 runs of 3M frames at 1.5 ms
    fake(
        "doggo",
        {"exp_name": "td3", "vanilla": True, "random_samples": 0},
        [(0, 0), (1000, 1.5), (2000, 3)],
        env="DoggoGoal-v0",
    )
    out = run("benchmarks/cost.py", str(tmp_path / "grid"), "--suite", "fig4", "--protocol", "authors")
    # the authors' grid runs DoggoGoal-v1 (capsules as their MuJoCo weighed them): priced at its -v0 twin's rate
    assert "| fig4 | DoggoGoal-v1 | TD3 | 10 | 3,000,000 | runs (DoggoGoal-v0) | 12 |" in out  # 1.5 ms x 30M frames
    assert "| fig4 | DoggoGoal-v1 | SPP-TD3 | 10 | 3,000,000 | none | not measured here |" in out
    assert "| all measured | | | | | | 12 |" in out and "19 of 20 env-algorithm pairs (190 runs)" in out

    # probes: SPP-TD3 on DoggoGoal (3 ms) prices its pair; TD3's probe (3 ms) is only set beside the long run's
    probe = {"exp_name": "td3", "vanilla": True, "random_samples": 0}
    fake("doggo_td3", probe, [(0, 0), (1000, 3), (2000, 6)], env="DoggoGoal-v0", root="probes")
    fake(
        "doggo_spp",
        {**probe, "exp_name": "spp_td3", "vanilla": False},
        [(0, 0), (1000, 3), (2000, 6)],
        env="DoggoGoal-v0",
        root="probes",
    )
    probes = str(tmp_path / "probes")
    out = run(
        "benchmarks/cost.py", str(tmp_path / "grid"), "--suite", "fig4", "--protocol", "authors", "--probes", probes
    )
    assert "| DoggoGoal-v0 | TD3 | 3.0 | 1.5 | 2.00 |" in out and "| DoggoGoal-v0 | SPP-TD3 | 3.0 | none |  |" in out
    assert "| fig4 | DoggoGoal-v1 | TD3 | 10 | 3,000,000 | runs (DoggoGoal-v0) | 12 |" in out
    assert "| fig4 | DoggoGoal-v1 | SPP-TD3 | 10 | 3,000,000 | probe (DoggoGoal-v0) | 25 |" in out  # 3 ms x 30M
    assert "| all measured | | | | | | 38 |" in out  # 12.5 + 25
    assert "18 of 20 env-algorithm pairs (180 runs)" in out


def test_cost_windows_gives_each_runs_frame_cost_from_its_first_window_to_its_last(tmp_path):
    import hashlib
    import json

    def fake(name, args, timing, earlier_form=False):  # timing: (steps taken, frame, wall_s, cpu_s, load1) rows
        d = tmp_path / "grid" / name
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"args": {"env": "DoggoGoal-v1", "seed": 2, **args}}))
        (d / "eval.csv").write_text("env_step,return_mean,return_std,success_rate\n1000,0.0,0.0,\n")
        if earlier_form:  # timing.csv before issue 45: env_step was the steps taken, then frame
            rows = "".join(f"{step},{frame},{wall},{cpu},{load}\n" for step, frame, wall, cpu, load in timing)
            (d / "timing.csv").write_text("env_step,frame,wall_s,cpu_s,load1\n" + rows)
        else:  # env_step as eval.csv counts it, then the steps taken
            rows = "".join(f"{frame},{step},{wall},{cpu},{load}\n" for step, frame, wall, cpu, load in timing)
            (d / "timing.csv").write_text("env_step,steps_taken,wall_s,cpu_s,load1\n" + rows)
        digest = hashlib.sha256((d / "eval.csv").read_bytes()).hexdigest()
        (d / "FINISHED").write_text(json.dumps({"sha256": {"eval.csv": digest}}))

    # SPP under the authors' protocol: 500 random steps before frame 0 (3 CPU s), then 1000-frame windows of 4 and 6 s
    spp = {"exp_name": "spp_td3", "random_samples": 500, "frame_budget": "after-pretraining", "schedule": "episodes"}
    fake("spp", spp, [(0, 0, 0, "", 1.0), (500, 0, 4, 3.0, 2.0), (1500, 1000, 9, 4.0, 2.0), (2500, 2000, 15, 6.0, 3.5)])
    # the authors' vanilla run learns from its first batch on: its random phase is a learning window; it was resumed
    # at 1000 (the row after a resume has no CPU seconds), so only its last window is timed
    td3 = {**spp, "exp_name": "td3", "vanilla": True}
    fake("td3", td3, [(0, 0, 0, "", 1.0), (1000, 1000, 2, "", 1.0), (2000, 2000, 4, 2.0, 1.0)], earlier_form=True)
    out = run("benchmarks/cost.py", str(tmp_path / "grid"), "--windows")
    assert "| DoggoGoal-v1 SPP-TD3 2 | 2 | 4.00 | 6.00 | 5.00 (4.00-6.00) | 3.0 | 5.50 | 1.0-3.5 |" in out
    assert "| DoggoGoal-v1 TD3 2 | 1 | 2.00 | 2.00 | 2.00 (2.00-2.00) | none | 2.00 | 1.0-1.0 |" in out
    # an SPP run resumed inside its random phase: the CPU seconds before learning are not known
    fake("spp_resumed", spp, [(0, 0, 0, "", 1.0), (500, 0, 4, "", 2.0), (1500, 1000, 9, 4.0, 2.0)], earlier_form=True)
    assert "| 4.00 (4.00-4.00) | resumed |" in run("benchmarks/cost.py", str(tmp_path / "grid"), "--windows")


def test_claims_tests_each_pair_with_a_welch_interval_and_the_papers_rule(tmp_path):
    import json

    def fake(env, algo, seed, returns, vanilla):
        d = tmp_path / "grid" / f"{env}__{algo}__{seed}"
        d.mkdir(parents=True)
        args = {"env": env, "seed": seed, "exp_name": algo, "vanilla": vanilla, "eval_every": 5000}
        (d / "config.json").write_text(json.dumps({"args": args}))
        rows = "".join(f"{5000 * (i + 1)},{r},0.0,\n" for i, r in enumerate(returns))
        (d / "eval.csv").write_text("env_step,return_mean,return_std,success_rate\n" + rows)

    for seed, offset in zip((1, 2, 3), (0, 1, 2)):
        fake("DoggoGoal-v0", "spp_td3", seed, [5, 10 + offset], vanilla=False)  # 10, 11, 12 at 10000
        fake("DoggoGoal-v0", "td3", seed, [5, offset], vanilla=True)  # 0, 1, 2
        fake("Ant-v4", "spp_td3", seed, [5, 100 + offset], vanilla=False)
        fake("Ant-v4", "td3", seed, [5, 100 + offset], vanilla=True)
        fake("Ant-v4", "spp_ddpg", seed, [5, 10 * offset], vanilla=False)  # 0, 10, 20
        fake("Ant-v4", "ddpg", seed, [5, 5 + offset], vanilla=True)
        fake("AntZeroContacts-v0", "spp_td3", seed, [5, 100 + offset], vanilla=False)  # 100 below TD3
        fake("AntZeroContacts-v0", "td3", seed, [5, 200 + offset], vanilla=True)
        fake("Humanoid-v4", "spp_ddpg", seed, [5, offset], vanilla=False)  # 10 below DDPG
        fake("Humanoid-v4", "ddpg", seed, [5, 10 + offset], vanilla=True)
    out = run("benchmarks/claims.py", str(tmp_path / "grid"), "--at", "10000")
    # difference 10, se sqrt(1/3 + 1/3), 4 degrees of freedom: t 2.776, half-width 2.27
    doggo = "| DoggoGoal-v0 | SPP-TD3 vs TD3 | SPP better | 10,000 | 3, 3 | 11.0 ± 0.8 | 1.0 ± 0.8 |"
    assert f"{doggo} 10.0 [7.7, 12.3] | 0.00026 | holds | not in the family |" in out  # p: t 12.2 on 4 dof
    # the same seeds in both modes: difference 0 [-2.3, 2.3], within 20% of 101
    assert (
        "| Ant-v4 | SPP-TD3 vs TD3 | on par | 10,000 | 3, 3 | 101.0 ± 0.8 | 101.0 ± 0.8 | 0.0 [-2.3, 2.3] | "
        "1 (within ±20%: 1.6e-05) | holds |" in out
    )
    # SPP-DDPG 0, 10, 20 against 5, 6, 7: the interval holds 0
    assert re.search(r"\| Ant-v4 \| SPP-DDPG vs DDPG \| SPP better \| 10,000 \| 3, 3 \| .* \| cannot tell \|", out)
    # an interval that excludes 0 the wrong way: "on par" and "SPP better" do not hold
    par = "| AntZeroContacts-v0 | SPP-TD3 vs TD3 | on par | 10,000 | 3, 3 | 101.0 ± 0.8 | 201.0 ± 0.8 |"
    assert f"{par} -100.0 [-102.3, -97.7] | 2.7e-08 (within ±20%: 1) | does not hold |" in out
    better = "| Humanoid-v4 | SPP-DDPG vs DDPG | SPP better | 10,000 | 3, 3 | 1.0 ± 0.8 | 11.0 ± 0.8 |"
    assert f"{better} -10.0 [-12.3, -7.7] | 0.00026 | does not hold |" in out
