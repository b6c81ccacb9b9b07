"""The portable mode: the same command gives the same bytes on another x86-64 CPU.

tests/data/reference-runs/ holds twelve small runs made on an AMD EPYC (AVX2) and twelve made on an Intel Xeon
(AVX-512, AMX), each under three settings of the kernel variables (its README). --portable must reproduce the
EPYC's `mkl-compatible` runs byte for byte on whatever machine runs this. On the Xeon that shows the most, since
unpinned runs there differ from the EPYC's. On an AVX2 machine that computes like the EPYC unpinned, it shows less.
The four reference runs took 36-59 s each here beside other work (load 2.4), 3 min 8 s in all. They skip where the
mode cannot hold (not x86-64 with AVX2, other package versions than the reference's), and under CI=true they fail.
"""

import dataclasses
import hashlib
import json
import os
import platform
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

import harness
import spp_ddpg
import spp_sac
import spp_td3

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "tests" / "data" / "reference-runs"
SCRIPTS = [s for s in ("spp_td3.py", "spp_ddpg.py", "spp_sac.py", "d3g.py", "hiro.py") if (ROOT / s).exists()]
RUNS = {
    "spp_td3": ["spp_td3.py"],
    "td3": ["spp_td3.py", "--vanilla"],
    "spp_sac": ["spp_sac.py"],
    "spp_ddpg": ["spp_ddpg.py"],
}
COMMAND = "--env Hopper-v4 --total-timesteps 3000 --random-samples 1000 --eval-every 1000 --eval-episodes 2 --quiet"
REFERENCE_VERSIONS = {"torch": "2.13.0+cpu", "numpy": "2.4.6", "mujoco": "4.0.1", "gymnasium": "1.4.0"}


def clean_env(**extra) -> dict:
    """This process's environment without the variables the mode pins: what a user's shell has, by default."""
    env = {k: v for k, v in os.environ.items() if k not in harness.PORTABLE_SETTINGS and k != "SPP_KILL_AT_STEP"}
    return {**env, "OMP_NUM_THREADS": "1", **extra}


def script_run(*argv, env=None, expect=0):
    done = subprocess.run(
        [sys.executable, *argv], cwd=ROOT, env=env or clean_env(), capture_output=True, text=True, timeout=900
    )
    assert done.returncode == expect, done.stderr[-2000:]
    return done


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cannot_hold() -> str:
    """Why the mode's promise does not cover this machine, or ''."""
    flags = open("/proc/cpuinfo").read().split() if os.path.exists("/proc/cpuinfo") else []
    if platform.machine() not in ("x86_64", "AMD64") or "avx2" not in flags or "fma" not in flags:
        return f"the portable mode pins x86-64 AVX2 kernels; this is a {platform.machine()} without them"
    have = {"torch": torch.__version__, "numpy": np.__version__, "mujoco": mujoco.__version__}
    have["gymnasium"] = gym.__version__
    other = {k: v for k, v in have.items() if v != REFERENCE_VERSIONS[k]}
    if other:
        return f"the references were made with {REFERENCE_VERSIONS}; this venv has {other}"
    return ""


# ----------------------------------------------------------------------------- the cross-machine reference
@pytest.mark.parametrize("name", sorted(RUNS))
@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_the_portable_mode_reproduces_the_epyc_reference_byte_for_byte(tmp_path, name):
    reason = cannot_hold()
    if reason:
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    script, *flags = RUNS[name]
    # nothing set in the environment: --portable sets the variables itself
    script_run(script, *flags, *COMMAND.split(), "--seed", "11", "--portable", "--run-dir", str(tmp_path / name))
    expected = REFERENCE / "amd-epyc-avx2" / "mkl-compatible" / name
    assert (tmp_path / name / "eval.csv").read_bytes() == (expected / "eval.csv").read_bytes(), f"{name}: eval.csv"
    assert sha256(tmp_path / name / "model.pt") == (expected / "model.pt.sha256").read_text().strip(), name
    config = json.loads((tmp_path / name / "config.json").read_text())
    assert config["machine"]["portable"] and config["machine"]["torch_cpu_capability"] == "AVX2"


def test_the_references_agree_where_the_mode_pins_and_differ_where_it_does_not():
    """The data's own finding: the portable settings give one result on both CPUs, the others do not."""
    for name in RUNS:
        here, there = (REFERENCE / machine for machine in ("xeon-avx512", "amd-epyc-avx2"))
        same = {
            setting: (here / setting / name / "eval.csv").read_bytes()
            == (there / setting / name / "eval.csv").read_bytes()
            and (here / setting / name / "model.pt.sha256").read_text()
            == (there / setting / name / "model.pt.sha256").read_text()
            for setting in ("unpinned", "mkl-compatible", "mkl-avx2")
        }
        assert same == {"unpinned": False, "mkl-compatible": True, "mkl-avx2": False}, name
        args = json.loads((there / "mkl-compatible" / name / "config.json").read_text())["args"]
        assert args["seed"] == 11 and args["total_timesteps"] == 3000 and args["env"] == "Hopper-v4"
    recorded = json.loads((REFERENCE / "xeon-avx512" / "mkl-compatible" / "machine.json").read_text())
    assert recorded["kernel_settings"] == harness.PORTABLE_SETTINGS and recorded["portable"]


# ----------------------------------------------------------------------------- the mode's switch and its record
def test_every_script_sets_the_portable_mode_first_in_its_main_block():
    """The mode lives in harness.py; each script's `__main__` block calls it before it parses anything."""
    for script in SCRIPTS:
        text = (ROOT / script).read_text()
        main = text[text.rindex('\nif __name__ == "__main__":') :].splitlines()
        assert main[2].strip().startswith("harness.portable_mode(sys.argv[1:])"), f"{script}: {main[2]!r}"


def test_the_switch_and_a_resume_choose_the_settings(tmp_path):
    pins = harness.PORTABLE_SETTINGS
    assert harness.kernel_settings([]) == {} and harness.kernel_settings(["--no-portable"]) == {}
    assert harness.kernel_settings(["--env", "Ant-v4", "--portable"]) == pins
    assert harness.kernel_settings(["--portable", "--no-portable"]) == {}  # the last one wins, as in tyro
    recorded = {**dict.fromkeys(pins), "MKL_CBWR": "AVX2"}  # an unpinned run started with MKL_CBWR=AVX2 set by hand
    (tmp_path / "config.json").write_text(json.dumps({"args": {}, "machine": {"kernel_settings": recorded}}))
    assert harness.kernel_settings(["--resume", str(tmp_path)]) == recorded
    assert harness.kernel_settings([f"--resume={tmp_path}", "--portable"]) == recorded  # parse_args refuses the flag
    (tmp_path / "config.json").write_text(json.dumps({"args": {}}))  # from before the record: nothing was pinned
    assert harness.kernel_settings(["--resume", str(tmp_path)]) == {}


TINY = ["--env", "conftest:KillablePendulum-v0", "--total-timesteps", "600", "--random-samples", "200"]
TINY += ["--eval-every", "200", "--eval-episodes", "1", "--batch-size", "32", "--gradient-steps", "5", "--quiet"]
TINY += ["--checkpoint-every", "200", "--cm-update-batches", "5", "--cm-batch-size", "32"]


@pytest.mark.slow  # a long identity or reference run: not in the quick tier
def test_a_resume_keeps_the_mode_its_run_started_with(tmp_path):
    """A --portable run killed and resumed with no flag stays portable: its bytes are the uninterrupted portable
    run's (an unpinned resume would part from them at its first update, here and on the EPYC alike)."""
    alone, killed = tmp_path / "alone", tmp_path / "killed"
    script_run("spp_td3.py", *TINY, "--portable", "--run-dir", str(alone))
    kill = clean_env(SPP_KILL_AT_STEP="430")  # conftest.SelfKilling: SIGKILL in env step 430, after the checkpoint
    script_run("spp_td3.py", *TINY, "--portable", "--run-dir", str(killed), env=kill, expect=-signal.SIGKILL)
    script_run("spp_td3.py", "--resume", str(killed))
    for name in ("eval.csv", "model.pt"):
        assert (killed / name).read_bytes() == (alone / name).read_bytes(), name
    machine = json.loads((killed / "config.json").read_text())["machine"]
    assert machine["portable"] and machine["kernel_settings"] == harness.PORTABLE_SETTINGS
    assert machine["torch_cpu_capability"] == "AVX2"
    refused = script_run("spp_td3.py", "--resume", str(killed), "--no-portable", expect=2)
    assert refused.stderr.count("\n") == 1 and "--portable (run: True, given: False)" in refused.stderr


def machine_of(**changes) -> dict:
    return {**harness.machine(), **changes}


@pytest.mark.parametrize(
    "then, versions, said",
    [
        ({}, {}, None),
        ({"cpu": "AMD EPYC 7763", "portable": True}, {}, "the run is portable, so its bytes can still equal"),
        ({"cpu": "AMD EPYC 7763", "portable": False}, {}, "the run is not portable (no --portable), so its bytes may"),
        ({"portable": True}, {"torch": "2.12.0+cpu"}, "with other packages (torch 2.12.0+cpu -> "),
    ],
    ids=["same machine", "portable elsewhere", "unpinned elsewhere", "other torch"],
)
def test_a_resume_on_another_machine_says_in_one_line_whether_its_bytes_can_equal(
    tmp_path, capsys, then, versions, said
):
    config = {"args": {}, "machine": machine_of(**then), "versions": {**harness.versions(), **versions}}
    (tmp_path / "config.json").write_text(json.dumps(config))
    harness.note_machine_change(str(tmp_path))
    err = capsys.readouterr().err
    if said is None:
        assert err == ""
    else:
        assert err.count("\n") == 1 and err.startswith("note: this resume runs on ") and said in err


@pytest.mark.parametrize("module", [spp_td3, spp_ddpg, spp_sac], ids=lambda m: m.__name__)
def test_config_json_records_the_machine(module):
    machine = harness.machine()
    assert machine["cpu"] and machine["blas"] == "mkl" and machine["torch_cpu_capability"]
    assert any("Math Kernel Library" in line for line in machine["blas_libraries"])
    if platform.machine() == "x86_64":
        assert "sse2" in machine["cpu_flags"].split()
    assert set(machine["kernel_settings"]) == set(harness.PORTABLE_SETTINGS)


def test_portable_in_process_is_refused_where_the_settings_in_force_are_not_the_modes(tmp_path, monkeypatch, capsys):
    """The pins are set only where the script runs as __main__: an importer's train() computes with the settings it
    loaded torch under, so --portable, and a resume of a run recorded under other settings, are refused there."""
    pins, unpinned = harness.PORTABLE_SETTINGS, dict.fromkeys(harness.PORTABLE_SETTINGS)
    monkeypatch.setattr(harness, "KERNEL_SETTINGS", unpinned)  # as a plain shell has them
    for argv, said in [
        ([*TINY, "--portable"], "--portable: this process computes with the kernel settings"),
        (["--resume", str(tmp_path)], "the run computed with the kernel settings"),
    ]:
        config = {"args": dataclasses.asdict(spp_td3.parse_args([*TINY, "--portable", "--no-portable"]))}
        config["args"]["portable"] = True
        (tmp_path / "config.json").write_text(json.dumps({**config, "machine": {"kernel_settings": pins}}))
        with pytest.raises(SystemExit) as refused:
            spp_td3.parse_args(argv)
        err = capsys.readouterr().err
        assert refused.value.code == 2 and err.count("\n") == 1 and said in err, err
        monkeypatch.setattr(harness, "KERNEL_SETTINGS", dict(pins))  # the settings the mode pins, set by hand
        assert spp_td3.parse_args(argv).portable
        monkeypatch.setattr(harness, "KERNEL_SETTINGS", unpinned)
    # an unpinned run resumed by a pinned process would part from its bytes as well
    config["args"]["portable"] = False
    (tmp_path / "config.json").write_text(json.dumps({**config, "machine": {"kernel_settings": unpinned}}))
    assert not spp_td3.parse_args(["--resume", str(tmp_path)]).portable
    monkeypatch.setattr(harness, "KERNEL_SETTINGS", dict(pins))
    with pytest.raises(SystemExit):
        spp_td3.parse_args(["--resume", str(tmp_path)])
    assert "the run computed with the kernel settings" in capsys.readouterr().err


def test_a_recorded_setting_that_is_no_string_is_one_line_not_a_traceback(tmp_path):
    config = {"args": dataclasses.asdict(spp_td3.parse_args(TINY))}
    settings = {**dict.fromkeys(harness.PORTABLE_SETTINGS), "MKL_CBWR": 1}
    (tmp_path / "config.json").write_text(json.dumps({**config, "machine": {"kernel_settings": settings}}))
    assert harness.kernel_settings(["--resume", str(tmp_path)]) == {}  # nothing set from it
    refused = script_run("spp_td3.py", "--resume", str(tmp_path), expect=2)
    assert refused.stderr.count("\n") == 1, refused.stderr
    assert "config.json's machine.kernel_settings.MKL_CBWR is 1, not a string or null" in refused.stderr
