"""The RFMP / SRFMP comparison's command lines and its page, without training (the script's run is the measurement)."""

from pathlib import Path

from experiments.definitions import lasa_eval_command
from experiments.flow_comparison import FLOW_TYPES, FUNCTION_EVALUATIONS, cpu_description, write_page


def test_the_evaluation_command_sets_the_function_evaluations_of_the_checkpoint():
    command = lasa_eval_command(Path("ckpt"), "Sshape", "sphere", "demo", 7, 0, Path("out"), {"ode_steps": 2})
    assert command[0] == "lerobot-eval" and command[-1] == "--policy.ode_steps=2"
    assert {"--policy.path=ckpt", "--env.start=demo", "--eval.n_episodes=7", "--seed=0"} <= set(command)


def test_the_page_has_a_row_per_flow_and_function_evaluations_and_says_where_it_was_measured(tmp_path):
    evaluation = {
        "lerobot_eval_pc_success": 100.0,
        "rollouts_pc_success": 85.7,
        "dtwd_mean": 0.9,
        "dtwd_median": 0.8,
        "replan_ms": {"median_ms": 1.5},
    }
    flows = {
        flow: {
            "train_wall_s": 10.0,
            "evaluations": [{**evaluation, "function_evaluations": n} for n in FUNCTION_EVALUATIONS],
        }
        for flow in FLOW_TYPES
    }
    results = {
        "command": "python scripts/compare_flows.py --steps 3",
        "date": "2026-01-01 00:00 UTC",
        "cpu": cpu_description(),
        "torch": "2.x",
        "steps": 3,
        "seed": 0,
        "flows": flows,
    }
    page = tmp_path / "srfmp.md"
    write_page(results, page)
    text = page.read_text()
    assert "`python scripts/compare_flows.py --steps 3`" in text and results["cpu"]["model_name"] in text
    assert text.count("| RFMP |") == text.count("| SRFMP |") == len(FUNCTION_EVALUATIONS)
    assert "| SRFMP | 2 | 1 | 100 | 86 | 0.80 | 0.90 | 1.50 |" in text
