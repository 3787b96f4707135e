"""`experiments` (behind `scripts/reproduce_paper.py`): the paper's experiments for RFMP and LeRobot's
diffusion policy, run end to end on tiny budgets (`--quick`), resumed, and the commands it builds for each
experiment."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.commands import run
from helpers.measurements import assert_usage_errors, made_up_environment, page_without_section

from experiments import reproduction
from experiments.definitions import (
    QUICK_EXPERIMENTS,
    TABLES,
    Budget,
    Experiment,
    dataset_variant,
    observation_type,
    train_command,
)
from experiments.pages import section_markers
from experiments.reproduction import choose_experiments
from experiments.summary import summarize

SCRIPT = Path(__file__).parents[2] / "scripts" / "reproduce_paper.py"


# One experiment, to keep the suite short: S on R^2, which also runs dopri5 and draws Fig. 1. The sphere, the short
# horizons and the visuomotor policies go through the same code; their training and evaluation by LeRobot's CLIs are
# tested in test_cli.py and test_diffusion_baseline.py, the U-Net levels for short horizons below.
QUICK_TEST_EXPERIMENTS = ("sshape_euclidean_ta8",)


def reproduce(output_dir: Path) -> str:
    command = [sys.executable, str(SCRIPT), "--output-dir", str(output_dir), "--quick", "--experiments"]
    command += QUICK_TEST_EXPERIMENTS
    return run(*command, timeout=1200)


def test_short_horizons_keep_the_diffusion_unet_valid(tmp_path):
    command = train_command(
        "diffusion",
        Experiment("Sshape", "sphere", horizon=2),
        1,
        "local/x",
        tmp_path,
        tmp_path / "train",
        Budget(),
        "cpu",
    )
    assert "--policy.horizon=2" in command and "--policy.n_action_steps=1" in command
    assert "--policy.down_dims=[64]" in command and "--seed=1001" in command
    rfmp = train_command(
        "rfmp", Experiment("Sshape", "sphere", horizon=4), 0, "local/x", tmp_path, tmp_path / "train", Budget(), "cpu"
    )
    assert not any("down_dims" in part for part in rfmp) and "--policy.n_action_steps=2" in rfmp
    assert any(part.endswith("configs/rfmp_lasa_sshape_sphere.json") for part in rfmp)


def test_rfmp_trains_longer_only_where_the_experiment_says_so(tmp_path):
    def steps(policy: str, experiment, budget) -> list[str]:
        command = train_command(policy, experiment, 0, "local/x", tmp_path, tmp_path / "train", budget, "cpu")
        return [part for part in command if part.startswith(("--steps=", "--save_freq="))]

    wshape = next(e for e in TABLES["trajectory"] if e.shape == "WShape")
    assert steps("rfmp", wshape, Budget()) == ["--steps=20000", "--save_freq=20000"]
    assert steps("diffusion", wshape, Budget()) == []
    assert steps("rfmp", Experiment("Sshape", "sphere"), Budget()) == []
    # --steps on the command line sets every run of the call.
    assert steps("rfmp", wshape, Budget(steps=10)) == ["--steps=10", "--save_freq=10"]


def test_both_policies_see_the_same_information():
    for experiment in (Experiment("Sshape", "euclidean"), Experiment("JShape", "euclidean", visuomotor=True)):
        variants = {p: dataset_variant(p, experiment)[0] for p in ("rfmp", "diffusion")}
        obs = {p: observation_type(p, experiment) for p in ("rfmp", "diffusion")}
        if experiment.visuomotor:
            assert variants == {"rfmp": "images", "diffusion": "images"} and set(obs.values()) == {"pixels_agent_pos"}
        else:
            assert obs == {"rfmp": "state", "diffusion": "environment_state_agent_pos"}


def evaluated_starts(dtwd: float) -> dict:
    metrics = {"dtwd": dtwd, "ldlj": -20.0, "mean_squared_jerk": 1e7, "fraction_on_manifold": 1.0}
    return {start: {"metrics": [metrics], "is_success": [True]} for start in ("demo", "random")}


def rfmp_result(seed: int, dtwd: float, paper_sampling_dtwd: float, variant: str = "euclidean") -> dict:
    """An RFMP run's result.json: the rollouts at the config's temperature, and at 1 under "rfmp_paper_sampling"."""
    return {
        "experiment": {"shape": "Sshape", "variant": variant},
        "policy": "rfmp",
        "seed": seed,
        "inference": {"median_ms": 1.0, "p90_ms": 1.2},
        "num_parameters": 10,
        "train_wall_s": 1.0,
        "train_steps": 5,
        "batch_size": 3,
        "rfmp_paper_sampling": evaluated_starts(paper_sampling_dtwd),
    } | evaluated_starts(dtwd)


def test_rfmp_runs_count_at_their_temperature_and_at_the_paper_s_sampling():
    results = [rfmp_result(0, 1.5, 2.0), rfmp_result(1, 0.5, 1.0)]
    summary = summarize(results)["sshape_euclidean_ta8"]
    assert set(summary) == {"rfmp", "rfmp_paper_sampling"}
    assert summary["rfmp"]["seeds"] == [0, 1] and summary["rfmp"]["dtwd"]["mean"] == pytest.approx(1.0)
    paper = summary["rfmp_paper_sampling"]
    assert paper["seeds"] == [0, 1] and paper["dtwd"]["mean"] == pytest.approx(1.5)
    assert summary["rfmp"]["train_steps_x_batch"] == ["5 x 3"] and summary["rfmp"]["pc_success_demo"] == 100.0


def test_experiments_are_chosen_by_table_or_name_each_once():
    chosen = choose_experiments(["sshape_euclidean_ta8", "trajectory", "horizon"], quick=False)
    assert chosen[: len(TABLES["trajectory"])] == TABLES["trajectory"]
    assert len(chosen) == len(set(chosen)) == len(TABLES["trajectory"]) + len(TABLES["horizon"]) - 2
    assert choose_experiments(None, quick=False) == list(dict.fromkeys(e for t in TABLES.values() for e in t))
    assert choose_experiments(None, quick=True) == QUICK_EXPERIMENTS
    with pytest.raises(ValueError, match="unknown experiment 'sshape'"):
        choose_experiments(["sshape"], quick=False)


def test_the_chosen_experiments_tables_are_written_into_a_page_from_a_result_file(tmp_path):
    results = [rfmp_result(0, 1.5, 2.0, "orientation"), rfmp_result(0, 0.5, 1.0, "pose")]
    report = {
        "summary": summarize(results),
        "quick": False,
        "settings": {
            "experiments": ["sshape_orientation_ta8", "sshape_pose_ta8"],
            "policies": ["rfmp"],
            "seeds": [0],
            "device": "cpu",
            "budget": {"steps": None, "random_starts": 20},
        },
        "environment": made_up_environment("OMP_NUM_THREADS=1 python scripts/reproduce_paper.py --page P"),
    }
    result_file = tmp_path / "results.json"
    result_file.write_text(json.dumps(report))
    page = tmp_path / "page.md"
    begin, end = section_markers(reproduction.PAGE_SECTION, "x")
    page.write_text(f"Before.\n{begin}\nold numbers\n{end}\nAfter.\n")
    reproduction.main(["--from-results", str(result_file), "--page", str(page)])
    text = page.read_text()
    assert "old numbers" not in text and "Measured by `OMP_NUM_THREADS=1 python scripts/reproduce_paper.py" in text
    assert "Experiments sshape_orientation_ta8, sshape_pose_ta8; policies rfmp; seeds 0; device cpu" in text
    assert "`steps` None, `random_starts` 20" in text and "--quick" not in text
    # Only the poses' table: the other tables hold no chosen experiment.
    assert "### Orientations and full poses (not in the paper)" in text and "Table I" not in text
    assert "| RFMP | 1.50 ± 0.00 (1.50) | 0.50 ± 0.00 (0.50) |" in text
    assert "| DP | n/a | n/a |" in text and "| RFMP | 1; 1.0 | 1; 1.0 |" in text
    assert text.endswith(f"\n{end}\nAfter.\n") and "Section written by" in text


def test_the_reproduction_refuses_its_page_arguments_before_any_run(tmp_path, capsys):
    page = page_without_section(tmp_path)
    cases = [
        (["--output-dir", str(tmp_path / "out"), "--page", str(page)], "--page: The page must hold"),
        (["--experiments", "poses"], "--output-dir are required"),
    ]
    assert_usage_errors(reproduction.main, cases, capsys)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_quick_reproduction_writes_tables_and_figures_and_resumes(tmp_path):
    output = reproduce(tmp_path)
    assert output.count("$ lerobot-train") == 2 * len(QUICK_TEST_EXPERIMENTS)
    report = json.loads((tmp_path / "results.json").read_text())
    summary = report["summary"]
    assert set(summary) == set(QUICK_TEST_EXPERIMENTS)
    for name, by_policy in summary.items():
        # RFMP at its sampling temperature and, from the same checkpoint, at the paper's temperature 1.
        assert set(by_policy) == {"rfmp", "rfmp_paper_sampling", "diffusion"}, name
        for policy, stats in by_policy.items():
            for key in ("dtwd", "ldlj", "mean_squared_jerk"):
                assert np.isfinite(stats[key]["mean"]) and stats[key]["n"] >= 2, (name, policy, key)
            assert stats["inference_median_ms"] > 0
    assert "dtwd_dopri5" in summary["sshape_euclidean_ta8"]["rfmp"]
    tables = (tmp_path / "tables.md").read_text()
    for title in ("Table I", "Table II", "Table III", "Table IV"):
        assert title in tables
    assert "| RFMP |" in tables and "| RFMP, temperature 1 (paper) |" in tables and "| DP |" in tables
    for figure in ("fig1_flows.png", "fig2_trajectory.png", "fig3_horizon.png", "fig5_visuomotor.png"):
        assert (tmp_path / figure).stat().st_size > 10_000, figure

    # A second call finds every run finished: nothing is trained again.
    mtime = (tmp_path / "results.json").stat().st_mtime
    output = reproduce(tmp_path)
    assert "$ lerobot-train" not in output and "$ lerobot-rfmp-convert-lasa" not in output
    assert (tmp_path / "results.json").stat().st_mtime >= mtime
