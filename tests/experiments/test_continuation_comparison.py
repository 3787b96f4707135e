"""The chunk continuation's comparison script on a real (tiny) checkpoint: the rows, the replan times, the figure."""

import argparse
import json
from pathlib import Path

import pytest

from experiments.continuation import (
    BEFORE,
    DEFAULT,
    VARIANTS,
    compare,
    parse_run,
    plot_before_after,
    replan_times,
)
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig

CONFIGS = Path(__file__).parents[2] / "configs"


def test_the_default_column_is_the_policy_default_and_as_sampled_the_paper_cadence():
    config = RFMPConfig()
    default = VARIANTS[DEFAULT]
    # start_from_state: None resolves to True on the LASA datasets, whose action commands the state.
    assert default == {**{name: getattr(config, name) for name in default}, "start_from_state": True}
    # As sampled replans at the paper's T_e = 4, half its horizon of 8.
    assert VARIANTS[BEFORE]["n_action_steps"] == 4 and VARIANTS[BEFORE]["smoothing_degree"] is None
    # The state-based LASA configs (the main job's and the README's recipe) keep the policy's cadence.
    for variant in ("euclidean", "sphere"):
        policy = json.loads((CONFIGS / f"rfmp_lasa_sshape_{variant}.json").read_text())["policy"]
        assert policy.get("n_action_steps", config.n_action_steps) == default["n_action_steps"]


def test_runs_are_named_checkpoint_shape_and_lasa_variant(tmp_path):
    name, (checkpoint, shape, lasa_variant) = parse_run(f"S S^2={tmp_path}/ckpt:Sshape:sphere")
    assert (name, checkpoint, shape, lasa_variant) == ("S S^2", tmp_path / "ckpt", "Sshape", "sphere")
    with pytest.raises(argparse.ArgumentTypeError, match="NAME=CHECKPOINT:SHAPE:LASA_VARIANT"):
        parse_run("S S^2=ckpt")


def test_a_comparison_needs_at_least_one_draw(tmp_path):
    with pytest.raises(ValueError, match="at least 1. Got 0"):
        compare({"S S^2": (tmp_path / "ckpt", "Sshape", "sphere")}, draws=0)


@pytest.mark.slow
def test_the_comparison_measures_both_variants_on_the_manifold(rfmp_checkpoint, tmp_path):
    checkpoint = rfmp_checkpoint("sphere")
    variants = {k: VARIANTS[k] for k in (BEFORE, DEFAULT)}
    runs = {"S S^2": (checkpoint, "Sshape", "sphere")}
    rows = compare(runs, temperatures=(0.25,), variants=variants, num_starts=2, draws=2)
    assert [r["variant"] for r in rows] == list(variants)
    for row in rows:
        assert len(row["paths"]) == 2 and row["largest_norm_deviation"] < 1e-5
        # The draws roll out from the same starts with other noise; the row's means are over both.
        draws = row["per_draw"]
        assert len(draws) == 2 and row["dtwd_mean"] == pytest.approx(
            (draws[0]["dtwd_mean"] + draws[1]["dtwd_mean"]) / 2
        )
        assert row["jerk_ratio_mean"] > 0 and 0 <= row["pc_success"] <= 100
    timing = replan_times(checkpoint, "Sshape", "sphere", rounds=3)
    assert timing["plain_ms"] > 0 and timing["continued_ms"] > 0
    plot_before_after(rows, tmp_path / "figure.png")
    assert (tmp_path / "figure.png").stat().st_size > 0
