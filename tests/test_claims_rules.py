"""benchmarks/claims.py's rules for the claim map's rows (issue 31): which claim each pair is judged by, and the
baselines of their own (D3G, HIRO) each judged against SPP-TD3, not mixed up with TD3."""

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fake(root, env, algo, seed, value, vanilla=False):
    d = root / f"{env}__{algo}__{seed}"
    d.mkdir(parents=True)
    args = {"env": env, "seed": seed, "exp_name": algo, "vanilla": vanilla, "eval_every": 5000}
    (d / "config.json").write_text(json.dumps({"args": args}))
    (d / "eval.csv").write_text(f"env_step,return_mean,return_std,success_rate\n5000,5.0,0.0,\n10000,{value},0.0,\n")


def test_each_pair_gets_the_papers_claim_and_rivals_are_their_own_rows(tmp_path):
    for seed, offset in zip((1, 2, 3), (0, 1, 2)):
        fake(tmp_path, "HumanoidZeroContacts-v1", "spp_td3", seed, 100 + offset)
        fake(tmp_path, "HumanoidZeroContacts-v1", "td3", seed, 90 + offset, vanilla=True)
        fake(tmp_path, "HumanoidZeroContacts-v1", "d3g", seed, 10 + offset)
        fake(tmp_path, "AntZeroContacts-v1", "spp_sac", seed, 100 + offset)
        fake(tmp_path, "AntZeroContacts-v1", "sac", seed, 100 - offset, vanilla=True)
        fake(tmp_path, "AntPush-v1", "spp_td3", seed, -300 + offset)
        fake(tmp_path, "AntPush-v1", "hiro", seed, -100 + offset)
    done = subprocess.run(
        [sys.executable, "benchmarks/claims.py", str(tmp_path), "--at", "10000"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    rows = {tuple(line.split(" | ")[:3]): line for line in done.stdout.splitlines() if line.startswith("| ")}
    # Fig. 3e: SPP-TD3 better than TD3 on Humanoid, and than D3G, each its own row
    assert "| holds |" in rows["| HumanoidZeroContacts-v1", "SPP-TD3 vs TD3", "SPP better"]
    assert "| 90.0 [87.7, 92.3] | holds |" in rows["| HumanoidZeroContacts-v1", "SPP-TD3 vs D3G", "SPP better"]
    # Fig. 3c: SAC on par on Ant (2 against a margin of 20)
    assert "| holds |" in rows["| AntZeroContacts-v1", "SPP-SAC vs SAC", "on par"]
    # Fig. 5a: HIRO ahead here, so "SPP better" does not hold (an "on par" rule would have said otherwise)
    assert "| does not hold |" in rows["| AntPush-v1", "SPP-TD3 vs HIRO", "SPP better"]


# ----------------------------------------------------------------------------- the rules of results/README.md's
# "The rules for the claims not yet run", each judged on fake runs with a real FINISHED marker
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
import claims  # noqa: E402

import plot  # noqa: E402


def finished(root, name, env, algo, seed, files, **args):
    """A run directory: config.json, each eval file's rows (env_step, return, success or None), and a FINISHED
    marker with every eval file's sha256, as benchmark.py marks a run."""
    d = root / name
    d.mkdir(parents=True)
    config = {"env": env, "seed": seed, "exp_name": algo, "vanilla": False, "eval_every": 5000, "protocol": "paper"}
    (d / "config.json").write_text(json.dumps({"args": {**config, **args}}))
    digests = {}
    for file, rows in files.items():
        body = "".join(f"{step},{ret},0.0,{'' if ok is None else ok}\n" for step, ret, ok in rows)
        (d / file).write_text("env_step,return_mean,return_std,success_rate\n" + body)
        digests[file] = hashlib.sha256((d / file).read_bytes()).hexdigest()
    (d / "FINISHED").write_text(json.dumps({"sha256": digests}))


def read(root):
    runs = plot.read_root(str(root))
    assert all(run.verified is True for run in runs)
    return runs


def cell(lines, *keys):
    """The columns of the one table row whose first columns are keys."""
    rows = [
        [column.strip() for column in line.strip().strip("|").split("|")] for line in lines if line.startswith("| ")
    ]
    found = [row for row in rows if row[: len(keys)] == list(keys)]
    assert len(found) == 1, (keys, lines)
    return found[0]


@pytest.mark.parametrize(
    "spp, hiro, success, distance",
    [
        ((0.6, 0.8, 0.7), (0.0, 0.1, 0.0), "holds", "holds"),
        ((0.0, 0.1, 0.0), (0.6, 0.8, 0.7), "does not hold", "does not hold"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "cannot tell: neither succeeds", "cannot tell"),
        ((0.0, 0.9, 0.0), (0.1, 0.0, 0.2), "cannot tell", "cannot tell"),
    ],
)
def test_antpush_success_and_distance(tmp_path, spp, hiro, success, distance):
    returns = {"holds": (-100, -300), "does not hold": (-300, -100), "cannot tell": (-200, -200)}[distance]
    for seed, offset in zip((1, 2, 3), (0, 5, 10)):
        for algo, rates, ret in (("spp_td3", spp, returns[0]), ("hiro", hiro, returns[1])):
            rows = [
                (5000, ret, 0.0),
                (10000, ret + offset, rates[seed - 1]),
            ]
            finished(tmp_path, f"AntPush-v1__{algo}__{seed}", "AntPush-v1", algo, seed, {"eval.csv": rows})
    lines = claims.antpush_rows(plot.curves_of(read(tmp_path)), [10000])
    row = cell(lines, "AntPush-v1", "SPP-TD3 vs HIRO", "success: SPP-TD3 superior")
    assert row[8] == success
    assert "not judged" in row[9]
    row = cell(lines, "AntPush-v1", "SPP-TD3 vs HIRO", "distance to the goal: SPP better")
    assert row[8] == distance
    assert "(500 steps)" in row[9]  # AntPush-v1's TimeLimit


def test_antpush_count_is_any_evaluation_up_to_the_frames_and_fisher_one_sided(tmp_path):
    for seed in (1, 2, 3):  # SPP-TD3 succeeds early and then fails: counted, though its rate at 10000 is 0
        finished(tmp_path, f"a{seed}", "AntPush-v0", "spp_td3", seed, {"eval.csv": [(5000, -9, 0.1), (10000, -9, 0.0)]})
        finished(tmp_path, f"b{seed}", "AntPush-v0", "hiro", seed, {"eval.csv": [(5000, -9, 0.0), (10000, -9, 0.0)]})
    row = cell(
        claims.antpush_rows(plot.curves_of(read(tmp_path)), [10000]),
        "AntPush-v0",
        "SPP-TD3 vs HIRO",
        "success: SPP-TD3 superior",
    )
    assert row[8] == "cannot tell: neither succeeds"
    assert "3 of 3, 0 of 3" in row[9] and "p = 0.05," in row[9]  # 3 against 0 of 3: 1 / C(6, 3)
    assert claims.fisher_one_sided(7, 10, 1, 10) < 0.05


def shadow_grid(root, env, shadow, td3, spp):
    for seed in range(len(shadow)):
        files = {
            "eval.csv": [(5000, 0, None), (10000, spp[seed], None)],
            "eval_td3.csv": [(5000, 0, None), (10000, td3[seed], None)],
            "eval_shadow.csv": [(5000, 0, None), (10000, shadow[seed], None)],
        }
        finished(root, f"{env}__spp_td3_shadow__{seed + 1}", env, "spp_td3_shadow", seed + 1, files, shadow=True)


@pytest.mark.parametrize(
    "env, shadow, td3, spp, outperforms, match",
    [
        # paired: seeds far apart, differences steady: the paired interval tells what Welch could not
        ("DoggoGoal-v0", (10, 50, 90), (5, 44, 86), (10.5, 49, 91), "holds", ("matches SPP-TD3", "holds")),
        (
            "DoggoGoal-v0",
            (10, 50, 90),
            (15, 56, 94),
            (30, 70, 110),
            "does not hold",
            ("matches SPP-TD3", "does not hold"),
        ),
        ("DoggoGoal-v0", (10, 50, 90), (5, 60, 85), (10, 70, 60), "cannot tell", ("matches SPP-TD3", "cannot tell")),
        ("DoggoButton-v0", (10, 50, 90), (5, 44, 86), (30, 70, 110), "holds", ("does not match SPP-TD3", "holds")),
        (
            "DoggoButton-v0",
            (10, 50, 90),
            (5, 44, 86),
            (10.5, 49, 91),
            "holds",
            ("does not match SPP-TD3", "does not hold"),
        ),
    ],
)
def test_shadow_paired_by_seed(tmp_path, env, shadow, td3, spp, outperforms, match):
    shadow_grid(tmp_path, env, shadow, td3, spp)
    lines = claims.shadow_rows(read(tmp_path))
    row = cell(lines, env, "shadow vs TD3", "outperforms vanilla TD3")
    assert row[8] == outperforms and row[3].startswith("10,000 (the last; paper schedule")
    assert cell(lines, env, "shadow vs SPP-TD3", match[0])[8] == match[1]


def test_shadow_interval_is_the_paired_one():
    diff, low, high = claims.paired(np.array([10.0, 50, 90]), np.array([5.0, 44, 86]))
    d = np.array([5.0, 6, 4])
    half = stats.t.ppf(0.975, 2) * d.std(ddof=1) / np.sqrt(3)
    assert (diff, low, high) == pytest.approx((5, 5 - half, 5 + half))


@pytest.mark.parametrize(
    "env, variant, ablation, verdict, paper",
    [
        ("DoggoGoal-v0", "lambda_0.1", (60, 61, 62), "helps", "helps"),
        ("DoggoGoal-v0", "lambda_1", (10, 11, 12), "hurts", "hurts"),
        ("Ant-v4", "less_init_samples", (30, 52, 70), "cannot tell", "confirm it only as cannot tell"),
    ],
)
def test_ablations_against_spp_td3_of_the_same_protocol_and_seeds(tmp_path, env, variant, ablation, verdict, paper):
    for seed in (1, 2, 3):
        rows = [(5000, 0, None), (10000, ablation[seed - 1], None)]
        finished(tmp_path, f"{env}__spp_td3_{variant}__{seed}", env, f"spp_td3_{variant}", seed, {"eval.csv": rows})
        rows = [(5000, 0, None), (10000, 49 + seed, None)]
        finished(tmp_path, f"{env}__spp_td3__{seed}", env, "spp_td3", seed, {"eval.csv": rows})
        # not the same protocol, nor a seed of the ablation's: left out of the comparison
        rows = [(5000, 0, None), (10000, 1000, None)]
        finished(tmp_path, f"x{seed}", env, "spp_td3", seed, {"eval.csv": rows}, protocol="authors")
    finished(tmp_path, "y", env, "spp_td3", 9, {"eval.csv": [(5000, 0, None), (10000, 1000, None)]})
    row = cell(claims.ablation_rows(read(tmp_path), [10000]), env, f"{variant} vs SPP-TD3", "paper")
    assert row[4] == "3, 3" and row[6] == "51.0 ± 0.8"
    assert row[8] == verdict and paper in row[9]


@pytest.mark.parametrize(
    "cross_entropy, increasing, differ",
    [
        ([[1.0, 2.0, 3.0], [1.2, 2.1, 3.3], [0.9, 2.2, 2.9]], "holds", "holds"),
        ([[3.0, 2.0, 0.5], [3.2, 2.1, 0.6], [2.9, 2.2, 0.4]], "does not hold", "does not hold"),
        ([[1.0, 3.0, 1.5], [3.0, 1.0, 2.6], [2.0, 2.0, 2.0]], "cannot tell", "holds"),
    ],
)
def test_buffer_study_slope_and_controls(cross_entropy, increasing, differ):
    amounts = np.array([10_000, 20_000, 40_000])
    assert claims.buffer_verdicts(amounts, np.array(cross_entropy), [0.5, 0.6], [0.7]) == (increasing, differ)
    assert claims.buffer_verdicts(amounts, np.array(cross_entropy), [], [0.7])[1] == "cannot tell"
    assert claims.buffer_verdicts(amounts, np.array(cross_entropy)[:1], [0.5], [0.7])[0] == "cannot tell"


def test_main_prints_the_new_tables_beside_the_first(tmp_path, monkeypatch, capsys):
    shadow_grid(tmp_path, "DoggoGoal-v0", (10, 50, 90), (5, 44, 86), (10.5, 49, 91))
    for seed in (1, 2):
        finished(tmp_path, f"ab{seed}", "DoggoGoal-v0", "spp_td3_lambda_1", seed, {"eval.csv": [(10000, seed, None)]})
        finished(tmp_path, f"sp{seed}", "DoggoGoal-v0", "spp_td3", seed, {"eval.csv": [(10000, 50 + seed, None)]})
    monkeypatch.setattr(sys, "argv", ["claims.py", str(tmp_path), "--at", "10000"])
    assert claims.main() == 0
    out = capsys.readouterr().out
    assert "The shadow (Fig. 6), paired by seed:" in out and "The ablations (Figs. 7a, 7b):" in out
    # the shadow runs' SPP-TD3 are not the ablation's reference: only sp1, sp2 (51, 52)
    assert "| 1.5 ± 0.5 | 51.5 ± 0.5 | -50.0 [-53.0, -47.0] | hurts |" in out


def write_buffer_csv(directory, a, b, entropy, amounts=(1000, 2000, 3000), reverse=-1.0):
    with open(directory / f"buffer_distribution_DoggoGoal-v1__{a}_vs_DoggoGoal-v1__{b}.csv", "w") as f:
        f.write("transitions,fraction,cross_entropy_ab,cross_entropy_ba,entropy_a,entropy_b\n")
        for n, h in zip(amounts, entropy):
            f.write(f"{n},{n / amounts[-1]},{h},{h + reverse},0,0\n")


def test_buffer_claims_reads_the_pairs_and_controls_from_the_file_names(tmp_path):
    import buffer_claims

    for seed, rise in ((1, 0.5), (2, 0.7), (3, 0.6)):
        write_buffer_csv(tmp_path, f"spp_sac__{seed}", f"sac__{seed}", (6.0, 6.0 + rise / 2, 6.0 + rise))
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.55))
    write_buffer_csv(tmp_path, "spp_sac__1", "spp_sac__2", (6.0, 6.1, 6.2))
    (line,) = buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2:]
    assert "| DoggoGoal-v1 | spp_sac vs sac | 1, 2, 3 |" in line
    assert line.endswith("| holds | does not hold |")  # seed 1 (6.5) is not above the SAC control's 6.55
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.45))
    assert buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2].endswith("| holds | holds |")
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.45), reverse=0.1)  # H(sac 2, sac 1) 6.55 counts too
    assert buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2].endswith("| holds | does not hold |")
    write_buffer_csv(tmp_path, "spp_sac__1", "sac__2", (6.0, 6.1, 6.2))
    with pytest.raises(ValueError, match="neither a seed's pair nor a control"):
        buffer_claims.read_study([str(tmp_path)])
    os.remove(tmp_path / "buffer_distribution_DoggoGoal-v1__spp_sac__1_vs_DoggoGoal-v1__sac__2.csv")
    write_buffer_csv(tmp_path, "sac__1", "spp_sac__1", (6.0, 6.1, 6.2))
    with pytest.raises(ValueError, match="the SPP run comes first"):
        buffer_claims.read_study([str(tmp_path)])
