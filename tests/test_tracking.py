"""Issue 19: --track (wandb, offline here), --env-kwargs, --dry-run and the tables' defaults in --help."""

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ["spp_td3.py", "spp_sac.py", "spp_ddpg.py"]
TINY = [
    "--total-timesteps",
    "600",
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
    "5",
    "--quiet",
]


def run(script, *flags, kill_at=None, expect=0):
    env = dict(os.environ, OMP_NUM_THREADS="1", WANDB_MODE="offline", WANDB_SILENT="true")
    env.pop("SPP_KILL_AT_STEP", None)
    if kill_at is not None:
        env["SPP_KILL_AT_STEP"] = str(kill_at)
    done = subprocess.run(
        [sys.executable, str(ROOT / script), *flags], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == expect, done.stderr[-2000:]
    return done


def wandb_records(run_dir):
    """The records of each offline wandb run in run_dir/wandb/, in the order written: {dir name: [Record]}.

    The .wandb file is a LevelDB-style log (a 7-byte header, then 32 KiB blocks of chunks, each with a 7-byte
    header: CRC, length, type 1 full / 2 first / 3 middle / 4 last) of wandb's protobuf Records."""
    from wandb.proto import wandb_internal_pb2 as pb

    runs = {}
    for path in sorted((run_dir / "wandb").glob("offline-run-*/run-*.wandb")):
        data, records, parts, pos = path.read_bytes(), [], b"", 7
        assert data[:4] == b":W&B"
        while pos + 7 <= len(data):
            left = 32768 - pos % 32768
            if left < 7:
                pos += left
                continue
            _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
            if length == 0 and kind == 0:  # the block's zero padding
                pos += left
                continue
            parts, pos = parts + data[pos + 7 : pos + 7 + length], pos + 7 + length
            if kind in (1, 4):
                record = pb.Record()
                record.ParseFromString(parts)
                records.append(record)
                parts = b""
        runs[path.parent.name] = records
    return runs


def config_of(records):
    (run_record,) = [r.run for r in records if r.WhichOneof("record_type") == "run"]
    return {item.key: json.loads(item.value_json) for item in run_record.config.update}


def history_of(records):
    rows = []
    for r in records:
        if r.WhichOneof("record_type") == "history":
            rows.append({"/".join(item.nested_key) or item.key: json.loads(item.value_json) for item in r.history.item})
    return rows


def summary_of(records):
    summary = {}
    for r in records:
        if r.WhichOneof("record_type") == "summary":
            for item in r.summary.update:
                summary["/".join(item.nested_key) or item.key] = json.loads(item.value_json)
    return summary


def last_eval(run_dir):
    return float((run_dir / "eval.csv").read_text().splitlines()[-1].split(",")[1])


@pytest.mark.parametrize("script", SCRIPTS)
def test_track_records_the_resolved_config_and_every_eval_row(tmp_path, script):
    pytest.importorskip("wandb")
    d = tmp_path / "run"
    run(script, "--env", "Pendulum-v1", *TINY, "--run-dir", str(d), "--track")
    (records,) = wandb_records(d).values()
    config, saved = config_of(records), json.loads((d / "config.json").read_text())
    for name, value in saved["args"].items():  # the resolved Args: presets filled in, none left None by them
        assert config[name] == value, name
    assert config["learning_rate"] is not None and config["random_samples"] == 200
    assert config["versions"] == saved["versions"] and config["obs_dim"] == 3
    rows = [r for r in history_of(records) if "eval/return_mean" in r]
    csv_rows = [line.split(",") for line in (d / "eval.csv").read_text().splitlines()[1:]]
    assert [(r["_step"], r["eval/return_mean"]) for r in rows] == [(int(s), float(m)) for s, m, *_ in csv_rows]
    assert summary_of(records)["eval/return_mean"] == last_eval(d)
    assert (d / "wandb_id").read_text() in next(iter(wandb_records(d)))


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_tracking_changes_nothing_the_run_computes_and_a_resume_goes_on_in_the_same_wandb_run(tmp_path):
    pytest.importorskip("wandb")
    plain, tracked = tmp_path / "plain", tmp_path / "tracked"
    flags = ["--env", "Pendulum-v1", *TINY, "--checkpoint-every", "300"]
    run("spp_td3.py", *flags, "--run-dir", str(plain))
    env = dict(os.environ, OMP_NUM_THREADS="1", WANDB_MODE="offline", WANDB_SILENT="true")
    process = subprocess.Popen(
        [sys.executable, str(ROOT / "spp_td3.py"), *flags, "--run-dir", str(tracked), "--track"],
        cwd=ROOT,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 300
    while len((tracked / "eval.csv").read_text().splitlines() if (tracked / "eval.csv").exists() else []) < 2:
        assert process.poll() is None and time.time() < deadline, "the run ended before the signal"
        time.sleep(0.02)
    process.send_signal(signal.SIGTERM)  # a preemption: the run checkpoints, wandb finishes its part
    _, err = process.communicate(timeout=300)
    assert process.returncode == 128 + signal.SIGTERM, err
    stopped_at = [int(line.split(",")[0]) for line in (tracked / "eval.csv").read_text().splitlines()[1:]]
    run("spp_td3.py", "--resume", str(tracked))
    assert (tracked / "eval.csv").read_bytes() == (plain / "eval.csv").read_bytes()
    assert (tracked / "model.pt").read_bytes() == (plain / "model.pt").read_bytes()
    runs = wandb_records(tracked)
    run_id = (tracked / "wandb_id").read_text()
    assert len(runs) == 2 and all(name.endswith(f"-{run_id}") for name in runs)  # one wandb run, started twice
    first, second = ([r["_step"] for r in history_of(records) if "eval/return_mean" in r] for records in runs.values())
    assert first == stopped_at and first[-1] < 600 and second[-1] == 600
    assert sorted(set(first + second)) == [200, 400, 600]
    assert summary_of(runs[list(runs)[1]])["eval/return_mean"] == last_eval(tracked)


def test_env_kwargs_change_the_env_and_a_resumed_run_keeps_them(tmp_path):
    kwargs = '{"exclude_current_positions_from_observation": false}'  # Hopper: 12 dims instead of 11
    flags = ["--env", "conftest:KillableHopper-v4", *TINY, "--env-kwargs", kwargs, "--checkpoint-every", "300"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    run("spp_td3.py", *flags, "--run-dir", str(whole))
    config = json.loads((whole / "config.json").read_text())
    assert config["obs_dim"] == 12 and config["args"]["env_kwargs"] == kwargs
    run("spp_td3.py", *flags, "--run-dir", str(killed), kill_at=450, expect=-signal.SIGKILL)
    run("spp_td3.py", "--resume", str(killed))  # no --env-kwargs: the run's config has them
    assert (killed / "eval.csv").read_bytes() == (whole / "eval.csv").read_bytes()
    assert (killed / "model.pt").read_bytes() == (whole / "model.pt").read_bytes()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ('{"use_contact_forces": tru}', "--env-kwargs '{\"use_contact_forces\": tru}' is not JSON"),
        ("[1, 2]", "is not a JSON object"),
        ('{"no_such_kwarg": 1}', "env 'Ant-v4' does not take the keyword argument 'no_such_kwarg'"),
    ],
)
def test_bad_env_kwargs_are_one_line_and_nothing_is_written(tmp_path, kwargs, message):
    done = run("spp_td3.py", "--env", "Ant-v4", "--env-kwargs", kwargs, "--run-dir", str(tmp_path / "r"), expect=2)
    lines = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in done.stderr
    assert not (tmp_path / "r").exists()


def test_ant_with_contact_forces_by_env_kwargs_observes_111_dims(tmp_path):
    done = run("spp_td3.py", "--env", "Ant-v4", "--env-kwargs", '{"use_contact_forces": true}', "--dry-run", "--quiet")
    assert json.loads(done.stdout)["env_kwargs"] == '{"use_contact_forces": true}'
    import gymnasium as gym

    import harness

    env = harness.make_env("Ant-v4", env_kwargs='{"use_contact_forces": true}')
    assert env.observation_space.shape == (111,) and harness.make_env("Ant-v4").observation_space.shape == (27,)
    assert isinstance(env, gym.Env)


@pytest.mark.parametrize(
    "script, env, learning_rate", [("spp_td3.py", "DoggoGoal-v0", 2e-4), ("spp_sac.py", "Ant-v4", 1e-3)]
)
def test_dry_run_prints_the_resolved_config_and_writes_nothing(tmp_path, script, env, learning_rate):
    done = run(script, "--env", env, "--dry-run", "--run-dir", str(tmp_path / "r"))
    config = json.loads(done.stdout)
    assert config["learning_rate"] == learning_rate and config["buffer_size"] is not None
    assert config["consistency_dims"] == "varying"  # the paper protocol's switch, filled in
    assert not (tmp_path / "r").exists()


def wide_help(script):
    """the script's --help at a terminal of 1000 columns, where each flag's text fits on one line"""
    wide = dict(os.environ, COLUMNS="1000")
    return subprocess.run([sys.executable, str(ROOT / script), "--help"], cwd=ROOT, env=wide, capture_output=True,
                          text=True, timeout=120)  # fmt: skip


@pytest.mark.parametrize(
    "script, shown",
    [
        ("spp_td3.py", "(default: Table 3 0.0001, Table 4 0.0002, Table 5 0.0001; --protocol authors: safety vanilla"),
        ("spp_sac.py", "(default: Table 6 0.001"),
        ("spp_ddpg.py", "(default: Table 2 0.0005"),
    ],
)
def test_help_shows_the_tables_values_as_a_preset_fields_default(script, shown):
    done = wide_help(script)
    text = " ".join(done.stdout.replace("\u2502", " ").split())  # the help without its box, on one line
    for flag in ["--learning-rate", "--random-samples", "--buffer-size", "--consistency-threshold", "--cm-arch"]:
        after = text[text.index(f"{flag} ") :]
        default = after[after.index("(default:") :]
        assert not default.startswith("(default: None)"), (flag, default[:80])
        if flag == "--learning-rate":
            assert default.startswith(shown), default[:120]


@pytest.mark.parametrize("script", ["spp_td3.py", "spp_sac.py", "spp_ddpg.py", "hiro.py", "d3g.py", "benchmark.py"])
def test_help_gives_each_flags_text_whole_once(script):
    # one line per flag's text at a wide terminal: a docstring's wrapped lines joined (tyro alone broke them at every
    # indented line), no --no-no- twin of a no_* flag, the default said once
    done = wide_help(script)
    box = [line.strip("\u2502").rstrip() for line in done.stdout.splitlines() if line.startswith("\u2502")]
    flags = [i for i, line in enumerate(box) if line.lstrip().startswith("-")]
    for i, j in zip(flags, flags[1:] + [len(box)]):
        assert j - i <= 2, box[i:j]  # the flag, then (where it does not fit beside it) its text: one line
    assert "--no-no-" not in done.stdout and ("--no-consistency" in done.stdout) == script.startswith("spp_")
    assert not any(line.count("(default:") > 1 for line in box)
