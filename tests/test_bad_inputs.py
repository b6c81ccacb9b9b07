"""Bad input to the three SPP scripts: each of 21 inputs gets one line ("error: ..."), a non-zero exit, no run."""

import os
import subprocess
import sys

import pytest

import spp_ddpg
import spp_sac
import spp_td3

SCRIPTS = {"spp_td3.py": spp_td3, "spp_ddpg.py": spp_ddpg, "spp_sac.py": spp_sac}
HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository root


def run_script(script, *flags, cwd=HERE):
    return subprocess.run(
        [sys.executable, os.path.join(HERE, script), *flags], cwd=cwd, capture_output=True, text=True, timeout=600
    )


# Inputs tried, and the one line each gets. {tmp} is the test's own directory, {file} a regular file in it.
BAD_INPUTS = [
    (["--env", "Antt-v4"], "close ids: Ant-v4"),  # bad env ids
    (["--env", "CartPole-v1"], "needs a flat Box"),
    (["--env", "no_such_module:Thing-v0"], "cannot make env 'no_such_module:Thing-v0'"),
    (["--env="], "cannot make env '': Malformed environment ID"),
    (["--total-timesteps", "-5"], "--total-timesteps must be positive"),  # bad numbers
    (["--total-timesteps", "abc"], "Error parsing --total-timesteps: invalid literal for int()"),
    (["--seed", "1.5"], "Error parsing --seed"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be positive"),
    (["--tau", "nan"], "--tau must be > 0, got nan"),
    (["--buffer-size", "100", "--random-samples", "200"], "smaller than the random phase"),
    (["--batch-size", "500", "--random-samples", "200", "--total-timesteps", "1000"], "cannot exceed"),
    (["--random-samples", "5000", "--total-timesteps", "1000"], "would never train"),
    (["--learning-rate", "0"], "--learning-rate must be > 0"),
    (["--gamma", "1.5"], "--gamma and --tau must lie in [0, 1]"),
    (["--buffer-mode", "ring"], "invalid choice 'ring' for argument '--buffer-mode'"),
    (["--no-such-flag", "3"], "Unrecognized options: --no-such-flag"),
    (["--env", "InvertedPendulum-v5", "--run-dir", "{file}/run"], "cannot write the run directory"),  # bad paths
    (["--env", "InvertedPendulum-v5", "--run-dir", "/proc/spp-run"], "cannot write the run directory /proc/spp-run"),
    (["--resume", "{tmp}/no-such-run"], "no such run directory"),
    (["--resume", "{tmp}"], "no run there (it has no config.json)"),
    (["--resume"], "Missing value for argument '--resume'"),
]


@pytest.mark.parametrize("flags, message", BAD_INPUTS, ids=[" ".join(f) for f, _ in BAD_INPUTS])
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_bad_input_gets_one_line_and_a_nonzero_exit(tmp_path, script, flags, message):
    (tmp_path / "file").write_text("")
    flags = [f.format(tmp=tmp_path, file=tmp_path / "file") for f in flags]
    common = ["--quiet"] if flags[0] == "--resume" else ["--run-dir", str(tmp_path / "run"), "--quiet"]
    result = run_script(script, *common, *flags)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode != 0
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run" / "eval.csv").exists()  # refused before any training
