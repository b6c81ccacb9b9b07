"""The parts of the algorithm that are alike by design in the three SPP scripts stay written out in each (a reader
needs one file, CleanRL style): this holds the copies to each other. A definition may differ only in the agent's
class name, the algorithm's name and number and the script's name. What differs between the algorithms (Args and
its presets, the networks they do not share, the agent, update_block, train) is not compared."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SPP_SCRIPTS = ["spp_td3.py", "spp_sac.py", "spp_ddpg.py"]
# alike in all three: the planned dims and their normaliser (Sec. 4), the CM's schedule, the loop's steps
ALIKE = [
    "mlp",
    "planning_target_dims",
    "TargetNormalizer",
    "train_cm",
    "pretrain_cm",
    "Loop",
    "env_step",
    "make_buffer",
    "end_of_step",
    "act_and_store",
    "renormalize",
    "pretrain",
    "parse_args",
]
# SPP-DDPG and SPP-TD3 share their CM and actor; SPP-SAC's CM is 64-32 (App. D) and its actor a squashed Gaussian
ALIKE_PAIRS = {"ControlModel": ["spp_td3.py", "spp_ddpg.py"], "Actor": ["spp_td3.py", "spp_ddpg.py"]}


def definitions(script: str) -> dict[str, str]:
    text = (ROOT / script).read_text()
    lines = text.splitlines()
    found = {}
    for node in ast.parse(text).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            first = (node.decorator_list[0].lineno if node.decorator_list else node.lineno) - 1
            block = "\n".join(lines[first : node.end_lineno])
            block = re.sub(r"\bSPP(TD3|DDPG|SAC)\b", "AGENT", block)
            block = re.sub(r"\bAlg\. [123]\b", "Alg. N", block)
            block = re.sub(r"\b(TD3|DDPG|SAC)\b", "ALGO", block)
            found[node.name] = re.sub(r"\bspp_(td3|ddpg|sac)\b", "SCRIPT", block)
    return found


def first_difference(a: str, b: str) -> str:
    for i, (x, y) in enumerate(zip(a.splitlines(), b.splitlines())):
        if x != y:
            return f"line {i + 1}: {x.strip()!r} vs {y.strip()!r}"
    return f"lengths {a.count(chr(10)) + 1} vs {b.count(chr(10)) + 1}"


@pytest.mark.parametrize("name", ALIKE + list(ALIKE_PAIRS))
def test_the_copied_parts_are_the_same_in_the_spp_scripts(name):
    scripts = ALIKE_PAIRS.get(name, SPP_SCRIPTS)
    reference = definitions(scripts[0])
    assert name in reference, f"{scripts[0]} has no {name}"
    for script in scripts[1:]:
        other = definitions(script)
        assert name in other, f"{script} has no {name}"
        assert other[name] == reference[name], (
            f"{script}'s {name} differs from {scripts[0]}'s ({first_difference(reference[name], other[name])}): "
            f"make the change in all of {', '.join(scripts)}"
        )


def test_no_script_imports_another_script_or_an_algorithm_module():
    """Shared-nothing: a script's imports are the libraries, the harness and envs/ (the tasks)."""
    allowed = {"harness", "envs"}
    scripts = [*SPP_SCRIPTS, "d3g.py", "hiro.py"]
    for script in scripts:
        tree = ast.parse((ROOT / script).read_text())
        imported = {
            alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names
        } | {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
        local = {p.stem for p in ROOT.glob("*.py")} | {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
        assert not (imported & local) - allowed, f"{script} imports {sorted((imported & local) - allowed)}"
    harness = ast.parse((ROOT / "harness.py").read_text())
    for name in ["Actor", "ControlModel", "TargetNormalizer", "update_block", "train", "validate"]:
        assert name not in {n.name for n in harness.body if hasattr(n, "name")}, f"harness.py defines {name}"
