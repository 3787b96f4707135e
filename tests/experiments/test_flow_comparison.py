"""The RFMP / SRFMP / DP comparison's methods, command lines and page, without training (the script's run is the
measurement)."""

import json
from pathlib import Path

from experiments.definitions import lasa_eval_command
from experiments.flow_comparison import (
    DATASETS,
    FUNCTION_EVALUATIONS,
    METHODS,
    cpu_description,
    merged_results,
    method_directory,
    methods_of,
    write_page,
)


def test_the_evaluation_command_sets_the_function_evaluations_of_the_checkpoint():
    command = lasa_eval_command(Path("ckpt"), "Sshape", "sphere", "demo", 7, 0, Path("out"), {"ode_steps": 2})
    assert command[0] == "lerobot-eval" and command[-1] == "--policy.ode_steps=2"
    assert {"--policy.path=ckpt", "--env.start=demo", "--eval.n_episodes=7", "--seed=0"} <= set(command)


def test_the_flows_set_their_euler_steps_and_dp_samples_with_ddim_steps():
    methods = {method.name: method for method in METHODS}
    assert methods["srfmp"].evaluation_overrides(1) == {"ode_steps": 1}
    assert methods["diffusion"].evaluation_overrides(2) == {"noise_scheduler_type": "DDIM", "num_inference_steps": 2}
    assert methods["srfmp_uniform"].train_flags["policy.sphere_base_distribution"] == "uniform"


def test_the_uniform_base_runs_on_the_sphere_datasets_only():
    for experiment in DATASETS:
        names = [method.name for method in methods_of(experiment)]
        assert names[:3] == ["rfmp", "srfmp", "diffusion"]
        assert ("srfmp_uniform" in names) == (experiment.variant == "sphere")
    assert {experiment.shape for experiment in DATASETS} == {"Sshape", "WShape", "Multi_L"}
    assert {experiment.horizon for experiment in DATASETS} == {16}


def test_the_page_has_a_row_per_method_and_function_evaluations_says_where_it_was_measured_and_what_is_left(
    tmp_path,
):
    evaluation = {
        "lerobot_eval_pc_success": 100.0,
        "rollouts_pc_success": 85.7,
        "dtwd_mean": 0.9,
        "dtwd_median": 0.8,
        "replan_ms": {"median_ms": 1.5},
    }
    first = DATASETS[0]
    methods = {
        method.name: {
            "train_wall_s": 10.0,
            "evaluations": [{**evaluation, "function_evaluations": n} for n in FUNCTION_EVALUATIONS],
        }
        for method in methods_of(first)
    }
    run = {"command": "python scripts/compare_flows.py --steps 3", "date": "2026-01-01 00:00 UTC", "steps": 3}
    results = {
        **run,
        "cpu": cpu_description(),
        "torch": "2.x",
        "seed": 0,
        "datasets": {first.name: {**run, "label": first.label, "methods": methods}},
    }
    page = tmp_path / "srfmp.md"
    write_page(results, page)
    text = page.read_text()
    assert "`python scripts/compare_flows.py --steps 3`, 2026-01-01 00:00 UTC (S, S^2)." in text
    assert results["cpu"]["model_name"] in text
    assert text.count("| S, S^2 | 3 | RFMP |") == text.count("| S, S^2 | 3 | DP (DDIM) |") == len(FUNCTION_EVALUATIONS)
    assert "| S, S^2 | 3 | SRFMP | 2 | 100 | 86 | 0.80 | 0.90 | 10 | 1.50 |" in text
    assert "Not run yet" in text and f"{DATASETS[1].label}: RFMP" in text and f"{first.label}: RFMP;" not in text


def test_a_run_keeps_the_other_datasets_of_the_results_file_with_the_run_that_measured_them(tmp_path):
    first, second = DATASETS[0].name, DATASETS[1].name
    earlier = {"command": "old", "date": "d0", "steps": 1500, "cpu": {}, "torch": "2.x", "seed": 0}
    earlier["datasets"] = {name: {"label": name, "methods": {"rfmp": {}}} for name in (first, second)}
    results_file = tmp_path / "results.json"
    results_file.write_text(json.dumps(earlier))
    run = {"command": "new", "date": "d1", "steps": 5000, "cpu": {}, "torch": "2.x", "seed": 0}
    results = merged_results(results_file, run, [second])
    assert results["datasets"][first] == {"command": "old", "date": "d0", "steps": 1500, **earlier["datasets"][first]}
    assert results["datasets"][second]["methods"] == {} and results["datasets"][second]["steps"] == 5000
    assert results["command"] == "new" and list(results["datasets"]) == [first, second]


def test_each_number_of_training_steps_trains_and_evaluates_in_its_own_folder(tmp_path):
    experiment, method = DATASETS[0], METHODS[0]
    short, long = (method_directory(tmp_path, experiment, method, steps) for steps in (1500, 5000))
    assert short != long and short.parent == long.parent == tmp_path / experiment.name
