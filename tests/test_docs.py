"""The docs against the repository (benchmarks/check_docs.py): the check itself, and that it catches what it should.

test_docs_check_passes is the CI check of README.md, docs/ and results/README.md; the others point the checker
at small markdown files in tmp_path (their commands still run from the repository root). The --help of each
script is cached in the process, so the tests after the first reuse it.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

import check_docs  # noqa: E402


def check(capsys, *argv):
    code = check_docs.main(list(argv))
    captured = capsys.readouterr()
    return code, (captured.out + captured.err).strip().splitlines()


def write(tmp_path, text, name="doc.md"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_docs_check_passes(capsys):
    code, lines = check(capsys)
    assert code == 0, "\n".join(lines)
    assert len(lines) == 1 and lines[0].startswith("check_docs:") and "no problems" in lines[0]


def test_broken_flag_fails_the_dry_run(tmp_path, capsys):
    doc = write(
        tmp_path,
        "# Run\n\n```bash\npython spp_td3.py --env Hopper-v5\npython spp_td3.py --env Hopper-v5 --no-such-flag\n"
        "python spp_td3.py --resume RUN_DIR --no-resume-flag\n```\n",  # a placeholder: its flags against --help
    )
    code, lines = check(capsys, doc)
    assert code == 1
    assert len(lines) == 2, lines  # the command without the flag dry-runs fine
    assert lines[0].startswith(f"{doc}:5: python spp_td3.py --env Hopper-v5 --no-such-flag --dry-run failed")
    assert lines[0].endswith("unknown flag --no-such-flag")
    assert lines[1] == (
        f"{doc}:6: python spp_td3.py --resume RUN_DIR --no-resume-flag: "
        "unknown flag --no-resume-flag (spp_td3.py --help does not list it)"
    )


def test_flag_after_double_dash_is_checked_against_the_training_script(tmp_path, capsys):
    # benchmark.py --dry-run prints the grid's commands without parsing what follows --: spp_td3.py's --help does
    doc = write(
        tmp_path,
        "    python benchmark.py --suite custom --envs Hopper-v5 --scripts spp_td3 --seeds 1 -- --random-samples 10\n"
        "    python benchmark.py --suite custom --envs Hopper-v5 --scripts spp_td3 --seeds 1 -- --no-such-flag 3\n",
    )
    code, lines = check(capsys, doc)
    assert code == 1
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{doc}:2: python benchmark.py --suite custom")
    assert lines[0].endswith("unknown flag --no-such-flag after -- (spp_td3.py --help does not list it)")


def test_renamed_flag_of_a_help_only_script_fails(tmp_path, capsys):
    # plot.py has no --dry-run: its --help exits 0 whatever else the line says, so the flags are compared with it;
    # written as README.md does: an indented block, a prompt, an env var, a continuation, && and a comment
    doc = write(
        tmp_path,
        "Plot:\n\n"
        "    $ OMP_NUM_THREADS=1 python plot.py results/fig3-authors-300k --at 100000 \\\n"
        "        --out results --no-such-flag && echo done  # a comment\n"
        "    python plot.py results/fig3-authors-300k --at 100000 200000\n",
    )
    code, lines = check(capsys, doc)
    assert code == 1
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{doc}:3: python plot.py results/fig3-authors-300k --at 100000 --out results")
    assert "unknown flag --no-such-flag (plot.py --help does not list it)" in lines[0]


def test_missing_relative_link_fails(tmp_path, capsys):
    write(tmp_path, "# Other\n\n## The -v1 ids: `capsule` inertia\n", name="other.md")
    doc = write(
        tmp_path,
        "# Title\n\n[ok](other.md#the--v1-ids-capsule-inertia), [self](#title), [web](https://example.org/x)\n"
        "[gone](no/such.md) and [no anchor](other.md#nowhere)\n",
    )
    code, lines = check(capsys, doc)
    assert code == 1
    assert lines == [
        f"{doc}:4: broken link: no/such.md (no/such.md does not exist)",
        f"{doc}:4: broken link: other.md#nowhere (no heading with anchor #nowhere)",
    ]


def test_missing_repository_path_fails(tmp_path, capsys):
    doc = write(
        tmp_path,
        "`spp_td3.py:10`, `tests/`, a run's files (`eval.csv`), `runs/x/eval.csv`, `RUN_DIR/config.json`, `a/b`\n"
        "and `benchmarks/no_such.py`, `spp_td3.py:999999`\n",
    )
    code, lines = check(capsys, doc)
    assert code == 1
    assert len(lines) == 2, lines
    assert lines[0] == f"{doc}:2: no such path in the repository: benchmarks/no_such.py"
    assert lines[1].startswith(f"{doc}:2: spp_td3.py:999999: spp_td3.py has ")


def test_other_repositories_paths_are_skipped(tmp_path, capsys):
    doc = write(
        tmp_path,
        "As safety-gym's `safety_gym/envs/engine.py:434` places them, and rltoolkit's `acm/acm.py`, `buffer/x.py`\n"
        "and `rl.py`; the authors' `train/mujoco/run.py`.\n\nBut the engine `safety_gym/envs/engine.py` is not here.\n",
    )
    code, lines = check(capsys, doc)
    assert code == 1
    assert lines == [f"{doc}:4: no such path in the repository: safety_gym/envs/engine.py"]


def test_missing_doc_is_one_line_and_exit_2(tmp_path, capsys):
    code, lines = check(capsys, str(tmp_path / "none.md"))
    assert code == 2
    assert lines == [f"check_docs.py: error: no such file: {tmp_path / 'none.md'}"]


def test_a_findings_table_that_is_not_the_printed_one_is_a_problem():
    """README.md's findings table is printed by `python benchmarks/claims.py --readme`: a stale one is reported."""
    import claims

    checker = check_docs.Checker(ROOT)
    text = "\n".join(["# Title", "", claims.README_BEGIN, "", "| a stale row |", "", claims.README_END, ""])
    checker.check_findings(check_docs.Doc("README.md", "README.md", text), text)
    assert len(checker.problems) == 1 and "findings table differs" in checker.problems[0][2], checker.problems
    assert checker.problems[0][1] == 5  # the first line that differs: the stale row, where the header belongs
