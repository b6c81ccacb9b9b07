"""benchmark.py extends a grid: the same command with a larger --total-timesteps carries each finished (or resumable)
shorter run on to it with `--resume DIR --total-timesteps N`, to the bytes of a grid started at N; a longer run is
left alone, a finished one without its checkpoint/ is refused in one line, a run whose files fail their FINISHED
marker is not touched. One real grid of one tiny SPP-TD3 run (400 env steps, then 800)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import benchmark

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--random-samples", "200", "--eval-every", "200", "--eval-episodes", "2", "--batch-size", "32"]
TINY += ["--cm-batch-size", "32", "--gradient-steps", "10", "--cm-update-every", "100", "--cm-update-batches", "5"]
TINY += ["--buffer-size", "1000"]  # given, so that the 400-step run holds what a run started with 800 holds
NAME = "InvertedPendulum-v4__spp_td3__1"


def grid(out, steps, *more, modes=("spp",)):
    return ["--suite", "custom", "--envs", "InvertedPendulum-v4", "--scripts", "spp_td3", "--modes", *modes, *more,
            "--seeds", "1", "--total-timesteps", str(steps), "--jobs", "1", "--out", str(out), "--", *TINY]  # fmt: skip


def bench(argv):
    return subprocess.run([sys.executable, str(ROOT / "benchmark.py"), *argv], capture_output=True, text=True, cwd=ROOT)


def snapshot(d):
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(Path(d).rglob("*")) if p.is_file()}


def committed(src, dst):
    """What results/ keeps of a run in git (config, csv files, FINISHED): a run as a fresh clone holds it."""
    dst.mkdir(parents=True)
    for name in ("config.json", "eval.csv", "timing.csv", "FINISHED"):
        shutil.copy(src / name, dst / name)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """A grid at 400 env steps, finished through benchmark.py (FINISHED written, checkpoint/ kept)."""
    out = tmp_path_factory.mktemp("grid")
    done = bench(grid(out, 400))
    assert done.returncode == 0, done.stderr
    assert json.loads((out / NAME / "FINISHED").read_text())["total_timesteps"] == 400
    return out


def test_a_finished_grid_run_again_longer_is_extended_to_the_bytes_of_a_grid_started_longer(short, tmp_path, capsys):
    out = tmp_path / "extended"
    shutil.copytree(short, out)
    assert benchmark.main(grid(out, 800, "--dry-run")) == 0
    line = capsys.readouterr().out.strip()
    assert line == (
        f"OMP_NUM_THREADS=1 {sys.executable} {ROOT / 'spp_td3.py'} --resume {out / NAME} --total-timesteps 800 "
        "--quiet  # extend: 400 -> 800"
    )
    done = bench(grid(out, 800))
    assert done.returncode == 0, done.stderr
    assert f"started  {NAME} (extend)" in done.stdout and f"finished {NAME} (extend, " in done.stdout
    assert done.stdout.splitlines()[-1].startswith("1 runs: 1 ran to the end, 0 had finished before, 0 failed")
    headers = [line.split()[3] for line in (out / "logs" / f"{NAME}.log").read_text().splitlines() if line[:2] == "# "]
    assert headers == ["start:", "extend:"]
    started = tmp_path / "started"
    done = bench(grid(started, 800))
    assert done.returncode == 0, done.stderr
    for name in ("eval.csv", "model.pt"):
        assert (out / NAME / name).read_bytes() == (started / NAME / name).read_bytes(), name
    config = json.loads((out / NAME / "config.json").read_text())
    assert config["args"]["total_timesteps"] == 800 and config["extended"] == [{"from": 400, "to": 800}]
    assert json.loads((out / NAME / "FINISHED").read_text())["total_timesteps"] == 800  # a fresh marker at 800

    # at 800 now: the same command skips it; the 400 command leaves the longer run alone and says so
    before = snapshot(out / NAME)
    for steps, note in [
        (800, ""),
        (400, "; it ran 800 env steps, more than the grid's 400: left alone, never shortened"),
    ]:
        assert benchmark.main(grid(out, steps)) == 0
        assert f"skipped  {NAME} (finished before{note})" in capsys.readouterr().out
    assert snapshot(out / NAME) == before


def test_a_finished_run_without_its_checkpoint_is_refused_in_one_line_and_the_grid_goes_on(short, tmp_path, capsys):
    out = tmp_path / "clone"
    committed(short / NAME, out / NAME)
    other = out / "InvertedPendulum-v4__td3__1"  # a run of the same grid already at 800: skipped beside the refusal
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"args": {"env": "InvertedPendulum-v4", "total_timesteps": 800}}))
    (other / "model.pt").write_bytes(b"")
    benchmark.mark_finished(str(other))
    before = {d: snapshot(out / d) for d in (NAME, other.name)}
    modes = ("spp", "vanilla")
    message = (
        f"{NAME} (extend) refused: it finished at 400 env steps and its checkpoint/ is not here (it stays on the "
        "machine that ran it), so it cannot go on to 800; left as it is"
    )
    assert benchmark.main(grid(out, 800, "--dry-run", modes=modes)) == 0
    assert capsys.readouterr().out.splitlines()[0] == f"# {message}"
    assert benchmark.main(grid(out, 800, modes=modes)) == 1
    captured = capsys.readouterr()
    assert f"refused  {NAME}: {message}" in captured.out and "skipped  InvertedPendulum-v4__td3__1" in captured.out
    summary = "2 runs: 0 ran to the end, 1 had finished before, 0 failed, 1 could not be extended (no checkpoint/ here)"
    assert captured.out.splitlines()[-1].startswith(summary)
    assert captured.err.splitlines() == [f"failed: {message}"]
    assert {d: snapshot(out / d) for d in before} == before  # nothing trained over it
    assert not (out / "logs" / f"{NAME}.log").exists()


def test_an_extension_is_not_started_on_a_run_whose_files_fail_their_marker(short, tmp_path, capsys):
    out = tmp_path / "edited"
    shutil.copytree(short, out)
    with open(out / NAME / "eval.csv", "a") as f:
        f.write("600,1.0,0.0,\n")
    before = snapshot(out / NAME)
    with pytest.raises(SystemExit) as stop:
        benchmark.main(grid(out, 800))
    assert stop.value.code == 2 and "its sha256 is not the one FINISHED records" in capsys.readouterr().err
    # and where the job itself comes to it (a SLURM job starts long after benchmark.py checked)
    run = benchmark.Run("spp_td3.py", "InvertedPendulum-v4", False, 1, str(out), 800)
    assert benchmark.plan(run)[0] == "extend"
    with pytest.raises(benchmark.RunFailed, match=r"\(extend\) not started: .*eval.csv: its sha256 is not the one"):
        benchmark.RunJob(run)()
    assert snapshot(out / NAME) == before


def test_plan_extends_what_is_shorter_and_never_shortens(tmp_path):
    def run_dir(name, steps, *files):
        d = tmp_path / f"E-v0__spp_td3__{name}"
        (d / "checkpoint").mkdir(parents=True) if "checkpoint" in files else d.mkdir()
        (d / "config.json").write_text(json.dumps({"args": {"total_timesteps": steps}}))
        for file in set(files) - {"checkpoint"}:
            (d / file).write_text("{}")
        return benchmark.Run("spp_td3.py", "E-v0", False, name, str(tmp_path), 800)

    resume = [sys.executable, str(ROOT / "spp_td3.py"), "--resume"]
    extend = ["--total-timesteps", "800", "--quiet"]
    cases = [
        (run_dir(1, 400, "FINISHED", "checkpoint"), "extend", True),
        (run_dir(2, 400, "model.pt", "checkpoint"), "extend", True),
        (run_dir(3, 400, "checkpoint"), "extend", True),  # unfinished: resumed straight on to 800
        (run_dir(4, 400, "FINISHED"), "refuse", False),
        (run_dir(5, 800, "FINISHED", "checkpoint"), "skip", False),
        (run_dir(6, 1600, "FINISHED", "checkpoint"), "skip", False),  # longer: left alone
        (run_dir(7, 1600, "checkpoint"), "resume", False),  # longer, unfinished: to its own length, not shortened
    ]
    for run, action, extended in cases:
        got = benchmark.plan(run)
        assert got[0] == action, run.name
        if extended:
            assert got[1] == [*resume, run.run_dir, *extend]
    assert benchmark.finished_mismatch(cases[5][0]) == (
        "it ran 1600 env steps, more than the grid's 800: left alone, never shortened"
    )
    unplanned = benchmark.Run("spp_td3.py", "E-v0", False, 1, str(tmp_path))  # no --total-timesteps: its own length
    assert benchmark.plan(unplanned) == ("skip", None)
