"""The research use: copy a script out of the repository and change it (docs/modify.md). Each of the doc's diffs is
applied to a copy outside the repository and run; a flag added to a copy where it is declared and used is refused
with --vanilla and off in the shadow's plain agents, with nothing else naming it; --target-dims."""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys

import pytest
import torch

import harness
from test_smoke import HERE, TINY, run_script

DOC = os.path.join(HERE, "docs", "modify.md")
SHORT = ["--env", "InvertedPendulum-v5", *TINY["spp_td3.py"], "--quiet"]
VALUES = {"cm_huber_delta": "0.1", "max_lambda": "0.02"}  # a value for each of the doc's new flags


def diffs() -> list[str]:
    with open(DOC, encoding="utf-8") as f:
        return re.findall(r"^```diff\n(.*?)^```$", f.read(), re.S | re.M)


def copy_of(tmp_path, name="my_spp_td3.py"):
    folder = tmp_path / "elsewhere"
    folder.mkdir(exist_ok=True)
    shutil.copy(os.path.join(HERE, "spp_td3.py"), folder / "spp_td3.py")
    return folder


def run_copy(folder, script, *flags):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [sys.executable, str(folder / script), *flags], cwd=folder, env=env, capture_output=True, text=True
    )


def test_the_doc_has_two_changes_each_under_20_lines():
    found = diffs()
    assert len(found) == 2
    for diff in found:
        changed = [line for line in diff.splitlines() if line[:1] in "+-" and not line.startswith(("+++", "---"))]
        assert 0 < len(changed) < 20, changed


@pytest.mark.parametrize("index", [0, 1])
def test_each_change_of_the_doc_applies_to_a_copy_outside_the_repository_and_runs(tmp_path, index):
    folder = copy_of(tmp_path)
    patch = tmp_path / "change.diff"
    patch.write_text(diffs()[index])
    applied = subprocess.run(["git", "apply", str(patch)], cwd=folder, capture_output=True, text=True)
    assert applied.returncode == 0, f"docs/modify.md's change {index + 1} no longer applies: {applied.stderr}"
    added = re.findall(r"^\+    (\w+): Annotated\[", diffs()[index], re.M)
    assert len(added) == 1 and added[0] in VALUES, added
    flag, value = "--" + added[0].replace("_", "-"), VALUES[added[0]]
    done = run_copy(folder, "spp_td3.py", *SHORT, flag, value, "--run-dir", str(tmp_path / "run"))
    assert done.returncode == 0, done.stderr[-2000:]
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["args"][added[0]] == float(value)
    assert len((tmp_path / "run" / "eval.csv").read_text().splitlines()) == 4  # 600 steps, three evaluations
    refused = run_copy(folder, "spp_td3.py", *SHORT, "--vanilla", flag, value)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and flag in refused.stderr, refused.stderr


def load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and typing.get_type_hints look the module up by name
    spec.loader.exec_module(module)
    return module


def test_a_flag_declared_spp_only_where_it_is_declared_and_used_is_refused_by_vanilla_and_off_in_the_shadow(
    tmp_path,
):
    folder = copy_of(tmp_path)
    path = folder / "spp_td3.py"
    text = path.read_text()
    declared = text.replace(
        "    # --- ablations of App. E.1",
        '    my_switch: Annotated[bool, harness.SPP_ONLY] = False\n    """a research switch"""\n\n'
        "    # --- ablations of App. E.1",
        1,
    )
    used = declared.replace(  # its one use: the agent keeps what it was given
        (line := "        self.args, self.vanilla, self.device = args, args.vanilla, device\n"),
        line + "        self.switched = args.my_switch\n",
        1,
    )
    assert declared != text and used != declared, "spp_td3.py moved the lines this test edits"
    path.write_text(used)
    refused = run_copy(folder, "spp_td3.py", *SHORT, "--vanilla", "--my-switch")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "--my-switch" in refused.stderr
    module = load(path, "copied_spp_td3_switch")
    try:
        args = module.parse_args([*SHORT, "--shadow", "--my-switch", "--run-dir", str(tmp_path / "s")])
        module.validate(args)
        learners, _ = module.make_learners(args, torch.device("cpu"))
        assert [learner.agent.switched for learner in learners] == [True, False, False]
        assert [learner.agent.args.my_switch for learner in learners] == [True, False, False]
    finally:
        del sys.modules["copied_spp_td3_switch"]


def test_target_dims_plans_the_dims_given_in_one_spelling_and_a_resume_keeps_them(tmp_path):
    run_dir = tmp_path / "run"
    done = run_script("spp_td3.py", *SHORT, "--target-dims", "0, 2-3", "--run-dir", str(run_dir))
    assert done.returncode == 0, done.stderr
    config = json.loads((run_dir / "config.json").read_text())
    assert config["args"]["target_dims"] == "0,2,3" and config["target_dims"] == [0, 2, 3]
    assert torch.load(run_dir / "model.pt", weights_only=True)["target_dims"] == [0, 2, 3]
    same = run_script("spp_td3.py", "--resume", str(run_dir), "--target-dims", "0,2,3")  # finished: nothing to do
    assert same.returncode == 0 and "nothing to resume" in same.stdout, same.stderr
    changed = run_script("spp_td3.py", "--resume", str(run_dir), "--target-dims", "0,1")
    assert changed.returncode == 2 and changed.stderr.count("\n") == 1 and "--target-dims" in changed.stderr
    shown = run_script("spp_td3.py", "--env", "CarPush-v1", "--target-dims", "0-3", "--dry-run")
    assert json.loads(shown.stdout)["planned_dims"] == [0, 1, 2, 3]
    own = run_script("spp_td3.py", "--env", "CarPush-v1", "--dry-run")  # the env's own 47 dims
    assert json.loads(own.stdout)["planned_dims"] == list(range(3, 50))
    for bad, said in [("0,0", "twice"), ("5", "InvertedPendulum-v5 has 4 observation dims"), ("x", "not an index")]:
        refused = run_script("spp_td3.py", *SHORT, "--target-dims", bad)
        assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and said in refused.stderr, refused.stderr
    assert harness.parse_dims("--x", "3, 0-1") == [3, 0, 1]
