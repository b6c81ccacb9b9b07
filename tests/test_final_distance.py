"""analysis/final_distance.py rebuilds a run's agent from config.json and model.pt: a run whose only evaluation is
its last one, re-evaluated on as many episodes, gives that evaluation's returns and success rate again."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TOOL = os.path.join(ROOT, "analysis", "final_distance.py")
FLAGS = ["--env", "AntPush-v0", "--seed", "3", "--total-timesteps", "600", "--random-samples", "300"]
FLAGS += ["--eval-every", "600", "--eval-episodes", "2", "--batch-size", "32", "--cm-batch-size", "32"]
FLAGS += ["--gradient-steps", "2", "--quiet", "--torch-threads", "1"]


def test_rebuilt_agent_repeats_the_runs_only_evaluation(tmp_path):
    run = str(tmp_path / "AntPush-v0__spp_td3__3")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, "spp_td3.py", *FLAGS, "--run-dir", run], cwd=ROOT, env=env, check=True, timeout=300)
    with open(os.path.join(run, "eval.csv")) as f:
        rows = list(csv.DictReader(f))
    assert [row["env_step"] for row in rows] == ["600"]
    out = subprocess.run(
        [sys.executable, TOOL, run, "--episodes", "2"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    cells = [cell.strip() for cell in out.stdout.strip().splitlines()[-1].strip("|").split("|")]
    assert cells[0] == "AntPush-v0__spp_td3__3" and cells[1] == "2"
    assert abs(float(cells[4]) - float(rows[0]["return_mean"])) < 0.05  # printed to one decimal
    assert float(cells[3]) == float(rows[0]["success_rate"])
    distance = float(cells[2].split("±")[0])
    assert 0.0 < distance < 40.0


def test_a_run_without_model_is_one_line(tmp_path):
    run = tmp_path / "AntPush-v0__hiro__1"
    run.mkdir()
    (run / "config.json").write_text("{}")
    out = subprocess.run([sys.executable, TOOL, str(run)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "no model.pt" in out.stderr
