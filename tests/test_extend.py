"""Extending a run: `--resume RUN --total-timesteps N` carries a finished run on to N frames and writes the eval.csv
and model.pt of a run started with N, under both protocols and in every script; what the planned length decided
(a preset buffer of the old length, an evaluation off the schedule at the old end) is refused in one line. And
timing.csv, each run's clock, beside them."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

import harness
import spp_td3

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPP = [
    "--env",
    "conftest:KillablePendulum-v0",  # Pendulum-v1: episodes of exactly 200 steps
    "--random-samples",
    "300",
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
]
# The buffer as the 300k grid sized it: given, and larger than the longest run, so the extension stores what a run
# started with N stores. Under the authors' protocol a stop buffer smaller than the run ends collecting (at 1000).
PROTOCOLS = {
    "paper": ["--buffer-mode", "fifo", "--buffer-size", "2000"],
    "authors": ["--protocol", "authors", "--buffer-mode", "stop", "--buffer-size", "1000", "--normalize-every", "200"],
}
D3G = ["--env", "conftest:KillableHopper-v4", "--random-samples", "200", "--eval-every", "200", "--eval-episodes", "2"]
D3G += ["--batch-size", "32", "--log-every", "100", "--buffer-size", "2000", "--quiet"]
CASES = [(script, protocol) for script in ("spp_td3.py", "spp_ddpg.py", "spp_sac.py") for protocol in PROTOCOLS]
CASES += [("d3g.py", "its own")]


def run(script, *flags, kill_at=None):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, script), *flags], cwd=ROOT, env=env, capture_output=True, text=True
    )


def flags_of(script, protocol):
    return D3G if script == "d3g.py" else [*SPP, *PROTOCOLS[protocol]]


def timing_rows(d):
    with open(d / "timing.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("script, protocol", CASES)
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_a_finished_run_extended_is_the_run_started_with_the_longer_budget(tmp_path, script, protocol):
    flags, extended, started = flags_of(script, protocol), tmp_path / "extended", tmp_path / "started"
    done = run(script, *flags, "--total-timesteps", "600", "--run-dir", str(extended))
    assert done.returncode == 0, done.stderr
    (extended / "FINISHED").write_text("{}")  # benchmark.py's marker of the 600-frame run
    timed = timing_rows(extended)
    done = run(script, "--resume", str(extended), "--total-timesteps", "1200")
    assert done.returncode == 0, done.stderr
    done = run(script, *flags, "--total-timesteps", "1200", "--run-dir", str(started))
    assert done.returncode == 0, done.stderr
    for name in ("eval.csv", "model.pt"):
        assert (extended / name).read_bytes() == (started / name).read_bytes(), name
    assert not (extended / "FINISHED").exists()  # the marker described the shorter run
    config = json.loads((extended / "config.json").read_text())
    assert config["args"]["total_timesteps"] == 1200 and config["extended"] == [{"from": 600, "to": 1200}]
    # timing.csv keeps the 600-frame run's rows (its end among them) and adds the extension's end, whose CPU window
    # counts on from the checkpoint (the row before it came from another process)
    rows = timing_rows(extended)
    assert (
        rows[:-1] == timed and int(rows[-1]["env_step"]) > int(timed[-1]["env_step"]) and float(rows[-1]["cpu_s"]) > 0
    )
    assert run(script, "--resume", str(extended)).returncode == 0  # the extended run is finished: nothing to do
    assert (extended / "model.pt").read_bytes() == (started / "model.pt").read_bytes()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """Finished 600-step spp_td3 runs, by what they were started with."""
    made = {}

    def finished_run(name, *flags):
        if name not in made:
            d = tmp_path_factory.mktemp("finished") / name
            done = run("spp_td3.py", *SPP, *flags, "--run-dir", str(d))
            assert done.returncode == 0, done.stderr
            made[name] = d
        return made[name]

    return finished_run


def snapshot(d):
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "name, flags, asked, message",
    [
        (
            "buffer 2000",
            ["--total-timesteps", "600", "--buffer-mode", "fifo", "--buffer-size", "2000"],
            "400",
            "--total-timesteps 400 is below the run's 600: a run is extended, never shortened",
        ),
        (
            "preset buffer",  # Table 3's "same as number of env. interacts": 600 here, 1200 in a run started with it
            ["--total-timesteps", "600"],
            "1200",
            "its buffer is its length (600, the preset's size where --buffer-size is not given)",
        ),
        (
            "ends off the schedule",  # the last evaluation, at 700, is one a 1200-step run does not make
            ["--total-timesteps", "700", "--buffer-mode", "fifo", "--buffer-size", "2000"],
            "1200",
            "the run ended with an evaluation at frame 700, off the --eval-every 200 schedule",
        ),
    ],
)
def test_an_extension_that_could_not_match_is_one_line_and_changes_nothing(finished, name, flags, asked, message):
    d = finished(name, *flags)
    before = snapshot(d)
    done = run("spp_td3.py", "--resume", str(d), "--total-timesteps", asked)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and message in done.stderr, done.stderr
    assert snapshot(d) == before


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_an_unfinished_run_resumed_with_more_frames_goes_on_to_them(tmp_path):
    flags = [*SPP, *PROTOCOLS["paper"]]
    started, killed = tmp_path / "started", tmp_path / "killed"
    done = run("spp_td3.py", *flags, "--total-timesteps", "1200", "--run-dir", str(started))
    assert done.returncode == 0, done.stderr
    done = run("spp_td3.py", *flags, "--total-timesteps", "600", "--checkpoint-every", "250", "--run-dir", str(killed),
               kill_at=550)  # fmt: skip
    assert done.returncode == -signal.SIGKILL
    done = run("spp_td3.py", "--resume", str(killed), "--total-timesteps", "1200")
    assert done.returncode == 0, done.stderr
    for name in ("eval.csv", "model.pt"):
        assert (killed / name).read_bytes() == (started / name).read_bytes(), name
    # the rows the killed process wrote after its checkpoint at 500 are gone, as eval.csv's are
    assert [int(r["env_step"]) for r in timing_rows(killed)] == [0, 1200]


def test_timing_csv_counts_the_cpu_seconds_across_a_resume(tmp_path):
    # killed at 550, resumed from the checkpoint at 500: the end's row counts the CPU time since the row at 0, the
    # killed process's up to its checkpoint (carried in it) and the resumed one's
    d = tmp_path / "killed"
    flags = [*SPP, *PROTOCOLS["paper"], "--total-timesteps", "600", "--checkpoint-every", "250", "--run-dir", str(d)]
    assert run("spp_td3.py", *flags, kill_at=550).returncode == -signal.SIGKILL
    assert run("spp_td3.py", "--resume", str(d)).returncode == 0
    rows = timing_rows(d)
    assert [int(r["env_step"]) for r in rows] == [0, 600] and float(rows[-1]["cpu_s"]) > 0


@pytest.mark.parametrize("protocol", list(PROTOCOLS))
def test_timing_csv_has_a_row_at_every_window_and_the_end(tmp_path, monkeypatch, protocol):
    monkeypatch.setattr(harness.RunLog, "TIMING_EVERY", 400)
    d = tmp_path / "run"
    flags = [*SPP, *PROTOCOLS[protocol], "--total-timesteps", "1200", "--run-dir", str(d)]
    spp_td3.train(spp_td3.parse_args(flags))
    rows = timing_rows(d)
    assert list(rows[0]) == ["env_step", "steps_taken", "wall_s", "cpu_s", "load1"]
    steps, frames = [int(r["steps_taken"]) for r in rows], [int(r["env_step"]) for r in rows]
    if protocol == "paper":  # every env step a frame
        assert steps == frames == [0, 400, 800, 1200]
    else:  # 300 pre-training steps before frame 0; the run ends at the epoch end at frame 1300
        assert steps == [0, 300, 700, 1100, 1500, 1600] and frames == [0, 0, 400, 800, 1200, 1300]
    with open(d / "eval.csv", newline="") as f:  # timing.csv's env_step counts as eval.csv's does
        assert int(list(csv.DictReader(f))[-1]["env_step"]) == frames[-1]
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls) and all(float(r["cpu_s"]) >= 0 for r in rows[1:]) and rows[0]["cpu_s"] == ""
    assert all(float(r["load1"]) >= 0 for r in rows)
    # benchmarks/cost.py prices a run by these CPU seconds: the windows past the 300 random (or pre-training) steps
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import cost

    past = [(a, b) for a, b in zip(rows, rows[1:]) if int(a["steps_taken"]) >= 300]
    frames = sum(int(b["env_step"]) - int(a["env_step"]) for a, b in past)
    assert frames == (800 if protocol == "paper" else 1300)
    assert cost.cpu_rate(str(d), 300) == (sum(float(b["cpu_s"]) for _, b in past) / frames, frames)
    shutil.rmtree(d / "checkpoint")


def test_a_finished_run_without_its_checkpoint_is_refused_not_trained_again(finished, tmp_path):
    d = tmp_path / "copied"  # as a clone holds a committed run: config, eval.csv, timing.csv, FINISHED, no checkpoint
    shutil.copytree(
        finished("buffer 2000", "--total-timesteps", "600", "--buffer-mode", "fifo", "--buffer-size", "2000"), d
    )
    shutil.rmtree(d / "checkpoint")
    before = snapshot(d)
    for more in ([], ["--total-timesteps", "1200"]):
        done = run("spp_td3.py", "--resume", str(d), *more)
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert "the run finished, and its checkpoint/ is not here" in done.stderr
    assert snapshot(d) == before


def test_an_extension_whose_restore_is_refused_leaves_the_finished_run_as_it_was(finished, tmp_path, monkeypatch,
                                                                                   capsys):  # fmt: skip
    """The checks come before the restore and the changes (config.json's length, FINISHED and model.pt gone) after
    it: a checkpoint refused while it is put back leaves the finished run whole, as refusing() promises."""
    d = tmp_path / "finished"
    shutil.copytree(
        finished("buffer 2000", "--total-timesteps", "600", "--buffer-mode", "fifo", "--buffer-size", "2000"), d
    )
    (d / "FINISHED").write_text("{}")
    before = snapshot(d)
    assert {"FINISHED", "model.pt", "config.json", "eval.csv"} <= set(before)

    def refused(*_):
        raise RuntimeError("a checkpoint this version does not restore")

    monkeypatch.setattr(harness, "restore", refused)
    with pytest.raises(SystemExit) as stopped:
        spp_td3.train(spp_td3.parse_args(["--resume", str(d), "--total-timesteps", "1200"]))
    err = capsys.readouterr().err
    assert stopped.value.code == 1 and err.count("\n") == 1 and "is not one this version" in err, err
    assert snapshot(d) == before


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_the_authors_last_evaluation_must_be_on_the_new_lengths_schedule(tmp_path):
    """--eval-every 400 with --normalize-every 200: the authors' loop evaluates at every second epoch end, and the
    run's last evaluation at its final epoch's end. A 600-frame run ends at 700, an evaluation a 1200-frame run makes
    too, and extends to its bytes; a 400- or 800-frame run ends on an evaluation (at 500, 900) that it does not make."""
    flags = [*SPP, *PROTOCOLS["authors"]]
    flags[flags.index("--eval-every") + 1] = "400"
    started = tmp_path / "started"
    done = run("spp_td3.py", *flags, "--total-timesteps", "1200", "--run-dir", str(started))
    assert done.returncode == 0, done.stderr
    for frames, frame in [(400, 500), (600, None), (800, 900)]:
        d = tmp_path / str(frames)
        done = run("spp_td3.py", *flags, "--total-timesteps", str(frames), "--run-dir", str(d))
        assert done.returncode == 0, done.stderr
        before = snapshot(d)
        done = run("spp_td3.py", "--resume", str(d), "--total-timesteps", "1200")
        if frame is None:
            assert done.returncode == 0, done.stderr
            for name in ("eval.csv", "model.pt"):
                assert (d / name).read_bytes() == (started / name).read_bytes(), (frames, name)
        else:
            said = f"the run ended with an evaluation at frame {frame}, off the --eval-every 400 schedule"
            assert done.returncode == 2 and done.stderr.count("\n") == 1 and said in done.stderr, done.stderr
            assert snapshot(d) == before


def test_a_resume_turns_timing_csv_of_the_earlier_form_into_the_new_one(tmp_path):
    # timing.csv before issue 45: env_step (steps taken), frame; now: env_step (as eval.csv counts), steps_taken.
    # An authors' SPP run, 300 pre-training steps, resumed from its checkpoint at step 700 (frame 400): the rows up to
    # it are kept, their first two columns swapped, and the row the killed process wrote after it is dropped
    old = ["0,0,0.0,,1.0", "300,0,2.0,1.9,1.0", "700,400,5.0,2.9,1.0", "1100,800,9.0,3.8,1.0"]
    (tmp_path / "timing.csv").write_text("\r\n".join(["env_step,frame,wall_s,cpu_s,load1", *old]) + "\r\n")
    evals = ["env_step,return_mean,return_std,success_rate", "400,1.0,0.0,", "800,2.0,0.0,"]
    (tmp_path / "eval.csv").write_text("\r\n".join(evals) + "\r\n")
    run = harness.RunLog.__new__(harness.RunLog)
    run.dir, run.resumed, run.cpu_carried, run.track, run.env_id = str(tmp_path), True, None, None, "X-v0"
    run.eval_files, run.eval_csvs, run.wandb, run.lock = {}, {}, None, harness.DirLock(str(tmp_path))
    run.open(400, 5.0, env_step=700)
    run.close()
    new = ["env_step,steps_taken,wall_s,cpu_s,load1", "0,0,0.0,,1.0", "0,300,2.0,1.9,1.0", "400,700,5.0,2.9,1.0"]
    assert (tmp_path / "timing.csv").read_text().splitlines() == new
    assert (tmp_path / "eval.csv").read_text().splitlines() == evals[:2]
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import cost  # the reader takes both forms alike

    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "timing.csv").write_text("\n".join(["env_step,frame,wall_s,cpu_s,load1", *old[:3]]) + "\n")
    assert cost.cpu_rate(str(tmp_path / "old"), 300) == cost.cpu_rate(str(tmp_path), 300) == (2.9 / 400, 400)
