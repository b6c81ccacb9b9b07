"""The scripts stay standalone (a reader needs one file), so their harness is written out five times: this holds
the copies to each other. The harness is the block from the `# ====` banner to `if __name__`; the copies may differ
only in the agent's class name and the algorithm's name and number (d3g.py's agent and algorithm are both "D3G",
hiro.py's both "HIRO")."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ["spp_ddpg.py", "spp_td3.py", "spp_sac.py", "d3g.py", "hiro.py"]
ONE_NAME = ("d3g.py", "hiro.py")  # the agent and the algorithm share a name


def harness(script: str) -> str:
    text = (ROOT / script).read_text()
    # the last `if __name__`: the portable mode's, before the banner, would make every block empty
    start, end = text.index("\n# ====="), text.rindex('\nif __name__ == "__main__":')
    assert end > start, f"{script}: no `if __name__` after the harness banner"
    block = text[start:end]
    block = re.sub(r"\bSPP(TD3|DDPG|SAC)\b", "AGENT", block)
    block = re.sub(r"\bAlg\. [123]\b", "Alg. N", block)
    block = re.sub(r"\b(TD3|DDPG|SAC)\b", "ALGO", block)
    if script in ONE_NAME:  # one name for both
        block = re.sub(r"\b(D3G|HIRO)\b", "AGENT", block)
    return block


def merged(block: str) -> str:
    """A block with the agent's and the algorithm's names as one, as d3g.py and hiro.py have them."""
    return block.replace("ALGO", "AGENT")


@pytest.mark.parametrize("script", ["spp_ddpg.py", "spp_sac.py", "d3g.py", "hiro.py"])
def test_the_harness_blocks_are_the_same_in_all_scripts(script):
    reference, other = harness("spp_td3.py"), harness(script)
    if script in ONE_NAME:
        reference, other = merged(reference), merged(other)
    reference, other = reference.splitlines(), other.splitlines()
    differing = [(i + 1, a, b) for i, (a, b) in enumerate(zip(reference, other)) if a != b]
    assert len(reference) == len(other) and not differing, (
        f"{script}'s harness differs from spp_td3.py's (first: {differing[:1]}, lengths {len(other)} vs "
        f"{len(reference)}): make the change in all three"
    )


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_algorithm_comes_before_the_harness(script):
    """Every top-level definition after the banner is harness: the algorithm's names all come before it."""
    text = (ROOT / script).read_text()
    banner = text[: text.index("\n# =====")].count("\n") + 1
    tree = ast.parse(text)
    after = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and n.lineno > banner}
    for name in [
        "Args",
        "resolve_args",
        "validate",
        "Actor",
        "ControlModel",
        "ReplayBuffer",
        "TargetNormalizer",
        "update_block",
        "train",
    ]:
        assert name not in after, f"{script}: {name} is in the harness block"
    for name in ["parse_args", "make_env", "EpisodeRecorder", "evaluate", "RunLog", "Checkpoints", "StopRequests"]:
        assert name in after, f"{script}: {name} is not in the harness block"
