"""benchmarks/claims.py's rules for the claim map's rows (issue 31): which claim each pair is judged by, and the
baselines of their own (D3G, HIRO) each judged against SPP-TD3, not mixed up with TD3; and the rules of part 3
(issue 44, at the end): the reading rule, the p-values, Holm's correction over the fixed family, Fig. 8's "differ"
with its cannot-tell branch on one grid, and the pooled claims on normalised scores."""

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
    row = rows["| HumanoidZeroContacts-v1", "SPP-TD3 vs D3G", "SPP better"]
    assert "| 90.0 [87.7, 92.3] |" in row and "| holds |" in row
    assert row.endswith("| not in the family |")  # a tmp root's rows are none of the map's tests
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
    assert row[9] == success
    assert "not judged" in row[11]
    row = cell(lines, "AntPush-v1", "SPP-TD3 vs HIRO", "distance to the goal: SPP better")
    assert row[9] == distance
    assert "(500 steps)" in row[11]  # AntPush-v1's TimeLimit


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
    assert row[9] == "cannot tell: neither succeeds"
    assert "3 of 3, 0 of 3" in row[11] and "p = 0.05," in row[11]  # 3 against 0 of 3: 1 / C(6, 3)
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
    assert row[9] == outperforms and row[3].startswith("10,000 (the last; paper schedule")
    assert cell(lines, env, "shadow vs SPP-TD3", match[0])[9] == match[1]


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
    assert row[9] == verdict and paper in row[10]


@pytest.mark.parametrize(
    "cross_entropy, controls, increasing, differ",
    [
        ([[1.0, 2.0, 3.0], [1.2, 2.1, 3.3], [0.9, 2.2, 2.9]], ([0.5, 0.6], [0.7]), "holds", "holds"),
        ([[3.0, 2.0, 0.5], [3.2, 2.1, 0.6], [2.9, 2.2, 0.4]], ([0.6, 0.8], [0.7]), "does not hold", "does not hold"),
        ([[1.0, 3.0, 1.5], [3.0, 1.0, 2.6], [2.0, 2.0, 2.0]], ([0.5, 0.6], [0.7]), "cannot tell", "holds"),
        # part 3's cannot-tell branch: the seeds' values interleave with the controls'
        ([[1.0, 2.0, 3.0], [1.2, 2.1, 3.3], [0.9, 2.2, 2.9]], ([3.1, 2.0], [2.5]), "holds", "cannot tell"),
    ],
)
def test_buffer_study_slope_and_controls(cross_entropy, controls, increasing, differ):
    amounts = np.array([10_000, 20_000, 40_000])
    ce = np.array(cross_entropy)
    assert claims.buffer_verdicts(amounts, ce, *controls, one_grid=True) == (increasing, differ)
    assert claims.buffer_verdicts(amounts, ce, [], controls[1], one_grid=True)[1] == "cannot tell"
    assert claims.buffer_verdicts(amounts, ce[:1], *controls, one_grid=True)[0] == "cannot tell"
    # pairs and controls counted on grids of their own: the rule cannot compare them
    assert claims.buffer_verdicts(amounts, ce, *controls)[1] == "cannot tell: not on one grid"


def test_buffer_study_p_values():
    amounts = np.array([10_000, 20_000, 40_000])
    ce = np.array([[7.0, 7.0, 7.0], [8.0, 8.0, 8.0], [9.0, 9.0, 9.1]])
    tests = claims.buffer_tests(amounts, ce, [1, 2, 3], [4, 5, 6], one_grid=True)
    # every seed above all 6 control values: the least exact Mann-Whitney p, 2 / C(9, 3)
    assert tests["differ"] == ("holds", pytest.approx(2 / 84))
    assert claims.rank_p([7, 8, 9], [1, 2, 3, 4, 5, 6]) == pytest.approx(0.0238095, rel=1e-5)
    slopes = np.array([np.polyfit(amounts, row, 1)[0] for row in ce])
    assert tests["increasing"][1] == pytest.approx(stats.ttest_1samp(slopes, 0).pvalue)
    assert claims.buffer_tests(amounts, ce, [1], [2])["differ"][0] == "cannot tell: not on one grid"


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
    assert "| 1.5 ± 0.5 | 51.5 ± 0.5 | -50.0 [-53.0, -47.0] | 0.0002 | hurts |" in out


def write_buffer_csv(directory, a, b, entropy, amounts=(1000, 2000, 3000), reverse=-1.0, grid="50,-1,1,-1,1"):
    """A file as analysis/buffer_distribution.py writes it; grid: its grid_* columns (None: a file of before them)."""
    with open(directory / f"buffer_distribution_DoggoGoal-v1__{a}_vs_DoggoGoal-v1__{b}.csv", "w") as f:
        columns = "transitions,fraction,cross_entropy_ab,cross_entropy_ba,entropy_a,entropy_b"
        f.write(columns + ("" if grid is None else ",grid_bins,grid_x_low,grid_x_high,grid_y_low,grid_y_high") + "\n")
        for n, h in zip(amounts, entropy):
            f.write(f"{n},{n / amounts[-1]},{h},{h + reverse},0,0" + ("" if grid is None else f",{grid}") + "\n")


def test_buffer_claims_reads_the_pairs_and_controls_from_the_file_names(tmp_path):
    import buffer_claims

    for seed, rise in ((1, 0.5), (2, 0.7), (3, 0.6)):
        write_buffer_csv(tmp_path, f"spp_sac__{seed}", f"sac__{seed}", (6.0, 6.0 + rise / 2, 6.0 + rise))
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.55))
    write_buffer_csv(tmp_path, "spp_sac__1", "spp_sac__2", (6.0, 6.1, 6.2))
    (line,) = buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2:]
    assert "| DoggoGoal-v1 | spp_sac vs sac | 1, 2, 3 |" in line
    # seed 1 (6.5) is not above the SAC control's 6.55, the others are: they interleave
    assert line.endswith("| cannot tell (p 0.11) |") and "| holds (p " in line
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.45))
    assert buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2].endswith("| holds (p 0.057) |")
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.45), reverse=0.1)  # H(sac 2, sac 1) 6.55 counts too
    assert buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2].endswith("| cannot tell (p 0.11) |")
    write_buffer_csv(tmp_path, "sac__1", "sac__2", (6.0, 6.1, 6.45))
    # one file counted on another grid, or on one it does not name: no common grid
    for grid in ("50,-2,1,-1,1", None):
        write_buffer_csv(tmp_path, "spp_sac__1", "spp_sac__2", (6.0, 6.1, 6.2), grid=grid)
        line = buffer_claims.rows(buffer_claims.read_study([str(tmp_path)]))[2]
        assert line.endswith("| cannot tell: not on one grid |")
    write_buffer_csv(tmp_path, "spp_sac__1", "spp_sac__2", (6.0, 6.1, 6.2))
    write_buffer_csv(tmp_path, "spp_sac__1", "sac__2", (6.0, 6.1, 6.2))
    with pytest.raises(ValueError, match="neither a seed's pair nor a control"):
        buffer_claims.read_study([str(tmp_path)])
    os.remove(tmp_path / "buffer_distribution_DoggoGoal-v1__spp_sac__1_vs_DoggoGoal-v1__sac__2.csv")
    write_buffer_csv(tmp_path, "sac__1", "spp_sac__1", (6.0, 6.1, 6.2))
    with pytest.raises(ValueError, match="the SPP run comes first"):
        buffer_claims.read_study([str(tmp_path)])


# ----------------------------------------------------------------------------- the rules of part 3 (issue 44):
# results/README.md, "The rules of part 3 (issue 44)"
def run_data(steps, values, finished=True, total=None, seed=1, success=None):
    steps = np.array(steps)
    return plot.RunData(
        env="DoggoGoal-v1",
        label="SAC",
        base="sac",
        spp=False,
        seed=seed,
        steps=steps,
        returns=np.array(values, float),
        success=np.full(len(steps), np.nan) if success is None else np.array(success, float),
        finished=finished,
        commit=None,
        eval_episodes=10,
        path=f"/nowhere/{seed}",
        eval_every=5000,
        total_timesteps=total,
    )


def test_reading_rule_interpolates_at_exactly_the_frames_named():
    # the SAC grid's schedule: evaluations at 1k, 6k, ..., 46k, 51k; the run planned for 53k frames
    steps = [1000 + 5000 * k for k in range(11)]
    run = run_data(steps, [10.0 * k for k in range(11)], total=53_000)
    assert claims.read_value(run, 50_000) == pytest.approx(98.0)  # between 46k (90) and 51k (100): 4/5 of the way
    assert claims.read_value(run, 46_000) == 90.0  # exactly at an evaluation: its value
    assert claims.read_value(run, 53_000) == 100.0  # the run ended before 53k: its last evaluation
    assert claims.read_value(run, 60_000) is None  # past its planned length: never meant to reach it
    assert claims.read_value(run_data(steps, range(11), finished=False, total=53_000), 53_000) is None  # not yet
    assert claims.read_value(run, 500) is None  # before its first evaluation
    # the old reading (plot.seeds_at: the first evaluation at or after) took 51k's value for 50k
    curve = plot.Curve("DoggoGoal-v1", "SAC", "sac", False, [run, run_data(steps, range(0, 22, 2), total=53_000)])
    assert list(plot.seeds_at(curve, 50_000)) == [100.0, 20.0]
    assert list(claims.read_seeds(curve, 50_000)) == pytest.approx([98.0, 19.6])
    assert claims.read_seeds(curve, 60_000) is None  # one seed without a value: none for the row


def test_reading_rule_reads_success_as_the_returns():
    run = run_data([5000, 10000], [0.0, 0.0], success=[0.0, 0.5], total=10_000)
    assert claims.read_value(run, 7500, "success") == pytest.approx(0.25)
    assert claims.read_value(run_data([5000, 10000], [0, 0]), 7500, "success") is None  # no success reported


def test_welch_p_against_a_known_value():
    # t = -3 / sqrt(2/3) = -3.674 on 4 degrees of freedom: two-sided p 0.0213 (tables), as scipy's Welch test
    a, b = np.array([1.0, 2, 3]), np.array([4.0, 5, 6])
    assert claims.welch_p(a, b) == pytest.approx(0.021312, rel=1e-4)
    a, b = np.array([1.0, 2, 3, 4]), np.array([2.0, 4, 6, 9])
    assert claims.welch_p(a, b) == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    # the shadow's: the paired test (d = 5, 6, 4: t = 8.66 on 2 degrees of freedom)
    assert claims.paired_p(np.array([10.0, 50, 90]), np.array([5.0, 44, 86])) == pytest.approx(0.013072, rel=1e-4)
    # p < 0.05 exactly where the 95% interval excludes 0; no spread: 0, or 1 at a difference of 0
    diff, low, high = claims.welch(a, b)
    assert (claims.welch_p(a, b) < 0.05) == (low > 0 or high < 0)
    assert claims.welch_p(np.zeros(3), np.zeros(3)) == 1.0 and claims.welch_p(np.ones(3), np.zeros(3)) == 0.0


@pytest.mark.parametrize("shift", [0.0, 1.0, 3.0, 10.0])
def test_within_p_decides_as_the_interval_does(shift):
    a, b = np.array([100.0, 104, 98]) + shift, np.array([100.0, 101, 99])
    parts = claims.welch_parts(a, b)
    _, low, high = claims.t_interval(*parts)
    margin = 0.2 * abs(b.mean())
    outcome = claims.judge("on par", a, b)
    assert outcome.p_within == pytest.approx(claims.within_p(*parts, margin))
    assert (outcome.p_within < 0.05) == (-margin <= low and high <= margin) == (outcome.verdict == "holds")


def test_holm_on_a_hand_worked_family():
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> 0.06 (never below the one before)
    assert claims.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert claims.holm([0.01, None]) == pytest.approx([0.02, 1.0])  # a test not run yet counts, as p = 1
    assert claims.holm([0.6, 0.5]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert claims.holm_verdict("holds", 0.03) == "holds"
    assert claims.holm_verdict("holds", 0.06) == "cannot tell"
    assert claims.holm_verdict("does not hold", 0.02) == "does not hold"
    assert claims.holm_verdict("holds", 0.9, 0.04) == "holds"  # "on par" holds by its within-the-margin test
    assert claims.holm_verdict("holds", 0.01, 0.2) == "cannot tell"
    assert claims.holm_verdict("cannot tell: neither succeeds", 1.0) == "cannot tell: neither succeeds"


def test_the_family_is_fixed_and_written_down():
    assert len(claims.FAMILY) == claims.FAMILY_COUNT == 84
    assert len(set(claims.FAMILY)) == 84
    assert sum(t.root is not None for t in claims.FAMILY) == 43  # the map's verdicts before issue 44's runs
    assert [t.env for t in claims.FAMILY if t.claim == "pool"] == [p.name for p in claims.POOLS]
    assert [t.seeds for t in claims.FAMILY if t.claim == "pool"] == [p.seeds for p in claims.POOLS]
    with open(os.path.join(ROOT, "results", "README.md"), encoding="utf-8") as f:
        text = f.read()
    assert "family of 84 tests" in text
    missing = [line for line in claims.family_list() if line not in text]
    assert not missing, missing[:3]


def test_anchors_are_read_from_the_authors_agents_on_the_same_version():
    anchors = claims.anchors()
    assert anchors["DoggoGoal-v1"] == (-2.9, 82.7)
    assert anchors["DoggoGoal-v0"] == (-3.0, 79.6)
    assert anchors["AntZeroContacts-v1"] == (-59.7, 4609.1)  # the best of SPP-TD3 (4165.5) and SPP-SAC
    assert anchors["AntContacts-v1"] == (-59.9, 3392.8)
    assert anchors["HumanoidZeroContacts-v1"] == (106.8, 5427.6)
    assert anchors["CarPush-v1"] == (-2.1, 11.7)
    for pool in claims.POOLS:  # every pool's task has both numbers
        assert all(None not in anchors[env] for env, _, _ in pool.columns)


def test_pooled_iqm_difference_is_bootstrapped_jointly():
    from rliable import metrics

    spp = np.array([[0.1, 0.5], [0.2, 0.6], [0.3, 0.7], [0.4, 0.8]])  # 8 scores: the middle four 0.3-0.6
    a, b, diff, low, high, p = claims.pooled_iqm_difference(spp, spp - 0.2, reps=2000)
    assert (a, b, diff) == pytest.approx((0.45, 0.25, 0.2))
    assert a == pytest.approx(metrics.aggregate_iqm(spp))
    # the same runs are drawn for both: a constant shift gives the same difference in every resample
    assert (low, high, p) == pytest.approx((0.2, 0.2, 0.0))
    noisy = spp - 0.2 + np.array([[0.3, -0.3], [-0.2, 0.2], [0.1, -0.1], [0.0, 0.05]])
    _, _, diff, low, high, p = claims.pooled_iqm_difference(spp, noisy, reps=2000)
    assert low < diff < high and 0 < p <= 1
    assert claims.pooled_iqm_difference(spp, noisy, reps=2000)[3:] == (low, high, p)  # seeded


def cells_of(columns, seeds, value=lambda env, label, seed: seed):
    return {(env, label): {s: value(env, label, s) for s in seeds} for env, *labels in columns for label in labels}


def test_pool_scores_are_normalised_and_refused_unless_v1_and_rectangular():
    columns = (("DoggoGoal-v1", "SPP-TD3", "TD3"), ("CarPush-v1", "SPP-TD3", "TD3"))
    anchors = {"DoggoGoal-v1": (0.0, 10.0), "CarPush-v1": (-1.0, 1.0), "DoggoGoal-v0": (0.0, 10.0)}
    cells = cells_of(columns, (1, 2, 3), lambda env, label, seed: seed * (2 if label == "SPP-TD3" else 1))
    spp, vanilla, seeds = claims.pool_scores(cells, columns, anchors)
    assert seeds == (1, 2, 3)
    np.testing.assert_allclose(spp, [[0.2, 1.5], [0.4, 2.5], [0.6, 3.5]])  # (x - random) / (best - random)
    assert vanilla[:, 0].tolist() == pytest.approx([0.1, 0.2, 0.3])
    ragged = {**cells, ("CarPush-v1", "TD3"): {1: 1.0, 2: 2.0}}
    with pytest.raises(claims.PoolRefused, match="not rectangular: TD3 on CarPush-v1 has seeds"):
        claims.pool_scores(ragged, columns, anchors)
    v0 = (("DoggoGoal-v0", "SPP-TD3", "TD3"),) + columns[1:]
    with pytest.raises(claims.PoolRefused, match="DoggoGoal-v0: pools take -v1 runs only"):
        claims.pool_scores(cells_of(v0, (1, 2, 3)), v0, anchors)
    with pytest.raises(claims.PoolRefused, match="not computable: .* CarPush-v1"):
        claims.pool_scores(cells, columns, {"DoggoGoal-v1": (0.0, 10.0)})


def test_pool_outcome_names_the_missing_runs_then_computes(tmp_path):
    pool = claims.Pool("P9", (("DoggoGoal-v1", "SPP-TD3", "TD3"), ("CarPush-v1", "SPP-TD3", "TD3")), (1, 2, 3), 10_000)
    anchors = {"DoggoGoal-v1": (0.0, 10.0), "CarPush-v1": (0.0, 2.0)}

    def grid(envs, seeds):
        for env in envs:
            for seed in seeds:
                for algo, value in (("spp_td3", 5.0 + seed), ("td3", 1.0 + seed / 10)):
                    rows = [(5000, 0, None), (10000, value if env.startswith("Doggo") else value / 5, None)]
                    finished(
                        tmp_path,
                        f"{env}__{algo}__{seed}",
                        env,
                        algo,
                        seed,
                        {"eval.csv": rows},
                        protocol="authors",
                        total_timesteps=10_000,
                        vanilla=algo == "td3",
                    )

    grid(["DoggoGoal-v1"], (1, 2, 3))
    grid(["CarPush-v1"], (1,))
    outcome, line = claims.pool_outcome(pool, read(tmp_path), anchors, reps=500)
    assert outcome is None
    assert line == "P9: not computable yet: 4 runs missing: CarPush-v1 SPP-TD3 seeds 2, 3; CarPush-v1 TD3 seeds 2, 3"
    grid(["CarPush-v1"], (2, 3))
    outcome, line = claims.pool_outcome(pool, read(tmp_path), anchors, reps=500)
    assert outcome.verdict == "holds" and line.startswith("P9: IQM(SPP) 0.700, IQM(vanilla) 0.120, difference 0.580 [")
    assert "3 seeds x 2 tasks" in line


def counting_run(run_dir, transitions, offset, seed):
    """A run directory holding only a checkpoint of a buffer whose transition k has s_t = (k + offset, -k) / 1000."""
    import torch

    import harness
    from analysis import buffer_distribution as bd

    buffer = harness.ReplayBuffer(transitions, 2, 1, "stop", torch.device("cpu"))
    for k in range(transitions):
        buffer.add(np.array([k + offset, -k]) / 1000, np.zeros(1), 0.0, np.zeros(2), False, False)
    os.makedirs(run_dir)
    args = {"env": "ToyPoint-v0", "exp_name": "spp_td3", "vanilla": False, "seed": seed, "buffer_size": transitions}
    config = {"args": {**args, "buffer_mode": "stop", "random_samples": 0}, "obs_dim": 2, "action_dim": 1}
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(config, f)
    harness.Checkpoints(str(run_dir), "spp_td3").save({"step": transitions}, {bd.BUFFER: buffer})


def test_buffer_distribution_counts_every_file_of_a_task_on_one_grid(tmp_path, capsys):
    import buffer_claims

    from analysis import buffer_distribution as bd

    runs = [str(tmp_path / name) for name in ("a", "b", "c")]
    for run, offset, n in zip(runs, (0, 50, 400), (300, 320, 340)):
        counting_run(run, n, offset, 1)
    out = tmp_path / "out"
    out.mkdir()
    grids = []
    for first, second, extra in ((runs[0], runs[1], ()), (runs[0], runs[1], runs), (runs[0], runs[2], runs)):
        paths = bd.main([first, second, "--out", str(out), "--curve-points", "3", "--grid-runs", *extra])
        grids.append(buffer_claims.read_grid(paths["csv"]))
    capsys.readouterr()
    assert None not in grids
    assert grids[1] == grids[2] != grids[0]  # the same --grid-runs: one grid; the pair's own spans less
    with open(paths["csv"]) as f:
        assert [line.split(",")[0] for line in f][1:] == ["100", "200", "300"]  # cut to the fewest (300)
