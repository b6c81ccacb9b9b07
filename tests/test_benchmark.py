"""benchmark.py and plot.py: the grid, the relaunch logic, both launchers, resuming, the figures and the table.

The runs are tiny (InvertedPendulum-v5, 400 to 4000 env steps, a few seconds each) and go one at a time
(--jobs 1), so the file takes about two minutes on 2 cores.
"""

import csv
import fcntl
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import benchmark
import plot

ROOT = Path(__file__).resolve().parent.parent
# test_smoke.py's TINY, less what benchmark.py sets itself (--total-timesteps, --quiet)
TINY = [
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
]
GRID = [
    "--suite",
    "custom",
    "--envs",
    "InvertedPendulum-v5",
    "--scripts",
    "spp_td3",
    "--total-timesteps",
    "400",
    "--jobs",
    "1",
]
NAMES = [f"InvertedPendulum-v5__{algo}__{seed}" for seed in (1, 2) for algo in ("spp_td3", "td3")]


def bench(*flags, timeout=300):
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmark.py"), *flags], capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )


def eval_rows(run_dir):
    """eval.csv's numbers by column name (a wall-clock column, if any, differs between runs and is left out)."""
    with open(Path(run_dir) / "eval.csv", newline="") as f:
        return [(r["env_step"], r["return_mean"], r["return_std"], r["success_rate"]) for r in csv.DictReader(f)]


def same_model(a, b):
    def equal(x, y):
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(equal(x[k], y[k]) for k in x)
        return torch.equal(x, y) if torch.is_tensor(x) else x == y

    return equal(*(torch.load(Path(d) / "model.pt", weights_only=True) for d in (a, b)))


def log_actions(log_path):
    """What each launch of a run did, from the header line it wrote to the run's log: start, resume, ..."""
    return [line.split()[3].rstrip(":") for line in Path(log_path).read_text().splitlines() if line.startswith("# ")]


@pytest.fixture(scope="module")
def pool_grid(tmp_path_factory):
    """2 seeds x SPP-TD3 and TD3 through the local pool; the runs later tests read."""
    out = tmp_path_factory.mktemp("pool")
    result = bench(*GRID, "--seeds", "1", "2", "--out", str(out), "--", *TINY)
    return out, result


# ----------------------------------------------------------------------------- the grid, without running
def test_dry_run_prints_every_command_of_a_suite_and_runs_nothing(tmp_path):
    out = tmp_path / "fig3"
    result = bench("--suite", "fig3", "--seeds", "1-2", "--out", str(out), "--dry-run", "--", "--eval-episodes", "3")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 2 * (3 * 2 + 1) * 2  # envs x (scripts x modes, and D3G) x seeds
    dirs = {line.split("--run-dir ")[1].split()[0] for line in lines}
    assert dirs == {
        str(out / f"{env}__{algo}__{seed}")
        for env in ("Ant-v4", "Humanoid-v4")
        for seed in (1, 2)
        for algo in ("spp_ddpg", "ddpg", "spp_td3", "td3", "spp_sac", "sac", "d3g")
    }
    for line in lines:
        algo = line.split("--run-dir ")[1].split("__")[1]
        script = "d3g" if algo == "d3g" else f"spp_{algo.removeprefix('spp_')}"
        assert line.startswith(f"OMP_NUM_THREADS=1 {sys.executable} {ROOT}/{script}.py --env ")
        assert ("--vanilla" in line) == (not algo.startswith("spp_") and algo != "d3g")
        assert "--quiet --torch-threads 1 --eval-episodes 3" in line and line.endswith("--eval-episodes 3")
    assert not out.exists()


def test_help_lists_every_suite_with_the_size_its_dry_run_has(tmp_path):
    shown = bench("--help").stdout
    for suite in [*benchmark.SUITES, *benchmark.VARIANT_SUITES]:
        line = next(line for line in shown.splitlines() if line.strip().startswith(f"{suite}: "))
        planned = bench("--suite", suite, "--out", str(tmp_path / suite), "--dry-run").stdout.splitlines()
        assert line.endswith(f": {len(planned)} runs"), (line, len(planned))


@pytest.mark.parametrize("flag", ["--dry-run", "--resume"])
def test_a_grid_flag_after_double_dash_is_refused_before_anything_runs(tmp_path, flag):
    out = tmp_path / "grid"
    result = bench("--suite", "fig4", "--envs", "DoggoGoal-v0", "--seeds", "1", "--out", str(out), "--", flag)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and f"{flag} after `--`" in result.stderr
    assert not out.exists()


def test_track_goes_to_every_run_started_and_resumed(tmp_path, capsys):
    argv = ["--suite", "custom", "--envs", "Ant-v4", "--scripts", "spp_td3", "--seeds", "1", "--out", str(tmp_path)]
    assert benchmark.main([*argv, "--dry-run", "--track", "--wandb-entity", "me", "--", "--eval-episodes", "3"]) == 0
    commands = capsys.readouterr().out.splitlines()
    track = "--track --wandb-project-name spp-rl --wandb-entity me --eval-episodes 3"
    assert len(commands) == 2 and all(c.endswith(track) for c in commands)
    os.makedirs(tmp_path / "Ant-v4__spp_td3__1" / "checkpoint")
    assert benchmark.main([*argv, "--dry-run", "--track"]) == 0
    resumed = capsys.readouterr().out.splitlines()[0]
    assert resumed.endswith(
        "--resume " + str(tmp_path / "Ant-v4__spp_td3__1") + " --quiet --track --wandb-project-name spp-rl"
    )


def test_relaunch_plan_follows_what_the_run_directory_holds(tmp_path):
    run = benchmark.Run("spp_td3.py", "Ant-v4", False, 7, str(tmp_path), 5000, ("--eval-episodes", "3"))
    fresh = [
        sys.executable,
        str(ROOT / "spp_td3.py"),
        "--env",
        "Ant-v4",
        "--seed",
        "7",
        "--total-timesteps",
        "5000",
        "--run-dir",
        run.run_dir,
        "--quiet",
        "--torch-threads",
        "1",
    ]
    assert benchmark.plan(run) == ("start", fresh + ["--eval-episodes", "3"])
    os.makedirs(run.run_dir)
    assert benchmark.plan(run) == ("start", fresh + ["--eval-episodes", "3"])  # an empty directory holds no run
    Path(run.run_dir, "config.json").write_text("{}")
    assert benchmark.plan(run) == ("overwrite", fresh + ["--overwrite", "--eval-episodes", "3"])
    os.makedirs(Path(run.run_dir, "checkpoint"))
    resume = [sys.executable, str(ROOT / "spp_td3.py"), "--resume", run.run_dir, "--quiet"]
    assert benchmark.plan(run) == ("resume", resume)
    Path(run.run_dir, "model.pt").write_text("")
    assert benchmark.plan(run) == ("skip", None)

    vanilla = benchmark.Run("spp_sac.py", "Ant-v4", True, 7, str(tmp_path))
    assert vanilla.name == "Ant-v4__sac__7" and "--vanilla" in benchmark.plan(vanilla)[1]
    result = bench(
        "--suite",
        "custom",
        "--envs",
        "Ant-v4",
        "--scripts",
        "spp_td3",
        "spp_sac",
        "--seeds",
        "7",
        "--total-timesteps",
        "5000",
        "--out",
        str(tmp_path),
        "--dry-run",
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "# Ant-v4__spp_td3__7: finished, skipped"
    assert lines[1].endswith(f"--vanilla --run-dir {tmp_path}/Ant-v4__td3__7 --quiet --torch-threads 1")


# ----------------------------------------------------------------------------- the local pool
def test_local_pool_runs_the_grid_one_process_a_job_with_a_log_each(pool_grid):
    out, result = pool_grid
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in out.iterdir() if (p / "config.json").exists()) == sorted(NAMES)
    for name in NAMES:
        config = json.loads((out / name / "config.json").read_text())["args"]
        assert (config["seed"], config["vanilla"], config["total_timesteps"]) == (int(name[-1]), "__td3" in name, 400)
        assert config["torch_threads"] == 1 and config["eval_episodes"] == 2  # ours, then the extra flags
        assert [row[0] for row in eval_rows(out / name)] == ["200", "400"] and (out / name / "model.pt").exists()
        log = (out / "logs" / f"{name}.log").read_text()
        assert log.startswith("# ") and f"start: {sys.executable} {ROOT / 'spp_td3.py'}" in log.splitlines()[0]
    assert json.loads((out / "benchmark.json").read_text())["suite"] == "custom"
    assert "done 4/4 | running 0 | failed 0 | queued 0" in result.stdout.splitlines()[-2]
    running = [
        int(line.split("| running ")[1].split()[0]) for line in result.stdout.splitlines() if "| running " in line
    ]
    assert max(running) == 1  # --jobs 1
    assert result.stdout.splitlines()[-1].startswith("4 runs: 4 ran to the end, 0 had finished before, 0 failed")


def test_a_finished_run_is_never_run_twice(pool_grid):
    out, first = pool_grid
    assert first.returncode == 0, first.stderr
    before = {p: p.stat().st_mtime_ns for name in NAMES for p in (out / name).iterdir() if p.is_file()}
    logs = {name: (out / "logs" / f"{name}.log").read_text() for name in NAMES}
    result = bench(*GRID, "--seeds", "1", "2", "--out", str(out), "--", *TINY)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("skipped ") == 4 and "started" not in result.stdout
    assert result.stdout.splitlines()[-1].startswith("4 runs: 0 ran to the end, 4 had finished before, 0 failed")
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert {name: (out / "logs" / f"{name}.log").read_text() for name in NAMES} == logs


def test_a_finished_run_committed_without_model_pt_stays_finished(pool_grid, tmp_path):
    """results/ keeps config.json, eval.csv and FINISHED in git: a clone of them is a finished grid."""
    out, first = pool_grid
    assert first.returncode == 0, first.stderr
    clone = tmp_path / "clone"
    for name in NAMES:
        marker = json.loads((out / name / "FINISHED").read_text())
        assert marker["total_timesteps"] == 400
        for file in ("model.pt", "eval.csv"):
            assert marker["sha256"][file] == hashlib.sha256((out / name / file).read_bytes()).hexdigest()
        (clone / name).mkdir(parents=True)
        for file in ("config.json", "eval.csv", "FINISHED"):
            shutil.copy(out / name / file, clone / name / file)
    result = bench(*GRID, "--seeds", "1", "2", "--out", str(clone), "--", *TINY)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("skipped ") == 4 and "started" not in result.stdout
    assert sorted(p.name for p in (clone / NAMES[0]).iterdir()) == ["FINISHED", "config.json", "eval.csv"]
    assert all(run.finished for run in plot.read_root(str(clone)))


# ----------------------------------------------------------------------------- submitit (its local executor)
def test_submitit_local_executor_runs_the_same_launch(pool_grid, tmp_path):
    pool_out, _ = pool_grid
    result = bench(
        *GRID,
        "--seeds",
        "1",
        "2",
        "--modes",
        "spp",
        "--out",
        str(tmp_path),
        "--launcher",
        "slurm",
        "--cluster",
        "local",
        "--",
        *TINY,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1].startswith("2 runs: 2 ran to the end")
    for seed in (1, 2):
        name = f"InvertedPendulum-v5__spp_td3__{seed}"
        assert eval_rows(tmp_path / name) == eval_rows(pool_out / name)  # the same command, so the same numbers
        assert same_model(tmp_path / name, pool_out / name)
    assert len(list((tmp_path / "submitit").glob("*_submitted.pkl"))) == 2  # went through submitit's pickles


def test_slurm_submits_one_job_array_with_the_cluster_flags_and_returns(tmp_path):
    """No cluster here: stand-ins for sbatch (it keeps the script it is given) and srun (submitit looks for it)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "sbatch").write_text(f'#!/bin/sh\ncp "$1" {tmp_path}/job.sh\necho "Submitted batch job 4242"\n')
    (bin_dir / "srun").write_text("#!/bin/sh\nexit 1\n")
    for tool in ("sbatch", "srun"):
        (bin_dir / tool).chmod(0o755)
    out = tmp_path / "out"
    flags = [*GRID, "--seeds", "1", "2", "--out", str(out), "--launcher", "slurm", "--slurm-partition", "cpu"]
    flags += ["--slurm-time", "600", "--slurm-setup", "source .venv/bin/activate"]
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}")
    dry = subprocess.run([sys.executable, str(ROOT / "benchmark.py"), *flags, "--dry-run", "--", *TINY],
                         capture_output=True, text=True, cwd=ROOT, timeout=60, env=env)  # fmt: skip
    assert dry.stdout.splitlines()[0] == (  # the sbatch side, which the job script below holds
        "# slurm: one job array, a task a run that starts; partition cpu, 600 min, 1 CPU and 8 GB a task; SIGUSR1 "
        "180 s before the limit, then a requeue (at most 20); each task first runs: "
        "export SUBMITIT_PREEMPT_SIGNAL=USR1; source .venv/bin/activate"
    )
    assert len(dry.stdout.splitlines()) == 5 and not (tmp_path / "job.sh").exists()
    result = subprocess.run([sys.executable, str(ROOT / "benchmark.py"), *flags, "--", *TINY],
                            capture_output=True, text=True, cwd=ROOT, timeout=60, env=env)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert [f"4242_{i}" in result.stdout for i in range(4)] == [True] * 4 and "submitted 4 jobs" in result.stdout
    script = (tmp_path / "job.sh").read_text().splitlines()
    for line in [
        "#SBATCH --array=0-3%1",
        "#SBATCH --partition=cpu",
        "#SBATCH --time=600",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --signal=USR1@180",
        "#SBATCH --mem=8GB",
        "export SUBMITIT_PREEMPT_SIGNAL=USR1",
        "source .venv/bin/activate",
    ]:
        assert line in script
    assert len(list((out / "submitit").glob("4242_*_submitted.pkl"))) == 4
    assert not any((out / name).exists() for name in NAMES)  # nothing ran here


def test_the_squeue_watcher_reads_squeue_and_takes_a_job_it_no_longer_lists_for_ended():
    """Where sacct refuses (no accounting), submitit follows the jobs with squeue's states (tests/test_slurm.py on a
    real cluster); here its parsing alone, on squeue's --array output in the format benchmark.py asks for."""
    import submitit

    watcher = benchmark.squeue_watcher(submitit)
    jobs = ("7_0", "7_1", "7_2", "7_3", "7_4", "9")
    for job_id in jobs:
        watcher.register_job(job_id)
    command = watcher._make_command()
    assert command[0] == "squeue" and "%i|%T|%N" in command and "--array" in command and "--all" in command
    out = "7_0|RUNNING|vm\n7_1|PENDING|\n7_3|CONFIGURING|vm\n7_4|CANCELLED|vm\n9|COMPLETING|vm\n8|RUNNING|vm\n"
    info = watcher.read_info(out)
    assert [info[job]["State"] for job in jobs] == [
        "RUNNING",
        "PENDING",
        "ENDED",
        "CONFIGURING",
        "CANCELLED",
        "COMPLETING",
    ]
    watcher._info_dict.update(info)
    # 7_2 is gone from squeue: it has ended; a job still CONFIGURING has not (submitit's own test would say it had)
    assert [watcher.is_done(job, mode="cache") for job in jobs] == [False, False, True, False, True, False]


# ----------------------------------------------------------------------------- stopping and resuming
RESUME_FLAGS = [*TINY[:2], "--eval-every", "500", *TINY[4:]]  # 8 evaluations in 4000 steps
RESUME_GRID = [
    "--suite",
    "custom",
    "--envs",
    "InvertedPendulum-v5",
    "--scripts",
    "spp_td3",
    "--modes",
    "spp",
    "--seeds",
    "1",
    "--total-timesteps",
    "4000",
    "--jobs",
    "1",
]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The run the stopped ones must reproduce: the same flags, never stopped."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "spp_td3.py"),
            "--env",
            "InvertedPendulum-v5",
            "--seed",
            "1",
            "--total-timesteps",
            "4000",
            "--run-dir",
            str(run_dir),
            "--quiet",
            *RESUME_FLAGS,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    return run_dir


def wait_for_first_evaluation(run_dir, proc):
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if (run_dir / "eval.csv").exists() and len((run_dir / "eval.csv").read_text().splitlines()) >= 2:
            return
        time.sleep(0.05)
    raise AssertionError(f"no evaluation in {run_dir} (benchmark exit {proc.poll()})")


def submitit_job_pid(out):
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"submitit.core._submit" in cmdline and str(out / "submitit").encode() in cmdline:
            return int(pid)
    raise AssertionError("no submitit job process found")


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_a_grid_stopped_with_sigterm_resumes_bit_for_bit_on_relaunch(tmp_path, uninterrupted):
    run_dir = tmp_path / "InvertedPendulum-v5__spp_td3__1"
    cmd = [sys.executable, str(ROOT / "benchmark.py"), *RESUME_GRID, "--out", str(tmp_path), "--", *RESUME_FLAGS]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    wait_for_first_evaluation(run_dir, proc)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "stopped  InvertedPendulum-v5__spp_td3__1" in stdout and "1 stopped" in stdout
    assert (run_dir / "checkpoint").is_dir() and not (run_dir / "model.pt").exists()
    assert len(eval_rows(run_dir)) < 8  # stopped before the end

    result = bench(*RESUME_GRID, "--out", str(tmp_path), "--", *RESUME_FLAGS)
    assert result.returncode == 0, result.stderr
    assert "finished InvertedPendulum-v5__spp_td3__1 (resume" in result.stdout
    assert log_actions(tmp_path / "logs" / f"{run_dir.name}.log") == ["start", "resume"]
    assert eval_rows(run_dir) == eval_rows(uninterrupted) and same_model(run_dir, uninterrupted)


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_a_preempted_submitit_job_requeues_itself_and_resumes_bit_for_bit(tmp_path, uninterrupted):
    run_dir = tmp_path / "InvertedPendulum-v5__spp_td3__1"
    cmd = [
        sys.executable,
        str(ROOT / "benchmark.py"),
        *RESUME_GRID,
        "--out",
        str(tmp_path),
        "--launcher",
        "slurm",
        "--cluster",
        "local",
        "--",
        *RESUME_FLAGS,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    wait_for_first_evaluation(run_dir, proc)
    os.kill(submitit_job_pid(tmp_path), signal.SIGUSR1)  # what SLURM sends before a time limit or preemption
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "stopped by SIGUSR1" in (tmp_path / "logs" / f"{run_dir.name}.log").read_text()
    assert log_actions(tmp_path / "logs" / f"{run_dir.name}.log") == ["start", "resume"]
    assert eval_rows(run_dir) == eval_rows(uninterrupted) and same_model(run_dir, uninterrupted)


def holds_lock(d) -> bool:
    """Whether some process holds the run directory's lock (a training of it is alive)."""
    fd = os.open(d, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


@pytest.fixture(scope="module")
def uninterrupted_vanilla(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "spp_td3.py"),
            "--env",
            "InvertedPendulum-v5",
            "--seed",
            "1",
            "--total-timesteps",
            "4000",
            "--run-dir",
            str(run_dir),
            "--quiet",
            "--vanilla",
            *RESUME_FLAGS,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    return run_dir


@pytest.mark.parametrize("launcher", [[], ["--launcher", "slurm", "--cluster", "local"]], ids=["local", "submitit"])
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_trainings_end_with_a_checkpoint_when_benchmark_is_sigkilled(
    tmp_path, uninterrupted, uninterrupted_vanilla, launcher
):
    grid = [
        *RESUME_GRID[: RESUME_GRID.index("--modes")],
        *RESUME_GRID[RESUME_GRID.index("--seeds") : -2],
        "--jobs",
        "2",
        "--out",
        str(tmp_path),
        *launcher,
        "--",
        *RESUME_FLAGS,
    ]
    runs = [tmp_path / "InvertedPendulum-v5__spp_td3__1", tmp_path / "InvertedPendulum-v5__td3__1"]
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "benchmark.py"), *grid],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,
    )
    for run_dir in runs:
        wait_for_first_evaluation(run_dir, proc)
    proc.kill()
    proc.wait()
    # the run directory's lock and the launch's lock next to it, which the training inherited, both free
    locks = [*runs, *(tmp_path / "logs" / f"{d.name}.lock" for d in runs)]
    deadline = time.time() + 30
    while any(holds_lock(d) for d in locks) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(holds_lock(d) for d in locks), "a training outlived benchmark.py by 30 s"
    for run_dir in runs:
        assert (run_dir / "checkpoint" / "state.pt").exists() and not (run_dir / "model.pt").exists()
        assert "stopped by SIGTERM" in (tmp_path / "logs" / f"{run_dir.name}.log").read_text()

    result = bench(*grid)
    assert result.returncode == 0, result.stderr
    for run_dir, reference in zip(runs, [uninterrupted, uninterrupted_vanilla]):
        assert log_actions(tmp_path / "logs" / f"{run_dir.name}.log") == ["start", "resume"]
        assert eval_rows(run_dir) == eval_rows(reference) and same_model(run_dir, reference)


# ----------------------------------------------------------------------------- failures and bad input
@pytest.mark.parametrize("launcher", [[], ["--launcher", "slurm", "--cluster", "local"]], ids=["local", "submitit"])
def test_failed_runs_are_reported_at_the_end_with_a_nonzero_exit(tmp_path, launcher):
    result = bench(
        *GRID, "--seeds", "1", "--modes", "spp", "--out", str(tmp_path), *launcher, "--", "--learning-rate", "0"
    )
    assert result.returncode == 1
    failures = [line for line in result.stderr.splitlines() if line.startswith("failed: ")]
    assert len(failures) == 1 and "InvertedPendulum-v5__spp_td3__1 (start) exited with 2" in failures[0]
    assert "error: --learning-rate must be > 0" in failures[0]
    log = (tmp_path / "logs" / "InvertedPendulum-v5__spp_td3__1.log").read_text()
    assert "error: --learning-rate must be > 0" in log
    assert "Traceback" not in result.stderr


def test_a_run_another_launch_holds_is_left_alone_and_waited_for(tmp_path):
    (tmp_path / "logs").mkdir()
    cmd = [sys.executable, str(ROOT / "benchmark.py"), *GRID, "--seeds", "1", "--modes", "spp", "--out", str(tmp_path)]
    with open(tmp_path / "logs" / "InvertedPendulum-v5__spp_td3__1.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        launch = subprocess.Popen([*cmd, "--", *TINY], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        seen = ""
        while "waiting for the 1 runs another launch is running" not in seen:
            line = launch.stdout.readline()
            assert line, seen  # the launch ended without waiting
            seen += line
    # the other launch let go without finishing the run: this one says so and exits 1
    rest, _ = launch.communicate(timeout=60)
    assert launch.returncode == 1
    assert "busy     InvertedPendulum-v5__spp_td3__1" in seen and "1 run by another launch" in rest
    assert not (tmp_path / "InvertedPendulum-v5__spp_td3__1").exists()


def test_two_launches_of_one_grid_share_it_and_both_exit_0(tmp_path):
    cmd = [
        sys.executable,
        str(ROOT / "benchmark.py"),
        *GRID,
        "--seeds",
        "1-2",
        "--modes",
        "spp",
        "--out",
        str(tmp_path),
    ]
    launches = [subprocess.Popen([*cmd, "--", *TINY], cwd=ROOT, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    outputs = [launch.communicate(timeout=300)[0] for launch in launches]
    assert [launch.returncode for launch in launches] == [0, 0], outputs
    for seed in (1, 2):  # each run ran once, by one of the two, and is finished for both
        log = (tmp_path / "logs" / f"InvertedPendulum-v5__spp_td3__{seed}.log").read_text()
        assert log.count(": ") and sum(line.startswith("# ") for line in log.splitlines()) == 1, log
        assert (tmp_path / f"InvertedPendulum-v5__spp_td3__{seed}" / "FINISHED").exists()
    assert all("2 runs: " in output for output in outputs)


BAD_INPUTS = [
    (["--suite", "fig9"], "unknown suite 'fig9' (did you mean fig7?)"),
    (["--seeds", "abc"], "--seeds: 'abc' is not a seed"),
    (["--seeds", "5-2"], "--seeds: the range '5-2' is empty"),
    (["--seeds", "1", "1-3"], "--seeds names seed 1 twice"),
    (["--scripts", "spp_ppo"], "unknown script 'spp_ppo'"),
    (["--suite", "custom", "--scripts", "spp_td3"], "--suite custom needs --envs and --scripts"),
    (["--envs", "Antt-v4"], "unknown env id 'Antt-v4'; close ids: Ant-v4"),
    (["--total-timesteps", "0"], "--total-timesteps must be positive"),
    (["--jobs", "0"], "--jobs must be positive"),
    (["--launcher", "pbs"], "invalid choice 'pbs' for argument '--launcher'"),
    (["--total-timesteps", "many"], "Error parsing --total-timesteps"),
    (["--frob"], "Unrecognized options: --frob"),
]


@pytest.mark.parametrize("flags, message", BAD_INPUTS, ids=[" ".join(f) for f, _ in BAD_INPUTS])
def test_bad_input_gets_one_line_and_a_nonzero_exit(tmp_path, flags, message):
    result = bench(*flags, "--out", str(tmp_path / "out"))
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- plot.py
def test_plot_draws_the_figure_and_the_table_of_a_grid(pool_grid, tmp_path):
    out, _ = pool_grid
    result = subprocess.run(
        [sys.executable, str(ROOT / "plot.py"), str(out), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    name = out.name  # a custom suite is named after its root
    png = (tmp_path / f"{name}.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000
    assert (tmp_path / f"{name}.pdf").read_bytes().startswith(b"%PDF")
    table = (tmp_path / f"{name}.md").read_text()
    for label, algo in (("SPP-TD3", "spp_td3"), ("TD3", "td3")):
        final = np.array([float(eval_rows(out / f"InvertedPendulum-v5__{algo}__{seed}")[-1][1]) for seed in (1, 2)])
        assert (
            f"| InvertedPendulum-v5 | {label} | 2 | 400 | {final.mean():.1f} ± {final.std():.1f} | "
            f"{final.mean():.1f} [{final.min():.1f}, {final.max():.1f}] |"
        ) in table
    assert table in result.stdout


def fake_run(root, env, exp_name, seed, returns, success=None, finished=True):
    """A run directory as the scripts leave it, with the numbers given, every 5000 env steps."""
    run_dir = Path(root) / f"{env}__{exp_name}__{seed}"
    run_dir.mkdir(parents=True)
    args = {
        "env": env,
        "exp_name": exp_name,
        "vanilla": not exp_name.startswith("spp_"),
        "seed": seed,
        "eval_episodes": 10,
    }
    (run_dir / "config.json").write_text(json.dumps({"args": args, "versions": {"git_commit": "0123456789abcdef"}}))
    rows = ["env_step,return_mean,return_std,success_rate,some_new_column"]
    rows += [f"{5000 * (i + 1)},{r},0.0,{'' if success is None else success[i]},x" for i, r in enumerate(returns)]
    (run_dir / "eval.csv").write_text("\n".join(rows) + "\n")
    if finished:
        (run_dir / "model.pt").write_bytes(b"")
        benchmark.mark_finished(str(run_dir))  # as benchmark.py leaves a finished run: its files' digests checked
    return run_dir


def test_plot_pairs_spp_in_blue_with_vanilla_in_orange_per_panel_as_figure_3(tmp_path):
    for env in ("Ant-v4", "Humanoid-v4"):
        for algo in ("ddpg", "td3", "sac"):
            for seed in (1, 2, 3):
                fake_run(tmp_path, env, f"spp_{algo}", seed, [1.0, 2.0 * seed])
                fake_run(tmp_path, env, algo, seed, [1.0, float(seed)])
    (tmp_path / "benchmark.json").write_text(json.dumps({"suite": "fig3", "envs": ["Ant-v4", "Humanoid-v4"]}))
    curves = plot.curves_of(plot.read_root(str(tmp_path)))
    fig = plot.draw(curves, "pairs", "fig3", ["Ant-v4", "Humanoid-v4"], suite="fig3")
    axes = fig.axes
    assert len(axes) == 6 and axes[1].get_title() == "(b) Ant-v4: SPP-TD3 vs TD3"
    assert axes[5].get_title() == "(f) Humanoid-v4: SPP-SAC vs SAC"
    for ax in axes:
        assert [line.get_color() for line in ax.get_lines()] == ["tab:blue", "tab:orange"]
        assert [t.get_text() for t in ax.get_legend().get_texts()][0].endswith("(3 seeds)")
    spp_td3 = axes[1].get_lines()[0]
    assert list(spp_td3.get_xdata()) == [5000, 10000] and list(spp_td3.get_ydata()) == [1.0, 4.0]  # mean over seeds

    assert plot.main([str(tmp_path)]) == 0
    table = (tmp_path / "fig3.md").read_text()
    assert "| Ant-v4 | SPP-TD3 | 3 | 10000 | 4.0 ± 1.6 | 4.0 [2.0, 6.0] |" in table  # final 2, 4, 6
    assert "git commit 0123456" in table and "each the mean of 10 episodes" in table


def test_plot_letters_a_panel_as_the_papers_figure_does(tmp_path):
    # the paper's Fig. 3d is Humanoid's DDPG panel: a grid of that panel alone draws "(d)", not "(a)"
    for exp_name in ("spp_ddpg", "ddpg"):
        fake_run(tmp_path, "HumanoidZeroContacts-v1", exp_name, 1, [1.0, 2.0])
    curves = plot.curves_of(plot.read_root(str(tmp_path)))
    titles = [ax.get_title() for ax in plot.draw(curves, "pairs", "fig3", [], suite="fig3").axes]
    assert titles == ["(d) HumanoidZeroContacts-v1: SPP-DDPG vs DDPG"]
    assert plot.paper_letter("fig4", "CarPush-v1", "td3", "return") == "c"
    assert plot.paper_letter("fig5", "AntPush-v1", "td3", "return") is None  # Fig. 5a is the success rate
    assert plot.paper_letter("fig7", "DoggoGoal-v0", "td3", "return") == "b"


def test_plot_draws_d3g_green_in_the_td3_panel_of_figure_3_and_purple_in_figure_4(tmp_path):
    for seed in (1, 2):
        fake_run(tmp_path, "Ant-v4", "spp_td3", seed, [1.0, 2.0])
        fake_run(tmp_path, "Ant-v4", "td3", seed, [1.0, 1.5])
        d = fake_run(tmp_path, "Ant-v4", "d3g", seed, [0.5, 1.0])
        config = json.loads((d / "config.json").read_text())
        del config["args"]["vanilla"]  # d3g.py has no --vanilla
        (d / "config.json").write_text(json.dumps(config))
    curves = plot.curves_of(plot.read_root(str(tmp_path)))
    (panel,) = plot.draw(curves, "pairs", "fig3", ["Ant-v4"]).axes
    assert sorted(line.get_color() for line in panel.get_lines()) == ["tab:blue", "tab:green", "tab:orange"]
    assert "D3G" in panel.get_title() and "TD3" in panel.get_title()
    (panel,) = plot.draw(curves, "envs", "fig4", ["Ant-v4"]).axes
    colours = {
        t.get_text().split(" (")[0]: line.get_color()
        for t, line in zip(panel.get_legend().get_texts(), panel.get_lines())
    }
    assert colours == {"SPP-TD3": "tab:blue", "TD3": "tab:orange", "D3G": "tab:purple"}


def test_plot_gives_antpush_a_success_rate_panel_and_column(tmp_path):
    fake_run(tmp_path, "AntPush-v0", "spp_td3", 1, [-900.0, -50.0], success=[0.0, 1.0])
    fake_run(tmp_path, "AntPush-v0", "spp_td3", 2, [-900.0, -800.0], success=[0.0, 0.0], finished=False)
    fig = plot.draw(plot.curves_of(plot.read_root(str(tmp_path))), "pairs", "fig5", [])
    assert [ax.get_ylabel() for ax in fig.axes] == ["eval return", "eval success rate"]
    assert list(fig.axes[1].get_lines()[0].get_ydata()) == [0.0, 0.5]
    assert plot.main([str(tmp_path), "--name", "fig5"]) == 0
    row = "| AntPush-v0 | SPP-TD3 | 2 (1 unfinished) | 10000 | -425.0 ± 375.0 | -425.0 [-800.0, -50.0] | 0.50 ± 0.50 |"
    assert row in (tmp_path / "fig5.md").read_text()


def test_plot_draws_the_curve_only_as_far_as_every_seed_reached(tmp_path):
    fake_run(tmp_path, "Ant-v4", "spp_td3", 1, [1.0, 2.0, 3.0])
    fake_run(tmp_path, "Ant-v4", "spp_td3", 2, [3.0, 4.0], finished=False)
    (curve,) = plot.curves_of(plot.read_root(str(tmp_path)))
    assert list(curve.steps) == [5000, 10000] and curve.values.tolist() == [[1.0, 2.0], [3.0, 4.0]]


def test_plot_reads_seeds_that_evaluate_at_their_own_steps_on_a_common_grid(tmp_path):
    """The authors' schedule ends epochs at episode ends: two seeds' evaluations at different frames."""
    for seed, steps, returns in [
        (1, [5100, 10300, 15200], [1.0, 2.0, 4.0]),
        (2, [5900, 11000, 16100], [3.0, 5.0, 6.0]),
    ]:
        run_dir = tmp_path / f"Ant-v4__spp_td3__{seed}"
        run_dir.mkdir()
        args = {"env": "Ant-v4", "exp_name": "spp_td3", "vanilla": False, "seed": seed, "eval_every": 5000}
        (run_dir / "config.json").write_text(json.dumps({"args": args}))
        rows = ["env_step,return_mean,return_std,success_rate"] + [f"{s},{r},0.0," for s, r in zip(steps, returns)]
        (run_dir / "eval.csv").write_text("\n".join(rows) + "\n")
    (curve,) = plot.curves_of(plot.read_root(str(tmp_path)))
    assert curve.interpolated and list(curve.steps) == [10000, 15000]  # spanned by both seeds
    expected = [[1 + 4900 / 5200, 2 + 2 * 4700 / 4900], [3 + 2 * 4100 / 5100, 5 + 4000 / 5100]]
    assert np.allclose(curve.values, expected)
    text = plot.table([curve], "t", str(tmp_path), [], 1000, 0, at=(10000, 12000, 20000))
    mean, std = np.mean([expected[0][0], expected[1][0]]), np.std([expected[0][0], expected[1][0]])
    later = np.array([expected[0][1], expected[1][1]])
    assert f"| {mean:.1f} ± {std:.1f} | {later.mean():.1f} ± {later.std():.1f} | - | 15000 |" in text


def test_iqm_is_the_mean_of_the_middle_half_of_the_scores():
    assert plot.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5  # 1, 2 and 7, 8 cut
    assert plot.iqm([0, 0, 0, 0, 0, 0, 0, 0, 0, 1000]) == 0.0  # floor(10 / 4) = 2 cut at each end
    assert plot.iqm([1, 2, 9]) == 4.0  # fewer than 4: nothing cut
    assert plot.iqm([[1, 100], [2, 200]]) == 51.0  # a runs x tasks matrix: over all its scores


def test_iqm_bootstrap_interval_resamples_runs_within_each_task():
    low, high = plot.iqm_ci([1.0, 2.0, 3.0, 4.0, 10.0], reps=20_000)
    assert 1.0 <= low < plot.iqm([1.0, 2.0, 3.0, 4.0, 10.0]) < high <= 10.0
    assert plot.iqm_ci([5.0] * 4) == (5.0, 5.0)
    # each task column constant: a stratified resample keeps 4 scores of each task, so every resample's IQM is 50
    # (an unstratified one would draw, say, six 0s and two 100s)
    assert plot.iqm_ci(np.array([[0.0, 100.0]] * 4), reps=2000) == (50.0, 50.0)
    assert plot.iqm_ci([1.0, 2.0, 3.0, 4.0, 10.0], reps=5000, seed=3) == plot.iqm_ci(
        [1, 2, 3, 4, 10], reps=5000, seed=3
    )


def test_plot_table_of_a_fixed_grid_equals_the_stored_reference(tmp_path, monkeypatch):
    """tests/data/plot_grid: 2 envs x SPP-TD3, TD3 x 4 seeds of made-up eval.csv files; plot_grid.md is what plot.py
    wrote for them (rliable's bootstrap is seeded, numpy and rliable are pinned)."""
    monkeypatch.chdir(ROOT)
    argv = ["tests/data/plot_grid", "--out", str(tmp_path), "--bootstrap-reps", "2000", "--aggregate-reps", "500"]
    assert plot.main([*argv, "--at", "2000"]) == 0
    assert (tmp_path / "plot_grid.md").read_text() == (ROOT / "tests" / "data" / "plot_grid.md").read_text()
    assert (tmp_path / "plot_grid_profiles.png").stat().st_size > 10_000


def test_rliable_aggregates_are_those_of_the_min_max_normalised_finals(monkeypatch):
    monkeypatch.chdir(ROOT)
    curves = plot.curves_of(plot.read_root("tests/data/plot_grid"))
    finals = plot.normalised_finals(curves)
    by = {(c.env, c.label): c.values[:, -1] for c in curves}
    for env_index, env in enumerate(["EnvA-v0", "EnvB-v0"]):
        everything = np.concatenate([by[env, "SPP-TD3"], by[env, "TD3"]])
        low, high = everything.min(), everything.max()
        for label in ["SPP-TD3", "TD3"]:
            envs, x = finals[label]
            assert envs == ["EnvA-v0", "EnvB-v0"]
            np.testing.assert_allclose(x[:, env_index], (by[env, label] - low) / (high - low))
    points, intervals = plot.rliable_aggregates({k: x for k, (_, x) in finals.items()}, reps=300, seed=0)
    for label, (_, x) in finals.items():
        iqm, mean, median, gap = points[label]
        assert iqm == pytest.approx(plot.iqm(x)) and mean == pytest.approx(x.mean())
        assert median == pytest.approx(np.median(x.mean(axis=0))) and gap == pytest.approx(
            np.mean(np.maximum(1 - x, 0))
        )
        assert (intervals[label][0] <= points[label] + 1e-12).all() and (
            points[label] <= intervals[label][1] + 1e-12
        ).all()


def test_the_tables_own_iqm_interval_agrees_with_rliables():
    """Each row's IQM CI is computed here, vectorised (rliable's loop took 30 s a row at 50000 resamples): the same
    stratified bootstrap, so the two intervals agree up to resampling noise."""
    pytest.importorskip("rliable")
    scores = np.array([[1.0, 10.0], [2.0, 30.0], [4.0, 20.0], [8.0, 60.0], [3.0, 50.0]])
    ours = plot.iqm_ci(scores, reps=20_000, seed=1)
    points, intervals = plot.rliable_aggregates({"x": scores}, reps=5000, seed=1)
    assert points["x"][0] == pytest.approx(plot.iqm(scores))
    assert np.allclose(ours, intervals["x"][:, 0], rtol=0.06), (ours, intervals["x"][:, 0])


def test_plot_bad_input_gets_one_line(tmp_path):
    cases = [
        ([str(tmp_path / "nope")], "is not a directory"),
        ([str(tmp_path)], "no run with an evaluation"),
        ([str(tmp_path), "--layout", "grid"], "invalid choice 'grid' for argument '--layout'"),
    ]
    for argv, message in cases:
        result = subprocess.run(
            [sys.executable, str(ROOT / "plot.py"), *argv], capture_output=True, text=True, cwd=ROOT
        )
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr


def test_authors_protocol_gives_fig3_their_observations_and_run_lengths(tmp_path):
    result = bench("--suite", "fig3", "--protocol", "authors", "--seeds", "1", "--out", str(tmp_path), "--dry-run")
    assert result.returncode == 0, result.stderr
    every = result.stdout.splitlines()
    lines = [line for line in every if "/d3g.py" not in line]
    d3g = [line for line in every if "/d3g.py" in line]
    assert len(lines) == 12 and all(line.endswith("--protocol authors") for line in lines)
    # D3G: MuJoCo 1.5's observations (Sec. 5.1): Ant's live contact forces, Humanoid-v4's; TD3's length
    assert [line.split("--env ")[1].split()[0] for line in d3g] == ["AntContacts-v1", "HumanoidContacts-v1"]
    assert all("--protocol" not in line and "--total-timesteps 2000000" in line for line in d3g)
    algo = [line.split("/spp_")[1].split(".py")[0] for line in lines]
    env_of = {
        (a, "--vanilla" in line): line.split("--env ")[1].split()[0] for a, line in zip(algo, lines) if "Ant" in line
    }
    assert env_of["ddpg", False] == env_of["ddpg", True] == "AntContacts-v1"
    assert env_of["td3", False] == env_of["sac", True] == "AntZeroContacts-v1"
    assert all("Humanoid-v4" not in line and "Ant-v4" not in line for line in lines)
    steps = {a: line.split("--total-timesteps ")[1].split()[0] for a, line in zip(algo, lines)}
    assert steps == {"ddpg": "2000000", "td3": "2000000", "sac": "1000000"}
    refused = bench("--suite", "fig6", "--protocol", "authors", "--seeds", "1", "--out", str(tmp_path), "--dry-run")
    assert refused.returncode != 0 and refused.stderr.count("\n") == 1 and "paper protocol only" in refused.stderr


def test_authors_protocol_runs_fig4_and_fig5_on_the_v1_ids(tmp_path):
    # The physics of their MuJoCo (capsule inertia) and, on CarPush, the dims their training planned.
    for suite, expected in [
        ("fig4", {"DoggoGoal-v1", "DoggoButton-v1", "CarPush-v1", "DoggoColumns-v1"}),
        ("fig5", {"AntPush-v1"}),
    ]:
        result = bench("--suite", suite, "--protocol", "authors", "--seeds", "1", "--out", str(tmp_path), "--dry-run")
        assert result.returncode == 0, result.stderr
        assert {line.split("--env ")[1].split()[0] for line in result.stdout.splitlines()} == expected
