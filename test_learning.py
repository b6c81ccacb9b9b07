"""Learning check: on InvertedPendulum-v4, which TD3 reliably solves within 30k env steps, both SPP-TD3 and
vanilla TD3 must reach 90% of the maximum return (1000). Selected with `-m learning`; a few minutes on 2 cores.

The paper's learning rate 1e-4 is too slow for this budget (SPEC.md: neither passes ~100 by 20k steps), so the
check raises it to 1e-3 and shortens the random phase to 2000 steps; everything else is Table 3.
"""

import csv
import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
MAX_RETURN = 1000.0
FLAGS = ["--env", "InvertedPendulum-v4", "--total-timesteps", "30000", "--random-samples", "2000",
         "--learning-rate", "1e-3", "--seed", "1", "--quiet"]


@pytest.mark.learning
def test_spp_td3_and_td3_reach_90_percent_of_the_maximum_return_within_30k_steps(tmp_path):
    modes = {"spp_td3": [], "td3": ["--vanilla"]}
    procs = {name: subprocess.Popen([sys.executable, os.path.join(HERE, "spp_td3.py"), *FLAGS, *extra,
                                     "--run-dir", str(tmp_path / name)], stderr=subprocess.PIPE, text=True)
             for name, extra in modes.items()}  # the two runs share the machine's two cores
    best = {}
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=1800)
        assert proc.returncode == 0, err
        with open(tmp_path / name / "eval.csv") as f:
            returns = [float(row["return_mean"]) for row in csv.DictReader(f)]
        print(name, "eval returns:", returns)
        best[name] = max(returns)
    assert all(b >= 0.9 * MAX_RETURN for b in best.values()), best
