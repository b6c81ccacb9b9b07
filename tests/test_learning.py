"""Learning check: on InvertedPendulum-v4, which TD3 reliably solves within 30k env steps, each script in SPP
and in vanilla mode must reach 90% of the maximum return (1000) at some evaluation; d3g.py, run at the D3G code's
own defaults, is a known failure (below). Selected with
`-m learning`; about 15 minutes on 2 cores for the three scripts.

The paper's learning rates (TD3 1e-4, DDPG 5e-4) are too slow for this budget (at 1e-4 neither TD3 mode
passed ~100 by 20k steps here), so the check runs every script at 1e-3 (SAC's Table 6 value) with a random phase of
2000 steps; everything else is each script's table.
"""

import csv
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAX_RETURN = 1000.0
FLAGS = [
    "--env",
    "InvertedPendulum-v4",
    "--total-timesteps",
    "30000",
    "--random-samples",
    "2000",
    "--learning-rate",
    "1e-3",
    "--seed",
    "1",
    "--quiet",
]


@pytest.mark.learning
@pytest.mark.parametrize("script", ["spp_td3.py", "spp_ddpg.py", "spp_sac.py"])
def test_spp_and_vanilla_reach_90_percent_of_the_maximum_return_within_30k_steps(tmp_path, script):
    modes = {"spp": [], "vanilla": ["--vanilla"]}
    procs = {
        name: subprocess.Popen(
            [sys.executable, os.path.join(ROOT, script), *FLAGS, *extra, "--run-dir", str(tmp_path / name)],
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, extra in modes.items()
    }  # the two runs share the machine's two cores
    best = {}
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=3000)
        assert proc.returncode == 0, err
        with open(tmp_path / name / "eval.csv") as f:
            returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
        print(script, name, "eval returns:", returns)
        best[name] = max(returns)
    assert all(b >= 0.9 * MAX_RETURN for b in best.values()), best


# D3G at the D3G code's defaults (lr 3e-4, 10000 random steps), seed 1, 30k steps, fixed before the run was
# looked at. Measured here: evaluations 15.6, 16.2, 35.9, 43.5, 58.3, 49.3 at 5k-30k steps, best 58.3, far below
# 900 (`python d3g.py --env InvertedPendulum-v4 --total-timesteps 30000 --seed 1`). Not tuned until it passes:
# a known failure, reported as XFAIL, and XPASS where a machine's numbers come out otherwise.
D3G_MEASURED = "D3G seed 1 at its defaults reached 58.3 at best (evaluations 15.6 ... 49.3), not 900"


@pytest.mark.learning
@pytest.mark.xfail(reason=D3G_MEASURED, strict=False)
def test_d3g_reaches_90_percent_of_the_maximum_return_within_30k_steps(tmp_path):
    flags = ["--env", "InvertedPendulum-v4", "--total-timesteps", "30000", "--seed", "1", "--quiet"]
    proc = subprocess.run(
        [sys.executable, os.path.join(ROOT, "d3g.py"), *flags, "--run-dir", str(tmp_path / "d3g")],
        capture_output=True,
        text=True,
        timeout=3000,
    )
    assert proc.returncode == 0, proc.stderr
    with open(tmp_path / "d3g" / "eval.csv") as f:
        returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
    print("d3g eval returns:", returns)
    assert max(returns) >= 0.9 * MAX_RETURN, returns
