"""RFMP, Stable RFMP (`--policy.flow_type=srfmp`) and LeRobot's diffusion policy at few function evaluations, on the
LASA datasets of the paper's trajectory table and the pose.

Every method trains with `lerobot-train` on each dataset with the same seed and steps, 16-action chunks with 8
executed (as in the SRFMP paper), RFMP and SRFMP on the project's configs, DP on its baseline config
(`configs/diffusion_lasa_*.json`). Each checkpoint is evaluated at every number of function evaluations:
`--policy.ode_steps` (Euler) for the flows, DDIM's `--policy.num_inference_steps` for DP (trained with DDPM, sampled
with DDIM). `lerobot-eval` from the 7 demonstration starts gives the success; the same starts rolled out in the same
environment by `experiments.evaluation` give the DTWD to the demonstration a rollout starts from, and
`time_prediction_step` the time of one replan (`predict_action_chunk` at batch size 1). On the S^2 datasets SRFMP is
also trained from the uniform base distribution (`--policy.sphere_base_distribution=uniform`). Results go to a JSON
file and a Markdown page written from it after every method's evaluations: the flows on every dataset first, then
DP. A step whose output exists is skipped, so an interrupted run resumes. A results file of earlier runs keeps
the datasets this run does not train, each with the command and steps that measured it: datasets that need more
training steps run on their own (`--datasets ... --steps N`) into the same file and page.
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
    Method,
    checkpoint_path,
    lasa_eval_command,
    observation_type,
    prepare_dataset,
    train_command,
)

FUNCTION_EVALUATIONS = (1, 2, 5, 10)
RUN_KEYS = ("command", "date", "steps")  # what each dataset's entry keeps of the run that measured it
# In the order they run: the SRFMP paper's S^2 comparison first, then the rest of the trajectory table and the pose.
DATASETS = (
    Experiment("Sshape", "sphere", horizon=16),
    Experiment("Sshape", "euclidean", horizon=16),
    Experiment("Multi_L", "sphere", horizon=16),
    Experiment("Sshape", "pose", horizon=16),
    Experiment("WShape", "sphere", horizon=16),
)
DEMO_STARTS = 7
TIMING_REPEATS = 20


METHODS = (
    Method("rfmp", "RFMP", "rfmp", {"policy.flow_type": "rfmp"}),
    Method("srfmp", "SRFMP", "rfmp", {"policy.flow_type": "srfmp"}),
    Method("diffusion", "DP (DDIM)", "diffusion"),
    Method(
        "srfmp_uniform",
        "SRFMP, uniform base",
        "rfmp",
        {"policy.flow_type": "srfmp", "policy.sphere_base_distribution": "uniform"},
        sphere_only=True,
    ),
)


def methods_of(experiment: Experiment) -> list[Method]:
    """The methods compared on a dataset: the uniform base only where the actions lie on S^2."""
    return [method for method in METHODS if experiment.variant == "sphere" or not method.sphere_only]


def method_directory(output_dir: Path, experiment: Experiment, method: Method, steps: int) -> Path:
    """Where a method's training on a dataset for `steps` steps and its evaluations go."""
    return output_dir / experiment.name / f"{method.name}_{steps}_steps"


def train_method(
    method: Method, experiment: Experiment, output_dir: Path, data_dir: Path, steps: int, seed: int
) -> dict:
    """Train one method on one dataset unless its checkpoint exists; its checkpoint and training wall time."""
    logs = output_dir / "logs"
    repo_id, root = prepare_dataset(method.policy, experiment, data_dir, logs)
    run_dir = method_directory(output_dir, experiment, method, steps)
    wall_time_file = run_dir / "train_wall_s.json"
    if not checkpoint_path(run_dir).exists():
        budget = Budget(steps=steps, num_workers=0)
        command = train_command(method.policy, experiment, seed, repo_id, root, run_dir / "train", budget, "cpu")
        command += [f"--{key}={value}" for key, value in method.train_flags.items()]
        wall_time_file.parent.mkdir(parents=True, exist_ok=True)
        seconds = run_command(command, logs / f"train_{run_dir.parent.name}_{run_dir.name}.log")
        wall_time_file.write_text(json.dumps(seconds))
    return {"checkpoint": str(checkpoint_path(run_dir)), "train_wall_s": json.loads(wall_time_file.read_text())}


def evaluate_method(
    method: Method, experiment: Experiment, checkpoint: Path, function_evaluations: int, output_dir: Path, steps: int
) -> dict:
    """`lerobot-eval`'s success from the demonstration starts, the DTWD of the same rollouts run in this process and
    the replan time, sampling with `function_evaluations` network evaluations, unless the evaluation's `row.json`
    exists."""
    from experiments.evaluation import evaluate_rollouts, time_prediction_step
    from experiments.rollouts import load_policy
    from lerobot_rfmp.lasa import load_demonstrations

    overrides = method.evaluation_overrides(function_evaluations)
    obs_type = observation_type(method.policy, experiment)
    name = f"nfe{function_evaluations}"
    eval_dir = method_directory(output_dir, experiment, method, steps) / f"eval_{name}"
    row_file = eval_dir / "row.json"
    if row_file.exists():
        return json.loads(row_file.read_text())
    if not (eval_dir / "eval_info.json").exists():
        command = lasa_eval_command(
            checkpoint, experiment.shape, experiment.variant, "demo", DEMO_STARTS, 0, eval_dir, overrides
        )
        command.append(f"--env.obs_type={obs_type}")
        run_command(
            command, output_dir / "logs" / f"eval_{eval_dir.parent.parent.name}_{eval_dir.parent.name}_{name}.log"
        )
    info = json.loads((eval_dir / "eval_info.json").read_text())
    loaded = load_policy(checkpoint, overrides=overrides)
    demonstrations = load_demonstrations(experiment.shape, experiment.variant)
    starts = {"demo": list(range(DEMO_STARTS))}
    rollouts = evaluate_rollouts(loaded, demonstrations, starts, obs_type=obs_type)["demo"]
    dtwd = [metrics["dtwd"] for metrics in rollouts["metrics"]]
    timing = time_prediction_step(
        loaded, shape=experiment.shape, variant=experiment.variant, obs_type=obs_type, repeats=TIMING_REPEATS
    )
    row = {
        "function_evaluations": function_evaluations,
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


def merged_results(results_file: Path, run: dict, datasets: list[str]) -> dict:
    """The results of this run (`run`: its command, date, CPU, torch, steps and seed) over those kept in
    `results_file` from earlier runs: each dataset keeps the run it was measured by, and the datasets of this run
    start anew."""
    results = {**run, "datasets": {}}
    if results_file.exists():
        earlier = json.loads(results_file.read_text())
        for name, dataset in earlier["datasets"].items():
            # A dataset without its own run is from a file written before datasets kept theirs: the file's run.
            results["datasets"][name] = {**{key: earlier[key] for key in RUN_KEYS}, **dataset}
    experiments = {experiment.name: experiment for experiment in DATASETS}
    for name in datasets:
        results["datasets"][name] = {**{key: run[key] for key in RUN_KEYS}, "label": experiments[name].label}
        results["datasets"][name]["methods"] = {}
    return results


def write_page(results: dict, page: Path) -> None:
    """The Markdown page of a comparison's results: one row per dataset, method and number of evaluations."""
    cpu = results["cpu"]
    columns = ("dataset", "steps", "method", "NFE", "success, lerobot-eval (%)", "success, own rollouts (%)")
    columns += ("DTWD median", "DTWD mean", "training (s)", "replan median (ms)")
    rows = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    labels = {method.name: method.label for method in METHODS}
    for dataset in results["datasets"].values():
        for name, trained in dataset["methods"].items():
            for row in trained.get("evaluations", []):
                rows.append(
                    f"| {dataset['label']} | {dataset['steps']} | {labels[name]} | {row['function_evaluations']} | "
                    f"{row['lerobot_eval_pc_success']:.0f} | {row['rollouts_pc_success']:.0f} | "
                    f"{row['dtwd_median']:.2f} | {row['dtwd_mean']:.2f} | {trained['train_wall_s']:.0f} | "
                    f"{row['replan_ms']['median_ms']:.2f} |"
                )
    pending = [
        f"{experiment.label}: {method.label}"
        for experiment in DATASETS
        for method in methods_of(experiment)
        if not results["datasets"].get(experiment.name, {}).get("methods", {}).get(method.name, {}).get("evaluations")
    ]
    method = (
        "RFMP, Stable RFMP (SRFMP, `--policy.flow_type=srfmp`, Ding et al., IEEE T-RO 2025, arXiv 2412.10855) and "
        "LeRobot's diffusion policy (DP) on the LASA datasets, each trained with `lerobot-train` for the table's "
        f"steps, seed {results['seed']}, with 16-action chunks, 8 executed per replan: RFMP and "
        "SRFMP on `configs/rfmp_lasa_sshape_<variant>.json`, DP on `configs/diffusion_lasa_sshape_<variant>.json` "
        "(trained with DDPM). Each checkpoint is evaluated at each number of function evaluations (NFE): "
        "`--policy.ode_steps` (Euler) for the flows, `--policy.noise_scheduler_type=DDIM "
        "--policy.num_inference_steps` for DP, from the 7 demonstration starts: the success is `lerobot-eval`'s "
        "(`--seed=0`) and that of the same starts rolled out by the experiment itself, which also gives the DTWD to "
        "the demonstration a rollout starts from (normalized coordinates, [Metrics](metrics.md)). The training time "
        "is `lerobot-train`'s wall time; the replan time is one `predict_action_chunk` at batch size 1 (median of "
        f"{TIMING_REPEATS}). SRFMP integrates to `srfmp_integration_time` 1 with a first step of "
        "1 / `srfmp_position_gain` = 0.4 and trains a quarter of its pseudo-times at tau = 0, the only time a "
        "one-step solve evaluates the field (`--policy.srfmp_initial_time_share`, 0.25). The flows sample from the "
        'wrapped Gaussian at the config\'s `sampling_temperature`; "SRFMP, uniform base" trains and samples SRFMP '
        "from the uniform distribution on the sphere (`--policy.sphere_base_distribution=uniform`)."
    )
    runs: dict[tuple[str, str], list[str]] = {}
    for dataset in results["datasets"].values():
        runs.setdefault((dataset["command"], dataset["date"]), []).append(dataset["label"])
    commands = "; ".join(f"`{command}`, {date} ({' / '.join(labels)})" for (command, date), labels in runs.items())
    machine = (
        f"Commands: {commands}. CPU: {cpu['model_name']} ({cpu['cpus']} CPUs, "
        f"avx512_bf16: {'yes' if cpu['avx512_bf16'] else 'no'}, amx: {'yes' if cpu['amx'] else 'no'}), shared "
        f"with other jobs, torch {results['torch']}, one intra-op thread."
    )
    sections = ["# RFMP, Stable RFMP and DP at few function evaluations", method, machine, "\n".join(rows)]
    if pending:
        sections.append("Not run yet (the command resumes where it stopped): " + "; ".join(pending) + ".")
    page.write_text("\n\n".join(sections) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=Path("outputs/srfmp"), help="checkpoints, logs, evals")
    parser.add_argument("--data-dir", type=Path, default=Path("data"), help="where the converted datasets go")
    parser.add_argument("--steps", type=int, default=1500, help="training steps of every method on every dataset")
    parser.add_argument("--seed", type=int, default=0, help="the training seed (lerobot-train's is 1000 + it)")
    parser.add_argument(
        "--results",
        type=Path,
        default=Path("outputs/srfmp/results.json"),
        help="the results file; the datasets of earlier runs in it that this run does not train are kept",
    )
    parser.add_argument("--page", type=Path, default=Path("docs/srfmp.md"), help="the Markdown page to write")
    for flag, names, what in (
        ("--datasets", [experiment.name for experiment in DATASETS], "the datasets to run, in the order given"),
        (
            "--methods",
            [method.name for method in METHODS],
            "the methods to run; the others' results on them are dropped",
        ),
    ):
        parser.add_argument(flag, nargs="+", choices=names, default=names, help=f"{what} (by default all)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be at least 1. Got {args.steps}.")
    check_output_files(parser, {"--results": args.results, "--page": args.page})
    (args.output_dir / "logs").mkdir(parents=True, exist_ok=True)
    run = {
        "command": shlex.join(["python", *sys.argv]),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu_description(),
        "torch": torch.__version__,
        "steps": args.steps,
        "seed": args.seed,
    }
    results = merged_results(args.results, run, args.datasets)
    experiments = {experiment.name: experiment for experiment in DATASETS}
    # The flows on every dataset first: on the CPU a DP training costs many times a flow's.
    runs = [
        (experiments[name], method)
        for flows in (True, False)
        for name in args.datasets
        for method in methods_of(experiments[name])
        if (method.policy == "rfmp") == flows and method.name in args.methods
    ]
    for experiment, method in runs:
        trained = train_method(method, experiment, args.output_dir, args.data_dir, args.steps, args.seed)
        results["datasets"][experiment.name]["methods"][method.name] = trained
        checkpoint = Path(trained["checkpoint"])
        trained["evaluations"] = [
            evaluate_method(method, experiment, checkpoint, nfe, args.output_dir, args.steps)
            for nfe in FUNCTION_EVALUATIONS
        ]
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(json.dumps(results, indent=1))
        write_page(results, args.page)
    print(args.page.read_text())
