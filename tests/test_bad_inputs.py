"""Bad input to the three SPP scripts: each of 21 inputs gets one line ("error: ..."), a non-zero exit, no run.

Each case runs the script as `__main__` in a process of its own, forked from a server that has imported what the
scripts import (torch, gymnasium, envs, ...) once: the 63 cases then cost a fork each, not an interpreter and a torch
import each (2-3 s apiece, 180 s in all before issue 42). The child's stdout and stderr are files, its exit code is
the process's, an uncaught exception prints its traceback as the interpreter would, and its atexit handlers run.
What a fork cannot show, the output of a fresh interpreter's imports (a warning printed as torch or gymnasium
loads), test_smoke.py's bad-input test shows for every script, in a fresh process.
"""

import json
import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository root
SCRIPTS = ["spp_td3.py", "spp_ddpg.py", "spp_sac.py"]

# The server: reads one JSON request a line ({"script", "argv", "cwd", "out", "err"}), forks, runs the script in the
# child as the interpreter would run it, and answers {"code": the child's exit code}.
SERVER = r"""
import atexit, json, os, runpy, sys, traceback
sys.path.insert(0, sys.argv[1])
import spp_ddpg, spp_sac, spp_td3  # everything the scripts import, loaded once
for line in sys.stdin:
    request = json.loads(line)
    sys.stdout.flush(), sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            for fd, path in ((1, request["out"]), (2, request["err"])):
                os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), fd)
            os.chdir(request["cwd"])
            sys.argv = [request["script"], *request["argv"]]
            try:
                runpy.run_path(request["script"], run_name="__main__")
                code = 0
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
                if isinstance(stop.code, str):
                    print(stop.code, file=sys.stderr)
            except BaseException:
                traceback.print_exc()
            atexit._run_exitfuncs()
        finally:
            sys.stdout.flush(), sys.stderr.flush()
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    print(json.dumps({"code": os.waitstatus_to_exitcode(status)}), flush=True)
"""


@pytest.fixture(scope="module")
def run_script():
    server = subprocess.Popen(
        [sys.executable, "-c", SERVER, HERE], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=HERE
    )

    def run(tmp_path, script, *flags):
        out, err = tmp_path / "stdout", tmp_path / "stderr"
        request = {"script": os.path.join(HERE, script), "argv": list(flags), "cwd": HERE}
        server.stdin.write(json.dumps({**request, "out": str(out), "err": str(err)}) + "\n")
        server.stdin.flush()
        answer = server.stdout.readline()
        assert answer, "the fork server died"
        return subprocess.CompletedProcess(flags, json.loads(answer)["code"], out.read_text(), err.read_text())

    yield run
    server.stdin.close()
    server.wait(timeout=60)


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
    (["--random-samples", "5000", "--total-timesteps", "1000"], "never train (a short run: --random-samples 1000"),
    (["--learning-rate", "0"], "--learning-rate must be > 0"),
    (["--gamma", "1.5"], "--gamma must lie in [0, 1], got 1.5"),
    (["--buffer-mode", "ring"], "invalid choice 'ring' for argument '--buffer-mode'"),
    (["--no-such-flag", "3"], "Unrecognized options: --no-such-flag"),
    (["--env", "InvertedPendulum-v5", "--run-dir", "{file}/run"], "cannot write the run directory"),  # bad paths
    (["--env", "InvertedPendulum-v5", "--run-dir", "/proc/spp-run"], "cannot write the run directory /proc/spp-run"),
    (["--resume", "{tmp}/no-such-run"], "no such run directory"),
    (["--resume", "{tmp}"], "no run there (it has no config.json)"),
    (["--resume"], "Missing value for argument '--resume'"),
]


@pytest.mark.parametrize("flags, message", BAD_INPUTS, ids=[" ".join(f) for f, _ in BAD_INPUTS])
@pytest.mark.parametrize("script", SCRIPTS)
def test_bad_input_gets_one_line_and_a_nonzero_exit(run_script, tmp_path, script, flags, message):
    (tmp_path / "file").write_text("")
    flags = [f.format(tmp=tmp_path, file=tmp_path / "file") for f in flags]
    common = ["--quiet"] if flags[0] == "--resume" else ["--run-dir", str(tmp_path / "run"), "--quiet"]
    result = run_script(tmp_path, script, *common, *flags)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode != 0
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "run" / "eval.csv").exists()  # refused before any training
