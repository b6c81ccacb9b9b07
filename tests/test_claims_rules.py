"""benchmarks/claims.py's rules for the claim map's rows (issue 31): which claim each pair is judged by, and the
baselines of their own (D3G, HIRO) each judged against SPP-TD3, not mixed up with TD3."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fake(root, env, algo, seed, value, vanilla=False):
    d = root / f"{env}__{algo}__{seed}"
    d.mkdir(parents=True)
    args = {"env": env, "seed": seed, "exp_name": algo, "vanilla": vanilla, "eval_every": 5000}
    (d / "config.json").write_text(json.dumps({"args": args}))
    (d / "eval.csv").write_text(f"env_step,return_mean,return_std,success_rate\n5000,5.0,0.0,\n10000,{value},0.0,\n")


def test_each_pair_gets_the_papers_claim_and_rivals_are_their_own_rows(tmp_path):
    for seed, offset in zip((1, 2, 3), (0, 1, 2)):
        fake(tmp_path, "HumanoidZeroContacts-v1", "spp_td3", seed, 100 + offset)
        fake(tmp_path, "HumanoidZeroContacts-v1", "td3", seed, 90 + offset, vanilla=True)
        fake(tmp_path, "HumanoidZeroContacts-v1", "d3g", seed, 10 + offset)
        fake(tmp_path, "AntZeroContacts-v1", "spp_sac", seed, 100 + offset)
        fake(tmp_path, "AntZeroContacts-v1", "sac", seed, 100 - offset, vanilla=True)
        fake(tmp_path, "AntPush-v1", "spp_td3", seed, -300 + offset)
        fake(tmp_path, "AntPush-v1", "hiro", seed, -100 + offset)
    done = subprocess.run(
        [sys.executable, "benchmarks/claims.py", str(tmp_path), "--at", "10000"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    rows = {tuple(line.split(" | ")[:3]): line for line in done.stdout.splitlines() if line.startswith("| ")}
    # Fig. 3e: SPP-TD3 better than TD3 on Humanoid, and than D3G, each its own row
    assert "| holds |" in rows["| HumanoidZeroContacts-v1", "SPP-TD3 vs TD3", "SPP better"]
    assert "| 90.0 [87.7, 92.3] | holds |" in rows["| HumanoidZeroContacts-v1", "SPP-TD3 vs D3G", "SPP better"]
    # Fig. 3c: SAC on par on Ant (2 against a margin of 20)
    assert "| holds |" in rows["| AntZeroContacts-v1", "SPP-SAC vs SAC", "on par"]
    # Fig. 5a: HIRO ahead here, so "SPP better" does not hold (an "on par" rule would have said otherwise)
    assert "| does not hold |" in rows["| AntPush-v1", "SPP-TD3 vs HIRO", "SPP better"]
