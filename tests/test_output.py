"""What a run prints says one thing once (issue 45): the progress bar ends once, with the last evaluation; a -v4 id
gets one note on why v4, not gymnasium's coloured warning; a finished run's resume prints one line; and the
too-short run's error names the flags of a short run."""

import csv
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHORT = ["--total-timesteps", "600", "--random-samples", "200", "--eval-every", "200", "--eval-episodes", "1"]
SHORT += ["--batch-size", "32", "--cm-batch-size", "32", "--gradient-steps", "5", "--cm-update-every", "100"]


def run(*flags, **environment):
    env = dict(os.environ, OMP_NUM_THREADS="1", TQDM_MININTERVAL="0", **environment)  # the bar drawn at every update
    return subprocess.run([sys.executable, os.path.join(ROOT, "spp_td3.py"), *flags], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_a_run_prints_its_bar_once_to_the_end_one_v4_note_and_a_finished_resume_one_line(tmp_path):
    d = tmp_path / "run"
    done = run("--env", "InvertedPendulum-v4", *SHORT, "--run-dir", str(d))
    assert done.returncode == 0, done.stderr
    renders = [r for r in done.stderr.replace("\r", "\n").splitlines() if "/600 frames" in r]
    with open(d / "eval.csv", newline="") as f:
        last = float(list(csv.DictReader(f))[-1]["return_mean"])
    assert sum("100%" in r for r in renders) == 1 and renders[-1].startswith("100%"), renders[-3:]
    assert f"eval={last:.1f}" in renders[-1]  # the bar's last line shows the last evaluation
    assert any("SPS=" in r and "eval=" not in r for r in renders) and not any("eval=nan" in r for r in renders)
    notes = [line for line in done.stderr.splitlines() if line.startswith("note: ")]
    assert notes == ["note: InvertedPendulum-v4, not v5: the v4 MuJoCo envs keep the observations of the v2/v3 envs "
                     "the paper ran"]  # fmt: skip
    assert "out of date" not in done.stderr and "\x1b[" not in done.stderr
    assert done.stdout == f"run written to {d}\n"
    again = run("--resume", str(d))
    assert again.returncode == 0 and again.stderr == ""
    assert again.stdout == f"the run in {d} finished at env step 600; nothing to resume\n"


def test_a_too_short_run_is_told_the_flags_of_a_short_one():
    done = run("--env", "InvertedPendulum-v4", "--total-timesteps", "3000", "--dry-run")
    assert done.returncode == 2
    assert "--random-samples 1000 --eval-every 1000 --eval-episodes 1" in done.stderr
    short = run("--env", "InvertedPendulum-v4", "--total-timesteps", "3000", "--random-samples", "1000", "--eval-every",
                "1000", "--eval-episodes", "1", "--dry-run")  # fmt: skip
    assert short.returncode == 0, short.stderr  # the flags it names make the run valid


def test_an_authors_run_counts_frames_as_eval_csv_does_in_its_bar_and_timing_csv(tmp_path):
    # the authors' SPP run: its 200 CM pre-training steps are no frames; the bar shows them beside frame 0, then counts
    # frames to the end, where eval.csv and timing.csv end too (steps_taken: the 200 more)
    d = tmp_path / "run"
    authors = ["--protocol", "authors", "--buffer-mode", "stop", "--buffer-size", "1000", "--normalize-every", "200"]
    done = run("--env", "InvertedPendulum-v4", *SHORT, *authors, "--update-every", "50", "--run-dir", str(d))
    assert done.returncode == 0, done.stderr
    renders = done.stderr.replace("\r", "\n").splitlines()
    assert any("pretraining=150/200" in r for r in renders), renders[:5]
    with open(d / "eval.csv", newline="") as f:
        frames = int(list(csv.DictReader(f))[-1]["env_step"])
    with open(d / "timing.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    assert int(last["env_step"]) == frames and int(last["steps_taken"]) == frames + 200
    ends = [r for r in renders if r.startswith("100%")]
    assert len(ends) == 1 and f" {frames}/{frames} frames " in ends[0], ends


def test_a_stopped_authors_run_names_where_it_stopped_as_eval_csv_counts(tmp_path):
    # SIGTERM inside an env step (conftest's SelfKilling): in the 200 CM pre-training steps the run says so, after them
    # it names the frame, which is the step less the 200 (eval.csv's env_step), not the steps taken
    authors = ["--protocol", "authors", "--buffer-mode", "stop", "--buffer-size", "1000", "--normalize-every", "200"]
    flags = ["--env", "conftest:KillablePendulum-v0", *SHORT, *authors, "--update-every", "50", "--quiet"]
    for term_at, said in ((150, "in the CM pre-training (step 150 of 200)"), (450, "at env step 250")):
        done = run(*flags, "--run-dir", str(tmp_path / str(term_at)), SPP_TERM_AT_STEP=str(term_at))
        assert done.returncode == 143 and f"stopped by SIGTERM {said} with a checkpoint" in done.stderr, done.stderr
