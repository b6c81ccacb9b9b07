"""benchmark.py against a real SLURM cluster: `--launcher slurm --cluster slurm`, sbatch, squeue, requeues, scancel.

They need a cluster: `sudo bash benchmarks/slurm_local.sh up` starts a one-node one on this machine (CI does), with
the partition `debug`. Without one they skip, with the command in the reason; in CI (CI=true) they fail instead.
Select them with `-m slurm`. The jobs run as the submitting user on this machine, so they share its paths.

The time-limit test is the slow one: SLURM's smallest time limit is one minute and its warning signal may come up
to a minute early (sbatch --signal), so it runs a job of about two and a half minutes of training under a
two-minute limit, signalled 30 s before it: the signal lands 30 to 90 s into each start. The job's length is set
from this machine's own speed (a short probe run first), since a fixed one finished before the first signal on a
machine three times faster than the one it was sized on. A requeued job waits before it may start
again for as long as a job credential lives (AuthInfo cred_expire, 2 minutes by default: seen as the requeue
time + 121 s); slurm_local.sh sets 20 s, and the job starts again about 27 s after its requeue. The file took
8 min 29 s here beside two trainings, nearly all of it the time-limit test (4 requeues).
"""

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from test_benchmark import RESUME_FLAGS, TINY, log_actions, same_model, wait_for_first_evaluation

ROOT = Path(__file__).resolve().parent.parent
PARTITION = "debug"
pytestmark = pytest.mark.slurm
SLURM = ["--launcher", "slurm", "--cluster", "slurm", "--wait", "--slurm-partition", PARTITION, "--slurm-mem-gb", "1"]
PAIR = ["--suite", "custom", "--envs", "InvertedPendulum-v5", "--scripts", "spp_td3", "--seeds", "1"]
ONE = [*PAIR, "--modes", "spp", "--jobs", "1"]
RUN = "InvertedPendulum-v5__spp_td3__1"
# the time-limit test's run: long enough that its job, signalled 30 to 90 s into each start, is requeued a few times
# (at least once: the test asserts that much). At least 100k env steps (2 to 3 minutes of training at 1.2-1.8 ms a
# step on the machine it was first sized on), more where a probe finds this machine faster: LONG_S of training,
# 60 s past the latest signal. With 100k alone the whole test call took 70 s on an AMD EPYC with AVX-512: the run
# ended before any signal.
LONG_STEPS = 100000
LONG_S = 150
PROBE_STEPS = 10000
LONG_FLAGS = [*TINY[:2], "--eval-every", "5000", *TINY[4:]]


@pytest.fixture(scope="module", autouse=True)
def cluster():
    """The partition answers, or the tests skip (fail in CI) with how to bring a cluster up."""
    up = shutil.which("sinfo") and subprocess.run(
        ["sinfo", "--noheader", "--partition", PARTITION, "--format", "%a"], capture_output=True, text=True
    ).stdout.strip().startswith("up")
    if not up:
        reason = f"no SLURM cluster with an up partition {PARTITION!r} here: sudo bash benchmarks/slurm_local.sh up"
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)


def bench(*flags, timeout=600):
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmark.py"), *flags], capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )


def train(run_dir, steps, flags):
    """The run a grid's run must equal, trained directly."""
    cmd = [sys.executable, str(ROOT / "spp_td3.py"), "--env", "InvertedPendulum-v5", "--seed", "1"]
    cmd += ["--total-timesteps", str(steps), "--run-dir", str(run_dir), "--quiet", "--torch-threads", "1", *flags]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def long_steps(probe_dir) -> int:
    """Env steps of LONG_FLAGS training that last about LONG_S seconds here: a PROBE_STEPS run's seconds per step
    (its timing.csv's last wall_s, so its start and evaluations count too), rounded up to a multiple of the
    evaluation interval, never below LONG_STEPS."""
    probe = train(probe_dir, PROBE_STEPS, LONG_FLAGS)
    assert probe.wait(timeout=600) == 0, probe.stderr.read()
    rows = (Path(probe_dir) / "timing.csv").read_text().splitlines()
    seconds_per_step = float(rows[-1].split(",")[2]) / PROBE_STEPS
    steps = -(-int(LONG_S / seconds_per_step) // 5000) * 5000
    return max(LONG_STEPS, steps)


class Lines:
    """A process's stdout read in a thread, so that the test can watch it and still not block the process."""

    def __init__(self, proc):
        self.lines: list[str] = []
        self.thread = threading.Thread(target=lambda: self.lines.extend(iter(proc.stdout.readline, "")), daemon=True)
        self.thread.start()

    def job_id(self, deadline_s=60) -> str:
        deadline = time.time() + deadline_s
        while time.time() < deadline:
            for line in list(self.lines):
                if match := re.search(r"\(SLURM job ([\d_]+)", line):
                    return match.group(1)
            time.sleep(0.1)
        raise AssertionError(f"no SLURM job id in benchmark.py's output: {self.lines}")

    def text(self) -> str:
        self.thread.join(timeout=10)
        return "".join(self.lines)


def test_a_grid_on_slurm_equals_the_same_grid_run_here(tmp_path):
    slurm, local = tmp_path / "slurm", tmp_path / "local"
    result = bench(*PAIR, "--total-timesteps", "400", "--out", str(slurm), *SLURM, "--", *TINY)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.splitlines()[-1].startswith("2 runs: 2 ran to the end")
    assert "Bypassing sacct" not in result.stderr and "accounting storage is disabled" not in result.stderr
    # squeue, standing in for sacct, saw the jobs start (a job shorter than a poll's interval could go unseen)
    assert result.stdout.count("started  ") >= 1
    assert len(list((slurm / "submitit").glob("*_submitted.pkl"))) == 2  # one job array of two, through sbatch

    result = bench(*PAIR, "--total-timesteps", "400", "--out", str(local), "--jobs", "2", "--", *TINY)
    assert result.returncode == 0, result.stderr
    for name in (RUN, "InvertedPendulum-v5__td3__1"):
        assert (slurm / name / "eval.csv").read_bytes() == (local / name / "eval.csv").read_bytes()
        assert same_model(slurm / name, local / name)


def test_a_job_at_its_time_limit_is_requeued_and_resumes_bit_for_bit(tmp_path, capsys):
    steps = long_steps(tmp_path / "probe")
    reference = train(tmp_path / "reference", steps, LONG_FLAGS)  # on the other core meanwhile
    out = tmp_path / "grid"
    limit = ["--slurm-time", "2", "--slurm-signal-delay-s", "30"]
    cmd = [sys.executable, str(ROOT / "benchmark.py"), *ONE, "--total-timesteps", str(steps), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, *SLURM, *limit, "--", *LONG_FLAGS], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    lines = Lines(proc)
    lines.job_id()  # submitted
    deadline = time.time() + 900
    while proc.poll() is None and time.time() < deadline:
        time.sleep(1)
    if proc.poll() is None:
        proc.kill()
    proc.wait()
    stderr = proc.stderr.read()  # not communicate(): it would take stdout's lines from the reading thread
    assert proc.returncode == 0, lines.text() + stderr
    assert reference.wait(timeout=600) == 0, reference.stderr.read()

    log = (out / "logs" / f"{RUN}.log").read_text()
    actions = log_actions(out / "logs" / f"{RUN}.log")
    requeues = len(actions) - 1
    with capsys.disabled():
        print(f"\n    SLURM time limit: {steps} steps; signalled, checkpointed, requeued {requeues} times: {actions}")
    assert requeues >= 1 and actions == ["start"] + ["resume"] * requeues
    assert log.count("stopped by SIGUSR1") == requeues
    # the progress display saw it wait each time (polls every 15 s, the wait ~27 s); once more if a signal came as
    # the run ended: that start finds the run finished and skips
    assert lines.text().count("requeued ") >= requeues
    assert (out / RUN / "eval.csv").read_bytes() == (tmp_path / "reference" / "eval.csv").read_bytes()
    assert (out / RUN / "model.pt").read_bytes() == (tmp_path / "reference" / "model.pt").read_bytes()


def test_scancel_checkpoints_the_run_and_the_same_command_resumes_it(tmp_path):
    reference = train(tmp_path / "reference", 4000, RESUME_FLAGS)
    out = tmp_path / "grid"
    cmd = [sys.executable, str(ROOT / "benchmark.py"), *ONE, "--total-timesteps", "4000", "--out", str(out), *SLURM]
    cmd += ["--", *RESUME_FLAGS]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines = Lines(proc)
    job_id = lines.job_id()
    wait_for_first_evaluation(out / RUN, proc)
    subprocess.run(["scancel", job_id], check=True)
    proc.wait(timeout=120)
    stderr = proc.stderr.read()
    assert proc.returncode == 1, lines.text() + stderr
    assert f"stopped  {RUN}" in lines.text() and "1 stopped" in lines.text()
    assert (out / RUN / "checkpoint").is_dir() and not (out / RUN / "model.pt").exists()
    assert "stopped by SIGTERM" in (out / "logs" / f"{RUN}.log").read_text()

    result = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"finished {RUN} (resume" in result.stdout
    assert log_actions(out / "logs" / f"{RUN}.log") == ["start", "resume"]
    assert reference.wait(timeout=300) == 0, reference.stderr.read()
    assert (out / RUN / "eval.csv").read_bytes() == (tmp_path / "reference" / "eval.csv").read_bytes()
    assert (out / RUN / "model.pt").read_bytes() == (tmp_path / "reference" / "model.pt").read_bytes()
