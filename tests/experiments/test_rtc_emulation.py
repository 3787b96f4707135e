"""The emulated real-time chunking engine on a real (tiny) checkpoint: exact delays, LeRobot's own action queue."""

import argparse
import itertools

import pytest

from experiments.rollouts import load_policy
from experiments.rtc_emulation import emulate, emulate_episode, parse_case


def test_a_case_is_three_integers():
    assert parse_case("1:2:3") == (1, 2, 3)
    for text in ("1:2", "1:2:x", "-1:2:3"):
        with pytest.raises(argparse.ArgumentTypeError, match="CONSUMED:DROPPED:DELAY"):
            parse_case(text)


@pytest.mark.slow
def test_the_emulated_engine_merges_on_schedule_and_stays_on_the_manifold(rfmp_checkpoint):
    loaded = load_policy(rfmp_checkpoint("sphere"))
    episode = emulate_episode(loaded, shape="Sshape", variant="sphere", seed=0, consumed=1, dropped=2, delay=3)
    frames = episode["merge_frames"]
    # The first chunk merges after its inference; each later one is asked for at 4 queued actions or fewer.
    assert frames[0] == 2 and all(b > a for a, b in itertools.pairwise(frames))
    assert len(episode["actions"]) == len(episode["positions"]) - 1
    row = emulate(loaded, shape="Sshape", variant="sphere", seeds=[0], consumed=1, dropped=2, delay=3)
    assert row["largest_norm_deviation"] < 1e-5 and row["jerk_ratio_after_start_mean"] > 0
    with pytest.raises(ValueError, match=">= 0"):
        emulate_episode(loaded, shape="Sshape", variant="sphere", seed=0, consumed=-1, dropped=2, delay=3)
