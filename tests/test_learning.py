"""Learning check: on InvertedPendulum-v4, which TD3 reliably solves within 30k env steps, each script in SPP
and in vanilla mode must reach 90% of the maximum return (1000) at some evaluation; d3g.py, run at the D3G code's
own defaults, is a known failure (below). Selected with `-m learning`; the test command runs them alone (`serial`),
about 8 minutes on 2 cores (470 s at issue 42, 13 min before it).

The paper's learning rates (TD3 1e-4, DDPG 5e-4) are too slow for this budget (at 1e-4 neither TD3 mode
passed ~100 by 20k steps here), so the check runs every script at 1e-3 (SAC's Table 6 value) with a random phase of
2000 steps; everything else is each script's table.

The seven trainings run from one fixture, two at a time (one per core), the longest first; a slot that one frees
takes the next, so no core waits while the slower run of a pair finishes (until issue 42 each test ran its pair
and waited for both). A training whose evaluation has reached 90% of the maximum has passed: nothing later in its
budget can change that, so it is stopped there with SIGTERM (it checkpoints and exits 143, as any stopped run).
That a run goes on to its last step without error is shown by test_smoke.py and tests/test_resume.py.
"""

import csv
import os
import signal
import subprocess
import sys
import time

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
# D3G at its code's defaults (lr 3e-4, 10000 random steps): only the env, the budget and the seed are given
D3G_FLAGS = ["--env", "InvertedPendulum-v4", "--total-timesteps", "30000", "--seed", "1", "--quiet"]
# name: (script, flags), the longest first (each pair's wall time beside another training, issue 42's measurement:
# D3G 350 s; SAC's pair 298 s, TD3's 214 s, DDPG's 188 s)
TRAININGS = {
    "d3g": ("d3g.py", D3G_FLAGS),
    "spp_sac.py spp": ("spp_sac.py", FLAGS),
    "spp_sac.py vanilla": ("spp_sac.py", [*FLAGS, "--vanilla"]),
    "spp_td3.py spp": ("spp_td3.py", FLAGS),
    "spp_td3.py vanilla": ("spp_td3.py", [*FLAGS, "--vanilla"]),
    "spp_ddpg.py spp": ("spp_ddpg.py", FLAGS),
    "spp_ddpg.py vanilla": ("spp_ddpg.py", [*FLAGS, "--vanilla"]),
}
SLOTS = 2  # the machine's two cores, one torch thread a run
DEADLINE_S = 3000  # a training's own limit, as before


def returns_of(run_dir):
    if not os.path.exists(os.path.join(run_dir, "eval.csv")):
        return []
    with open(os.path.join(run_dir, "eval.csv")) as f:
        return [float(row["return_mean"]) for row in csv.DictReader(f)]


def passed(returns):
    return any(r >= 0.9 * MAX_RETURN for r in returns)


@pytest.fixture(scope="module")
def trainings(tmp_path_factory):
    """Every training of this file, run on SLOTS cores; by name: (exit code, stderr, eval returns, stopped by us)."""
    root = tmp_path_factory.mktemp("learning")
    pending, running, done = list(TRAININGS), {}, {}
    while pending or running:
        while pending and len(running) < SLOTS:
            name = pending.pop(0)
            script, flags = TRAININGS[name]
            run_dir = root / name.replace(" ", "-")
            err = open(root / f"{name.replace(' ', '-')}.stderr", "w+")
            proc = subprocess.Popen(
                [sys.executable, os.path.join(ROOT, script), *flags, "--run-dir", str(run_dir)],
                stdout=subprocess.DEVNULL,
                stderr=err,
                text=True,
            )
            running[name] = (proc, run_dir, err, time.time(), [False])
        for name, (proc, run_dir, err, started, stopped) in list(running.items()):
            if proc.poll() is None:
                if not stopped[0] and passed(returns_of(run_dir)):
                    proc.send_signal(signal.SIGTERM)  # its verdict is in: stop it at the evaluation that passed
                    stopped[0] = True
                elif time.time() - started > DEADLINE_S:
                    proc.kill()
                continue
            err.seek(0)
            done[name] = (proc.returncode, err.read(), returns_of(run_dir), stopped[0])
            err.close()
            del running[name]
        time.sleep(0.5)
    return done


def assert_ran(result):
    code, err, returns, stopped = result
    if stopped:  # stopped by the fixture once it had passed: the harness's own SIGTERM exit, with its checkpoint
        assert code == 128 + signal.SIGTERM and "stopped by SIGTERM" in err, err[-2000:]
    else:
        assert code == 0, err[-2000:]
    return returns


@pytest.mark.learning
@pytest.mark.serial  # its trainings take both cores: run alone, after the parallel phase
@pytest.mark.parametrize("script", ["spp_td3.py", "spp_ddpg.py", "spp_sac.py"])
def test_spp_and_vanilla_reach_90_percent_of_the_maximum_return_within_30k_steps(trainings, script):
    best = {}
    for mode in ("spp", "vanilla"):
        returns = assert_ran(trainings[f"{script} {mode}"])
        print(script, mode, "eval returns:", returns)
        best[mode] = max(returns)
    assert all(b >= 0.9 * MAX_RETURN for b in best.values()), best


# D3G at the D3G code's defaults (lr 3e-4, 10000 random steps), seed 1, 30k steps, fixed before the run was
# looked at. Measured here: evaluations 15.6, 16.2, 35.9, 43.5, 58.3, 49.3 at 5k-30k steps, best 58.3, far below
# 900 (`python d3g.py --env InvertedPendulum-v4 --total-timesteps 30000 --seed 1`); on 2026-12-24, at 0b91a06 and
# at 6c44cbc alike (byte-identical eval.csv), 15.6, 16.2, 38.4, 43.4, 83.0, 52.7, best 83.0. Not tuned until it
# passes: a known failure, reported as XFAIL, and XPASS where a machine's numbers come out otherwise.
D3G_MEASURED = "D3G seed 1 at its defaults reached 58.3-83.0 at best (evaluations 15.6 ... 52.7), not 900"


@pytest.mark.learning
@pytest.mark.serial
@pytest.mark.xfail(reason=D3G_MEASURED, strict=False)
def test_d3g_reaches_90_percent_of_the_maximum_return_within_30k_steps(trainings):
    returns = assert_ran(trainings["d3g"])
    print("d3g eval returns:", returns)
    assert max(returns) >= 0.9 * MAX_RETURN, returns
