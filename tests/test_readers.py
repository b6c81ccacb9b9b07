"""The readers of runs (plot.py, benchmarks/claims.py, benchmarks/cost.py, benchmark.py's skip rule) check what they
read: a file that differs from its FINISHED marker's digest is refused in one line naming it, a marker-less run is
read as unverified, and a malformed eval.csv, config.json or FINISHED is one line naming the file and the line.
plot.py holds the one reading (read_root, read_eval, verify_marker); the fuzzing goes through it, the refusals through
each reader's command line."""

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import plot

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "results" / "fig4-authors-300k"  # a committed grid: config.json, eval.csv and FINISHED per run
RUN = "DoggoGoal-v0__spp_td3__1"
HEADER = "env_step,return_mean,return_std,success_rate"
ROWS = ["5000,1.5,0.25,", "10000,2.5,0.5,0.5", "15000,-3.0,1.0,1.0"]


def make_run(root: Path, eval_text: str, name: str = "Ant-v4__spp_td3__1", marker: bool = True) -> Path:
    run = root / name
    run.mkdir(parents=True)
    args = {"env": "Ant-v4", "seed": 1, "exp_name": "spp_td3", "vanilla": False, "eval_every": 5000}
    (run / "config.json").write_text(json.dumps({"args": args}, indent=2))
    (run / "eval.csv").write_bytes(eval_text.encode())
    if marker:
        digest = hashlib.sha256((run / "eval.csv").read_bytes()).hexdigest()
        (run / "FINISHED").write_text(json.dumps({"sha256": {"eval.csv": digest}}, indent=2))
    return run


def csv_text(header: str, rows: list[str]) -> str:
    return "\r\n".join([header, *rows]) + "\r\n"  # as csv.writer writes it


def refused(root: Path, *names: str) -> str:
    """The one-line error reading root gives; it names a file of the run and, for a malformed one, its line."""
    with pytest.raises(plot.RunFileError) as caught:
        plot.read_root(str(root))
    message = str(caught.value)
    assert "\n" not in message and any(name in message for name in names), message
    return message


# ----------------------------------------------------------------------------- eval.csv
def test_a_well_formed_eval_csv_reads_by_column_name_in_any_order(tmp_path):
    (run,) = plot.read_root(str(make_run(tmp_path / "a", csv_text(HEADER, ROWS)).parent))
    assert run.steps.tolist() == [5000, 10000, 15000] and run.returns.tolist() == [1.5, 2.5, -3.0]
    assert np.isnan(run.success[0]) and run.success[1:].tolist() == [0.5, 1.0] and run.verified is True
    # the columns in another order, one more column: the same numbers
    order = [3, 1, 0, 2]
    columns = [HEADER.split(",")[i] for i in order] + ["extra"]
    rows = [",".join([row.split(",")[i] for i in order] + ["x"]) for row in ROWS]
    (other,) = plot.read_root(str(make_run(tmp_path / "b", csv_text(",".join(columns), rows)).parent))
    assert other.steps.tolist() == run.steps.tolist() and other.returns.tolist() == run.returns.tolist()
    # success_rate and return_std are optional
    (bare,) = plot.read_root(str(make_run(tmp_path / "c", csv_text("return_mean,env_step", ["1.0,5000"])).parent))
    assert bare.returns.tolist() == [1.0] and np.isnan(bare.success).all()


def test_every_truncation_of_eval_csv_reads_a_prefix_or_names_the_line(tmp_path):
    text = csv_text(HEADER, ROWS)
    whole = [(5000, 1.5), (10000, 2.5), (15000, -3.0)]
    for cut in range(len(text)):
        root = tmp_path / f"cut{cut}"
        make_run(root, text[:cut], marker=False)
        try:
            runs = plot.read_root(str(root))
        except plot.RunFileError as error:
            assert str(error).startswith(f"{root / 'Ant-v4__spp_td3__1' / 'eval.csv'}: line "), (cut, str(error))
            continue
        rows = [] if not runs else list(zip(runs[0].steps.tolist(), runs[0].returns.tolist()))
        assert rows == whole[: len(rows)] and text[:cut].endswith("\n"), (cut, rows)  # only whole lines read


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("", 1, "empty"),
        (csv_text(HEADER, ["5000,abc,0.0,"]), 2, "not a number"),
        (csv_text(HEADER, ["5000,1.0,0.0,", "abc,1.0,0.0,"]), 3, "not a number"),
        (csv_text(HEADER, ["5000,nan,0.0,"]), 2, "not finite"),
        (csv_text(HEADER, ["5000,inf,0.0,"]), 2, "not finite"),
        (csv_text(HEADER, ["5000,1.0,0.0,NaN"]), 2, "not finite"),
        (csv_text("env_step,return_std,success_rate", ["5000,0.0,"]), 1, "no column 'return_mean'"),
        (csv_text("return_mean,return_std", ["1.0,0.0"]), 1, "no column 'env_step'"),
        (csv_text(HEADER + ",return_mean", ["5000,1.0,0.0,,2.0"]), 1, "'return_mean' is named twice"),
        (csv_text(HEADER, ["5000,1.0,0.0"]), 2, "3 fields, the header has 4"),
        (csv_text(HEADER, ["5000,1.0,0.0,,7"]), 2, "5 fields"),
        (csv_text(HEADER, ["5000,1.0,0.0,", "5000,2.0,0.0,"]), 3, "does not follow"),
        (csv_text(HEADER, ["5000,1.0,0.0,", "1000,2.0,0.0,"]), 3, "does not follow"),
        (csv_text(HEADER, ["5000,1\x00,0.0,"]), 2, ""),
        (csv_text(HEADER, ROWS)[:-2], 4, "no line end"),
    ],
    ids=[
        "empty",
        "non-numeric return",
        "non-numeric step",
        "NaN",
        "inf",
        "NaN success",
        "missing return_mean",
        "missing env_step",
        "duplicated column",
        "short row",
        "long row",
        "repeated step",
        "steps back",
        "NUL byte",
        "no line end",
    ],
)
def test_a_malformed_eval_csv_is_one_line_naming_the_file_and_the_line(tmp_path, text, line, words):
    run = make_run(tmp_path, text, marker=False)
    message = refused(tmp_path, str(run / "eval.csv"))
    assert message.startswith(f"{run / 'eval.csv'}: line {line}: ") and words in message, message


def test_a_header_only_eval_csv_is_a_run_with_no_evaluation_yet(tmp_path):
    make_run(tmp_path, HEADER + "\r\n", marker=False)
    assert plot.read_root(str(tmp_path)) == []


# ----------------------------------------------------------------------------- config.json and FINISHED
def test_every_truncation_of_config_json_and_finished_names_the_file_and_line(tmp_path):
    for file in ("config.json", "FINISHED"):
        whole = (make_run(tmp_path / file / "whole", csv_text(HEADER, ROWS)) / file).read_text()
        for cut in range(len(whole.rstrip())):
            run = make_run(tmp_path / file / str(cut), csv_text(HEADER, ROWS))
            (run / file).write_text(whole[:cut])
            message = refused(run.parent, str(run / file))
            assert message.startswith(f"{run / file}: ") and ("line " in message or "has no" in message), message


@pytest.mark.parametrize(
    "file, content, words",
    [
        ("config.json", "[1, 2]", "line 1: a JSON list, not an object"),
        ("config.json", '{"versions": {}}', 'has no "args" object'),
        ("config.json", '{"args": {"seed": 1}}', "args.env is None"),
        ("config.json", '{"args": {"env": "Ant-v4", "seed": "1"}}', "args.seed is '1'"),
        ("config.json", b'{"args": \xff}', "not UTF-8"),
        ("FINISHED", "{}", 'has no "sha256" object'),
        ("FINISHED", '{"sha256": {"eval.csv": "abc"}}', "not a sha256"),
        ("FINISHED", '{"sha256": {"../eval.csv": "' + "0" * 64 + '"}}', "not a file of the run's directory"),
        ("FINISHED", "", "line 1: not JSON"),
    ],
)
def test_a_malformed_config_or_marker_is_one_line_naming_it(tmp_path, file, content, words):
    run = make_run(tmp_path, csv_text(HEADER, ROWS))
    (run / file).write_bytes(content if isinstance(content, bytes) else content.encode())
    assert words in refused(tmp_path, str(run / file))


def test_a_marker_checks_every_file_it_holds_a_digest_of(tmp_path):
    run = make_run(tmp_path, csv_text(HEADER, ROWS))
    (run / "timing.csv").write_text("env_step\r\n")
    marker = json.loads((run / "FINISHED").read_text())
    marker["sha256"]["timing.csv"] = hashlib.sha256(b"something else").hexdigest()
    marker["sha256"]["model.pt"] = "0" * 64  # results/ keeps no model.pt: an absent one is not checked
    (run / "FINISHED").write_text(json.dumps(marker))
    assert "timing.csv: its sha256 is not the one FINISHED records" in refused(tmp_path, str(run / "timing.csv"))
    (run / "timing.csv").unlink()
    assert plot.verify_marker(str(run)) is True
    (run / "eval.csv").unlink()  # what a reader reads must be there
    assert "eval.csv: missing, but FINISHED holds its digest" in refused(tmp_path, str(run / "eval.csv"))


# ----------------------------------------------------------------------------- the readers' command lines
def tampered_copy(tmp_path: Path) -> Path:
    """A copy of a committed grid with one return of one run edited, as a hand might."""
    grid = tmp_path / "grid"
    shutil.copytree(COMMITTED, grid, ignore=shutil.ignore_patterns("*.md", "*.png", "*.pdf"))
    path = grid / RUN / "eval.csv"
    lines = path.read_bytes().split(b"\r\n")
    step, _, rest = lines[2].split(b",", 2)
    lines[2] = b",".join([step, b"999.5", rest])
    path.write_bytes(b"\r\n".join(lines))
    return grid


READERS = {
    "plot.py": ["plot.py", "{grid}", "--out", "{out}", "--bootstrap-reps", "100", "--aggregate-reps", "100"],
    "claims.py": ["benchmarks/claims.py", "{grid}", "--at", "100000"],
    "cost.py": ["benchmarks/cost.py", "{grid}"],
    "benchmark.py": ["benchmark.py", "--suite", "custom", "--envs", "DoggoGoal-v0", "--scripts", "spp_td3"]
    + ["--modes", "spp", "--seeds", "1", "--total-timesteps", "2000", "--out", "{grid}"],
}


def reader(name: str, grid: Path, out: Path, *flags: str) -> subprocess.CompletedProcess:
    argv = [a.format(grid=grid, out=out) for a in READERS[name]]
    return subprocess.run([sys.executable, *argv, *flags], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_every_committed_run_verifies_against_its_marker():
    for root in sorted({p.parent.parent for p in (ROOT / "results").glob("*/*/FINISHED")}):
        for run in plot.read_root(str(root)):
            assert run.verified is True or not (Path(run.path) / "FINISHED").exists(), run.path


@pytest.mark.parametrize("name", sorted(READERS))
def test_every_reader_refuses_a_tampered_committed_run_in_one_line(tmp_path, name):
    grid = tampered_copy(tmp_path)
    before = {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()}
    done = reader(name, grid, tmp_path / "out")
    assert done.returncode != 0 and "Traceback" not in done.stderr
    (line,) = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert f"{grid / RUN / 'eval.csv'}: its sha256 is not the one FINISHED records" in line
    if name == "benchmark.py":  # neither skipped nor rerun: the grid's files as they were, no log line added
        assert "the grid stops here" in line
        assert {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("name", ["plot.py", "claims.py"])
def test_allow_mismatch_reads_a_tampered_run_marked_unverified(tmp_path, name):
    grid = tampered_copy(tmp_path)
    done = reader(name, grid, tmp_path / "out", "--allow-mismatch")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"note: {grid / RUN / 'eval.csv'}: its sha256 is not the one FINISHED records" in done.stderr
    if name == "plot.py":
        assert "| DoggoGoal-v0 | SPP-TD3 | 3 (1 unverified) |" in done.stdout and "- unverified: " in done.stdout
    else:
        assert f"Unverified runs (no FINISHED marker, or read with --allow-mismatch): {grid / RUN}" in done.stdout


@pytest.mark.parametrize("name", ["plot.py", "claims.py", "cost.py"])
def test_a_malformed_eval_csv_is_one_line_from_every_reader(tmp_path, name):
    grid = tmp_path / "grid"
    make_run(grid, csv_text(HEADER, ROWS), name="Ant-v4__spp_td3__1")
    make_run(grid, csv_text(HEADER, ["100,abc,0.0,"]), name="Ant-v4__spp_td3__2")  # its marker holds these bytes
    done = reader(name, grid, tmp_path / "out")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    (line,) = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert f"{grid / 'Ant-v4__spp_td3__2' / 'eval.csv'}: line 2: not a number" in line


def test_a_run_without_a_marker_is_read_and_marked_unverified(tmp_path, capsys):
    make_run(tmp_path, csv_text(HEADER, ROWS), marker=False)
    (run,) = plot.read_root(str(tmp_path))
    assert run.verified is None
    assert (
        f"note: unverified (no FINISHED marker to check them against): {tmp_path / run.path}" in capsys.readouterr().err
    )
