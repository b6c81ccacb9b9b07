"""The schedules that train() asks when each line of Alg. 1-3 runs: StepSchedule (the paper's) and EpisodeSchedule
(the authors'), on counters alone (no env, no network), and the same code in the three SPP scripts."""

import inspect
from types import SimpleNamespace

import pytest

import spp_ddpg
import spp_sac
import spp_td3

FLAGS = ["--env", "InvertedPendulum-v5", "--total-timesteps", "1500", "--random-samples", "300"]
FLAGS += ["--normalize-every", "500", "--eval-every", "1000", "--cm-update-every", "100"]


def learner(vanilla=False, epochs=0):
    return SimpleNamespace(agent=SimpleNamespace(vanilla=vanilla), loop=spp_td3.Loop(epochs=epochs), buffer=None)


def test_the_paper_schedule_counts_frames():
    schedule = spp_td3.make_schedule(spp_td3.parse_args([*FLAGS, "--protocol", "paper"]))
    assert type(schedule) is spp_td3.StepSchedule and schedule.offset == 0
    loop, ends = spp_td3.Loop(), {}
    for step in range(1, 1501):
        ends[step] = schedule.end_of_step(loop, step, step, episode_ended=False)
    assert [s for s, (epoch_end, _, _) in ends.items() if epoch_end] == [500, 1000, 1500]
    assert [s for s, (_, evaluating, _) in ends.items() if evaluating] == [1000, 1500]
    assert [s for s, (_, _, finished) in ends.items() if finished] == [1500]
    assert loop == spp_td3.Loop()  # the paper's schedule keeps no counters
    assert not schedule.updates(learner(vanilla=True), 300) and schedule.updates(learner(), 301)
    assert schedule.cm_due(learner(), 400) and not schedule.cm_due(learner(vanilla=True), 400)


def test_the_authors_schedule_ends_an_epoch_at_the_first_episode_end_after_its_frames():
    args = spp_td3.parse_args([*FLAGS, "--protocol", "authors"])
    schedule, loop = spp_td3.make_schedule(args), spp_td3.Loop()
    assert type(schedule) is spp_td3.EpisodeSchedule
    ends = {}
    for frame in range(1, 2001):  # episodes of 300 frames: epochs end at frames 600, 1200, 1800
        ends[frame] = schedule.end_of_step(loop, frame, frame, episode_ended=frame % 300 == 0)
    assert {f: e for f, e in ends.items() if any(e)} == {
        600: (True, True, False),  # epoch 0 is evaluated, then every eval_every // normalize_every = 2nd
        1200: (True, False, False),
        1800: (True, True, True),  # the first epoch end past --total-timesteps ends the run, evaluated
    }
    assert (loop.epochs, loop.epoch_frames) == (3, 200)
    # the CM waits for the first epoch's end; the authors' vanilla agents update in the random phase
    assert not schedule.cm_due(learner(epochs=0), 400) and schedule.cm_due(learner(epochs=1), 400)
    assert schedule.updates(learner(vanilla=True), 1) and not schedule.updates(learner(), 300)


@pytest.mark.parametrize("module", [spp_ddpg, spp_sac])
def test_the_three_scripts_share_the_schedule_code(module):
    for name in ["StepSchedule", "EpisodeSchedule", "make_schedule", "renormalize"]:  # resumed, Progress: harness
        ours, theirs = (inspect.getsource(getattr(m, name)) for m in (spp_td3, module))
        assert ours.replace(" (--shadow runs the paper's schedule only)", "") == theirs, name
