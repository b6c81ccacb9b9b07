"""The epoch's end that train() asks after every env step (`end_of_step`): the paper's schedule (--schedule steps)
and the authors' (--schedule episodes), on counters alone (no env, no network). The loop's other conditions are in
train itself; the identity and pinned-commit runs hold them (benchmarks/identity.py, tests/test_protocol.py)."""

import spp_td3

FLAGS = ["--env", "InvertedPendulum-v5", "--total-timesteps", "1500", "--random-samples", "300"]
FLAGS += ["--normalize-every", "500", "--eval-every", "1000", "--cm-update-every", "100"]


def test_the_paper_schedule_counts_frames():
    args = spp_td3.parse_args([*FLAGS, "--protocol", "paper"])
    loop, ends = spp_td3.Loop(), {}
    for step in range(1, 1501):
        ends[step] = spp_td3.end_of_step(args, loop, step, step, False, offset=0)
    assert [s for s, (epoch_end, _, _) in ends.items() if epoch_end] == [500, 1000, 1500]
    assert [s for s, (_, evaluating, _) in ends.items() if evaluating] == [1000, 1500]
    assert [s for s, (_, _, finished) in ends.items() if finished] == [1500]
    assert loop == spp_td3.Loop()  # the paper's schedule keeps no counters


def test_the_paper_schedule_evaluates_at_frame_0_only_without_an_offset():
    args = spp_td3.parse_args([*FLAGS, "--protocol", "paper", "--eval-every", "300"])
    assert spp_td3.end_of_step(args, spp_td3.Loop(), 0, 300, False, offset=0)[1]
    assert not spp_td3.end_of_step(args, spp_td3.Loop(), 0, 300, False, offset=300)[1]


def test_the_authors_schedule_ends_an_epoch_at_the_first_episode_end_after_its_frames():
    args = spp_td3.parse_args([*FLAGS, "--protocol", "authors"])
    loop, ends = spp_td3.Loop(), {}
    for frame in range(1, 2001):  # episodes of 300 frames: epochs end at frames 600, 1200, 1800
        ends[frame] = spp_td3.end_of_step(args, loop, frame, frame, frame % 300 == 0, offset=0)
    assert {f: e for f, e in ends.items() if any(e)} == {
        600: (True, True, False),  # epoch 0 is evaluated, then every eval_every // normalize_every = 2nd
        1200: (True, False, False),
        1800: (True, True, True),  # the first epoch end past --total-timesteps ends the run, evaluated
    }
    assert (loop.epochs, loop.epoch_frames) == (3, 200)


def test_the_authors_epoch_ends_at_once_when_collecting_has_stopped():
    args = spp_td3.parse_args([*FLAGS, "--protocol", "authors"])
    loop = spp_td3.Loop(collecting=False, epoch_frames=499)
    assert spp_td3.end_of_step(args, loop, 700, 700, False, offset=0) == (True, True, False)
