"""RFMP against Stable RFMP (`--policy.flow_type=srfmp`) on LASA S on S^2 at few function evaluations.

Both flows train with `lerobot-train` on the state-only dataset with the same config, seed and steps (16-action
chunks, 8 executed, as in the SRFMP paper), and each checkpoint is evaluated at every number of function evaluations
(`--policy.ode_steps`, Euler): `lerobot-eval` from the 7 demonstration starts gives the success; the same starts
rolled out in the same environment by `experiments.evaluation` give the DTWD to the demonstration a rollout starts
from, and `time_prediction_step` the time of one replan (`predict_action_chunk` at batch size 1). Results go to a
JSON file and a Markdown page written from it. A step whose output exists is skipped, so an interrupted run resumes.
"""

import argparse
import datetime
import json
import platform
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from experiments.commands import check_output_files, run_command
from experiments.definitions import (
    Budget,
    Experiment,
    checkpoint_path,
    lasa_eval_command,
    prepare_dataset,
    train_command,
)

FLOW_TYPES = ("rfmp", "srfmp")
FUNCTION_EVALUATIONS = (1, 2, 5, 10)
# SRFMP also integrated past its end time of 1, as in the paper's Table VII: (function evaluations, end time).
PAST_END = ((10, 1.6), (10, 3.0))
EXPERIMENT = Experiment("Sshape", "sphere", horizon=16)
DEMO_STARTS = 7
TIMING_REPEATS = 20


def train_flow(flow_type: str, output_dir: Path, data_dir: Path, steps: int, seed: int) -> dict:
    """Train one flow unless its checkpoint exists; its checkpoint and training wall time."""
    logs = output_dir / "logs"
    repo_id, root = prepare_dataset("rfmp", EXPERIMENT, data_dir, logs)
    run_dir = output_dir / flow_type
    train_dir = run_dir / "train"
    wall_time_file = run_dir / "train_wall_s.json"
    if not checkpoint_path(run_dir).exists():
        command = train_command("rfmp", EXPERIMENT, seed, repo_id, root, train_dir, Budget(steps=steps), "cpu")
        wall_time_file.parent.mkdir(parents=True, exist_ok=True)
        seconds = run_command([*command, f"--policy.flow_type={flow_type}"], logs / f"train_{flow_type}.log")
        wall_time_file.write_text(json.dumps(seconds))
    return {"checkpoint": str(checkpoint_path(run_dir)), "train_wall_s": json.loads(wall_time_file.read_text())}


def evaluate_flow(
    flow_type: str, checkpoint: Path, function_evaluations: int, output_dir: Path, integration_time: float = 1.0
) -> dict:
    """`lerobot-eval`'s success from the demonstration starts, the DTWD of the same rollouts run in this process and
    the replan time, with `ode_steps` set to `function_evaluations` (and, past 1, SRFMP's `srfmp_integration_time`
    to `integration_time`), unless the evaluation's `row.json` exists."""
    from experiments.evaluation import evaluate_rollouts, time_prediction_step
    from experiments.rollouts import load_policy
    from lerobot_rfmp.lasa import load_demonstrations

    overrides = {"ode_steps": function_evaluations}
    name = f"nfe{function_evaluations}"
    if integration_time != 1.0:
        overrides["srfmp_integration_time"] = integration_time
        name += f"_t{integration_time}"
    eval_dir = output_dir / flow_type / f"eval_{name}"
    row_file = eval_dir / "row.json"
    if row_file.exists():
        return json.loads(row_file.read_text())
    if not (eval_dir / "eval_info.json").exists():
        command = lasa_eval_command(
            checkpoint, EXPERIMENT.shape, EXPERIMENT.variant, "demo", DEMO_STARTS, 0, eval_dir, overrides
        )
        run_command(command, output_dir / "logs" / f"eval_{flow_type}_{name}.log")
    info = json.loads((eval_dir / "eval_info.json").read_text())
    loaded = load_policy(checkpoint, overrides=overrides)
    demonstrations = load_demonstrations(EXPERIMENT.shape, EXPERIMENT.variant)
    rollouts = evaluate_rollouts(loaded, demonstrations, {"demo": list(range(DEMO_STARTS))})["demo"]
    dtwd = [metrics["dtwd"] for metrics in rollouts["metrics"]]
    timing = time_prediction_step(
        loaded, shape=EXPERIMENT.shape, variant=EXPERIMENT.variant, obs_type="state", repeats=TIMING_REPEATS
    )
    row = {
        "function_evaluations": function_evaluations,
        "integration_time": integration_time,
        "lerobot_eval_pc_success": info["overall"]["pc_success"],
        "rollouts_pc_success": 100 * float(np.mean(rollouts["is_success"])),
        "dtwd_mean": float(np.mean(dtwd)),
        "dtwd_median": float(np.median(dtwd)),
        "replan_ms": timing,
    }
    row_file.write_text(json.dumps(row, indent=1))
    return row


def cpu_description() -> dict:
    """The CPU's model name and whether it computes bfloat16 (the avx512_bf16 or amx flags), from `lscpu`."""
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    fields = dict(line.split(":", 1) for line in lscpu.splitlines() if ":" in line)
    flags = fields.get("Flags", "").split()
    return {
        "model_name": fields.get("Model name", platform.processor()).strip(),
        "cpus": fields.get("CPU(s)", "").strip(),
        "avx512_bf16": "avx512_bf16" in flags,
        "amx": any(flag.startswith("amx") for flag in flags),
    }


def write_page(results: dict, page: Path) -> None:
    """The Markdown page of a comparison's results."""
    cpu = results["cpu"]
    columns = ("flow", "NFE", "end time", "success, lerobot-eval (%)", "success, own rollouts (%)", "DTWD median")
    columns += ("DTWD mean", "replan median (ms)")
    rows = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for flow_type in FLOW_TYPES:
        for row in results["flows"][flow_type]["evaluations"]:
            rows.append(
                f"| {flow_type.upper()} | {row['function_evaluations']} | {row.get('integration_time', 1.0):g} | "
                f"{row['lerobot_eval_pc_success']:.0f} | "
                f"{row['rollouts_pc_success']:.0f} | {row['dtwd_median']:.2f} | {row['dtwd_mean']:.2f} | "
                f"{row['replan_ms']['median_ms']:.2f} |"
            )
    training = ", ".join(
        f"{flow_type.upper()} {results['flows'][flow_type]['train_wall_s']:.0f} s" for flow_type in FLOW_TYPES
    )
    method = (
        "Stable RFMP (SRFMP, `--policy.flow_type=srfmp`, Ding et al., IEEE T-RO 2025, arXiv 2412.10855) against RFMP "
        "on LASA S on S^2 (state), both trained with `lerobot-train` on `configs/rfmp_lasa_sshape_sphere.json` with "
        f"16-action chunks, 8 executed per replan, {results['steps']} steps, seed {results['seed']}, and evaluated at "
        "each number of function evaluations (NFE, `--policy.ode_steps`, Euler) from the 7 demonstration starts: the "
        "success is `lerobot-eval`'s (`--seed=0`) and that of the same starts rolled out by the experiment itself, "
        "which also gives the DTWD to the demonstration a rollout starts from (normalized coordinates, "
        "[Metrics](metrics.md)). The replan time is one `predict_action_chunk` at batch size 1 (median of "
        f"{TIMING_REPEATS}). SRFMP integrates to `srfmp_integration_time` 1 with a first step of "
        "1 / `srfmp_position_gain` = 0.4; the rows with a later end time integrate SRFMP past it "
        "(`--policy.srfmp_integration_time`), which RFMP's solve, fixed to [0, 1], does not do. Both flows sample "
        "from the default wrapped Gaussian at the config's `sampling_temperature`."
    )
    machine = (
        f"Command: `{results['command']}`, {results['date']}; training: {training}. CPU: {cpu['model_name']} "
        f"({cpu['cpus']} CPUs, avx512_bf16: {'yes' if cpu['avx512_bf16'] else 'no'}, amx: "
        f"{'yes' if cpu['amx'] else 'no'}), shared with other jobs, torch {results['torch']}, one intra-op thread."
    )
    title = "# RFMP and Stable RFMP at few function evaluations"
    page.write_text("\n\n".join([title, method, machine, "\n".join(rows)]) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=Path("outputs/srfmp"), help="checkpoints, logs, evals")
    parser.add_argument("--data-dir", type=Path, default=Path("data"), help="where the converted dataset goes")
    parser.add_argument("--steps", type=int, default=1500, help="training steps of each flow")
    parser.add_argument("--seed", type=int, default=0, help="the training seed (lerobot-train's is 1000 + it)")
    parser.add_argument("--results", type=Path, default=Path("outputs/srfmp/results.json"))
    parser.add_argument("--page", type=Path, default=Path("docs/srfmp.md"), help="the Markdown page to write")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be at least 1. Got {args.steps}.")
    check_output_files(parser, {"--results": args.results, "--page": args.page})
    (args.output_dir / "logs").mkdir(parents=True, exist_ok=True)
    results = {
        "command": shlex.join(["python", *sys.argv]),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu_description(),
        "torch": torch.__version__,
        "steps": args.steps,
        "seed": args.seed,
        "flows": {},
    }
    for flow_type in FLOW_TYPES:
        results["flows"][flow_type] = train_flow(flow_type, args.output_dir, args.data_dir, args.steps, args.seed)
    for flow_type in FLOW_TYPES:
        checkpoint = Path(results["flows"][flow_type]["checkpoint"])
        settings = [(nfe, 1.0) for nfe in FUNCTION_EVALUATIONS] + (list(PAST_END) if flow_type == "srfmp" else [])
        results["flows"][flow_type]["evaluations"] = [
            evaluate_flow(flow_type, checkpoint, nfe, args.output_dir, end) for nfe, end in settings
        ]
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(json.dumps(results, indent=1))
    write_page(results, args.page)
    print(args.page.read_text())
