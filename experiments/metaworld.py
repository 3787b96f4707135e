"""The MetaWorld benchmark: RFMP against LeRobot's diffusion policy (DP) on MetaWorld tasks, from MetaWorld's
scripted experts, state-based (`scripts/benchmark_metaworld.py`), and Stable RFMP (SRFMP) on RFMP's config.

Per task: `lerobot-rfmp-record-metaworld` records the expert's successful episodes from seeds 0, 1, ... (DP's copy
adds `observation.environment_state`: the same episodes), `lerobot-train` trains each method (`METHODS`) with its
policy's config (`configs/rfmp_metaworld.json`, `configs/diffusion_metaworld.json`) and its flags, `lerobot-eval`
evaluates each on the `metaworld_state` environment from seeds `EVAL_START_SEED` on, which no recording used
(checked), at the config's sampling settings and at the method's `FUNCTION_EVALUATIONS` (SRFMP's one-step solve),
and one process times the replanning step (`predict_action_chunk` at batch size 1) of every evaluation's settings
side by side on the same observation. After every task `results.json` covers the finished ones and `--page`
writes the results section of docs/metaworld.md from it (`--from-results` from an earlier run's). An interrupted
training resumes from its last checkpoint with `lerobot-train --resume=true`; a finished step is not redone, so the
whole benchmark resumes where it stopped; `--retime` only times the finished tasks' replans again (the timing is the
most load-sensitive number). `--quick` runs the pipeline on tiny budgets: its numbers mean nothing.
"""

import argparse
import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from experiments import pages
from experiments.commands import lerobot_train_command, run_command
from experiments.definitions import CONFIGS_DIR, LABELS, POLICIES, Method, checkpoint_path
from experiments.inference_benchmark import environment, uptime

EVAL_START_SEED = 100_000
"""The seed of the first evaluation episode (`lerobot-eval --seed`); the next ones count up."""
SAMPLING_SETTINGS_FILE = "sampling_settings.json"
"""Written beside an evaluation's `eval_info.json`: the sampling settings it ran with (`sampling_settings`)."""
OBS_TYPES = {"rfmp": "state", "diffusion": "environment_state_agent_pos"}
"""The environment's `obs_type` giving each policy what its dataset gave it."""
METHODS = {
    method.name: method
    for method in (
        Method("rfmp", LABELS["rfmp"], "rfmp"),
        Method("diffusion", LABELS["diffusion"], "diffusion"),
        Method("srfmp", "SRFMP", "rfmp", {"policy.flow_type": "srfmp"}),
    )
}
"""The policies the benchmark can train (`--policies`): each on its LeRobot policy's config file with its flags."""
FUNCTION_EVALUATIONS = {"srfmp": (1,)}
"""The numbers of function evaluations a method is evaluated at besides its config file's sampling settings."""
PAGE_SECTION = "metaworld-results"  # the section of docs/metaworld.md that `--page` writes
SCRIPT = "scripts/benchmark_metaworld.py"


@dataclass(frozen=True)
class MetaWorldBudget:
    """What one task costs.

    Args:
        demonstrations: Successful expert episodes to record.
        eval_episodes: `lerobot-eval` episodes per policy.
        eval_batch_size: Environments `lerobot-eval` steps together.
        steps: Training steps of every policy; None keeps the configs'.
        batch_size: Training batch size of every policy; None keeps the configs'.
        episode_length: Evaluation episode length; None keeps the task's `max_path_length`.
        timing_repeats: Timed replans per policy.
    """

    demonstrations: int = 50
    eval_episodes: int = 50
    eval_batch_size: int = 10
    steps: int | None = None
    batch_size: int | None = None
    episode_length: int | None = None
    timing_repeats: int = 50


QUICK_BUDGET = MetaWorldBudget(
    demonstrations=3, eval_episodes=2, eval_batch_size=2, steps=10, batch_size=2, episode_length=40, timing_repeats=3
)


def config_path(policy: str) -> Path:
    return CONFIGS_DIR / f"{policy}_metaworld.json"


def sampling_settings(policy: str) -> dict:
    """The sampling settings in the policy's config file (RFMP's `SAMPLING_SETTINGS`): a trained policy takes them at
    any time, so the evaluation and the timing apply the file's, and a changed one is measured without training
    again. Empty for DP."""
    from lerobot_rfmp.policy.configuration_rfmp import SAMPLING_SETTINGS

    if policy != "rfmp":
        return {}
    settings = json.loads(config_path(policy).read_text())["policy"]
    return {name: value for name, value in settings.items() if name in SAMPLING_SETTINGS}


def _cli_value(value) -> str:
    """A config value as LeRobot's command line takes it: true, false and null for booleans and None."""
    return json.dumps(value) if isinstance(value, bool) or value is None else str(value)


def record_dataset(task: str, policy: str, budget: MetaWorldBudget, data_dir: Path, logs: Path) -> tuple[str, Path]:
    """Record the policy's dataset of `task` under `data_dir` unless it is there; its repo id and root."""
    name = f"metaworld_{task}" + ("_envstate" if policy == "diffusion" else "")
    root = data_dir / name
    if not (root / "meta" / "info.json").exists():
        shutil.rmtree(root, ignore_errors=True)
        command = ["lerobot-rfmp-record-metaworld", "--task", task, "--episodes", str(budget.demonstrations)]
        command += ["--root", str(root), "--repo-id", f"local/{name}"]
        run_command(command + (["--environment-state"] if policy == "diffusion" else []), logs / f"record_{name}.log")
    return f"local/{name}", root


def evaluation_seeds(root: Path, budget: MetaWorldBudget) -> list[int]:
    """The evaluation's seeds; raises ValueError if the recording at `root` used any of them."""
    from lerobot_rfmp.metaworld.record import recorded_seeds

    seeds = list(range(EVAL_START_SEED, EVAL_START_SEED + budget.eval_episodes))
    shared = sorted(set(seeds) & set(recorded_seeds(root)))
    if shared:
        raise ValueError(f"The recording at {root} used evaluation seeds: got {shared[:5]}...")
    return seeds


def train(
    task: str, method: Method, repo_id: str, root: Path, run_dir: Path, budget: MetaWorldBudget, logs: Path
) -> float:
    """Train (or resume) the method's run unless its last checkpoint reached its steps; the training wall time,
    summed over the sittings that ran."""
    train_dir, wall_path = run_dir / "train", run_dir / "train_wall_s.json"
    sittings = json.loads(wall_path.read_text()) if wall_path.exists() else []
    last = checkpoint_path(run_dir)
    if last.exists():
        steps = json.loads((last / "train_config.json").read_text())["steps"]
        if json.loads((last.parent / "training_state" / "training_step.json").read_text())["step"] >= steps:
            return sum(sittings)
        command = ["lerobot-train", f"--config_path={last / 'train_config.json'}", "--resume=true"]
    else:
        shutil.rmtree(train_dir, ignore_errors=True)  # a sitting stopped before its first checkpoint
        flags = dict(method.train_flags)
        if budget.steps is not None:
            flags |= {"steps": budget.steps, "save_freq": budget.steps, "log_freq": budget.steps}
        if budget.batch_size is not None:
            flags["batch_size"] = budget.batch_size
        command = lerobot_train_command(
            train_dir, config_path=config_path(method.policy), dataset=(repo_id, root), flags=flags
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    sittings.append(run_command(command, logs / f"train_{task}_{method.name}_sitting{len(sittings)}.log"))
    wall_path.write_text(json.dumps(sittings))
    return sum(sittings)


def evaluation_name(method: Method, function_evaluations: int | None) -> str:
    """The name of a method's evaluation (its folder, its log, its row of `result.json`): the method's own at its
    config file's sampling settings, `<method>_nfe<n>` at `function_evaluations` n."""
    return method.name if function_evaluations is None else f"{method.name}_nfe{function_evaluations}"


def evaluate(
    task: str,
    method: Method,
    seeds: list[int],
    run_dir: Path,
    budget: MetaWorldBudget,
    logs: Path,
    function_evaluations: int | None = None,
) -> dict:
    """`lerobot-eval` of the run's checkpoint on the episodes of `seeds` (consecutive), unless done.

    Args:
        task: The MetaWorld task.
        method: The method the run trained.
        seeds: The episodes' seeds.
        run_dir: The run's directory; the evaluation goes to its `eval` folder (`eval_nfe<n>` at
            `function_evaluations` n).
        budget: The evaluation's batch size and episode length.
        logs: Where the command's log goes.
        function_evaluations: The network evaluations to sample with (`Method.evaluation_overrides` over the config
            file's sampling settings); None: the config file's.

    Returns:
        The sampling settings, the success rate, the success and seed of each episode, the evaluation's wall time.
    """
    name = evaluation_name(method, function_evaluations)
    eval_dir = run_dir / ("eval" if function_evaluations is None else f"eval_nfe{function_evaluations}")
    info_path = eval_dir / "eval_info.json"
    if not info_path.exists():
        shutil.rmtree(eval_dir, ignore_errors=True)
        command = [
            "lerobot-eval",
            f"--policy.path={checkpoint_path(run_dir)}",
            "--policy.device=cpu",
            "--env.type=metaworld_state",
            f"--env.task={task}",
            f"--env.obs_type={OBS_TYPES[method.policy]}",
            "--env.render_mode=null",
            f"--eval.n_episodes={len(seeds)}",
            f"--eval.batch_size={min(budget.eval_batch_size, len(seeds))}",
            "--eval.use_async_envs=false",
            f"--seed={seeds[0]}",
            f"--output_dir={eval_dir}",
        ]
        if budget.episode_length is not None:
            command.append(f"--env.episode_length={budget.episode_length}")
        settings = sampling_settings(method.policy)
        if function_evaluations is not None:
            settings |= method.evaluation_overrides(function_evaluations)
        command += [f"--policy.{field}={_cli_value(value)}" for field, value in settings.items()]
        run_command(command, logs / f"eval_{task}_{name}.log")
        (eval_dir / SAMPLING_SETTINGS_FILE).write_text(json.dumps(settings))
    settings_path = eval_dir / SAMPLING_SETTINGS_FILE
    info = json.loads(info_path.read_text())
    return {
        # None for an evaluation from before the settings were written down (the checkpoint's own then).
        "sampling_settings": json.loads(settings_path.read_text()) if settings_path.exists() else None,
        "pc_success": info["overall"]["pc_success"],
        "n_episodes": info["overall"]["n_episodes"],
        "eval_s": info["overall"]["eval_s"],
        # lerobot-eval seeds episode k with --seed + k.
        "successes": info["per_task"][0]["metrics"]["successes"],
        "seeds": seeds,
    }


def time_task_replans(task: str, output_dir: Path, runs: dict[str, dict], budget: MetaWorldBudget) -> dict[str, dict]:
    """Each evaluation's replanning time at batch size 1, in this one process, on the first observation of the first
    evaluation episode: the evaluations in turns (`inference_timing.time_replans`, `timing_repeats` rounds), so that a
    ratio of their times does not move with the machine's load.

    Args:
        task: The MetaWorld task.
        output_dir: The benchmark's output directory.
        runs: The task's evaluations by name, as `result.json` keeps them: each with its method and the sampling
            settings it ran with, which its timing applies to the method's checkpoint.
        budget: The timing's rounds.
    """
    from experiments.evaluation import observation_frame
    from experiments.inference_timing import time_replans
    from experiments.rollouts import load_policy
    from lerobot_rfmp.envs.metaworld_env import MetaWorldStateEnv

    prepared = {}
    for name, run in runs.items():
        method = METHODS[run["method"]]
        env = MetaWorldStateEnv(task, obs_type=OBS_TYPES[method.policy], render_mode=None)
        observation, _ = env.reset(seed=EVAL_START_SEED)
        env.close()
        checkpoint = checkpoint_path(output_dir / "runs" / task / method.name)
        loaded = load_policy(checkpoint, "cpu", overrides=run["sampling_settings"])
        prepared[name] = (loaded.policy, observation_frame(loaded, observation))
    timings = time_replans(prepared, rounds=budget.timing_repeats, warmup=3)
    return {
        name: {
            **{key: value for key, value in timing.to_dict().items() if key != "times_ms"},
            "num_parameters": sum(p.numel() for p in prepared[name][0].parameters() if p.requires_grad),
        }
        for name, timing in timings.items()
    }


def sampler(policy_config: dict) -> str:
    """How a checkpoint's policy config samples, e.g. "euler, 5 steps": RFMP's `ode_solver` and `ode_steps` (one
    function evaluation per Euler step), DP's `noise_scheduler_type` and `num_inference_steps`."""
    if policy_config["type"] == "rfmp":
        solver, steps = policy_config["ode_solver"], policy_config["ode_steps"]
        if solver == "dopri5":
            return solver  # adaptive: no fixed number of steps
    else:
        solver, steps = policy_config["noise_scheduler_type"], policy_config["num_inference_steps"]
    return f"{solver}, {steps} step{'s' if steps != 1 else ''}"


def _now() -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())


def run_task(task: str, methods: list[str], output_dir: Path, budget: MetaWorldBudget) -> dict:
    """Record, train, evaluate and time the methods on `task` unless its `result.json` exists; the result, with one
    entry per evaluation (`evaluation_name`)."""
    result_path = output_dir / "runs" / task / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    logs = output_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    result = {"task": task, "started": _now(), "budget": asdict(budget), "policies": {}}
    for method in map(METHODS.get, methods):
        run_dir = output_dir / "runs" / task / method.name
        repo_id, root = record_dataset(task, method.policy, budget, output_dir / "data", logs)
        seeds = evaluation_seeds(root, budget)
        train_wall_s = train(task, method, repo_id, root, run_dir, budget, logs)
        train_config = json.loads((checkpoint_path(run_dir) / "train_config.json").read_text())
        for function_evaluations in (None, *FUNCTION_EVALUATIONS.get(method.name, ())):
            evaluation = evaluate(task, method, seeds, run_dir, budget, logs, function_evaluations)
            result["policies"][evaluation_name(method, function_evaluations)] = {
                "method": method.name,
                "sampler": sampler(train_config["policy"] | (evaluation["sampling_settings"] or {})),
                "train_wall_s": train_wall_s,
                "train_steps": train_config["steps"],
                "batch_size": train_config["batch_size"],
                **evaluation,
            }
    timings = time_task_replans(task, output_dir, result["policies"], budget)
    for name, timing in timings.items():
        result["policies"][name]["replan"] = timing
    result["finished"] = _now()
    result_path.write_text(json.dumps(result, indent=1))
    return result


def retime_task(task: str, output_dir: Path, budget: MetaWorldBudget) -> dict:
    """Time the replans of a finished task's policies again (`time_task_replans`, one process), e.g. once nothing else
    runs on the machine, and write them into its `result.json` (the earlier timing stays as `replan_before`); the
    result. Nothing else is redone."""
    result_path = output_dir / "runs" / task / "result.json"
    result = json.loads(result_path.read_text())
    runs = result["policies"]
    timings = time_task_replans(task, output_dir, runs, budget)
    for name, timing in timings.items():
        runs[name].setdefault("replan_before", runs[name]["replan"])
        runs[name]["replan"] = timing
    result_path.write_text(json.dumps(result, indent=1))
    return result


def markdown_table(results: list[dict]) -> str:
    """Success, training wall time and replan time per task and evaluation, and each flow's replan speed-up over DP
    on the same task."""
    lines = [
        "| task | policy | sampling | success % (episodes) | training min (steps x batch) | replan ms | DP / flow |",
        "|---|---|---|---|---|---|---|",
    ]
    for result in results:
        runs = result["policies"]
        for run in runs.values():
            method = METHODS[run["method"]]
            speedup = ""
            if method.policy == "rfmp" and "diffusion" in runs:
                speedup = f"{runs['diffusion']['replan']['median_ms'] / run['replan']['median_ms']:,.0f}x"
            lines.append(
                f"| {result['task']} | {method.label} | {run['sampler']} | {run['pc_success']:.0f} "
                f"({run['n_episodes']}) | {run['train_wall_s'] / 60:.1f} ({run['train_steps']} x "
                f"{run['batch_size']}) | {run['replan']['median_ms']:.2f} | {speedup} |"
            )
    return "\n".join(lines)


def mean_successes(results: list[dict]) -> dict[str, tuple[float, int]]:
    """Each evaluation's mean success over the tasks and the number of tasks it ran on."""
    successes: dict[str, list[float]] = {}
    for result in results:
        for name, run in result["policies"].items():
            successes.setdefault(name, []).append(run["pc_success"])
    return {name: (sum(values) / len(values), len(values)) for name, values in successes.items()}


def results_section(results: dict, result_file: Path, writer: dict, from_results: bool) -> str:
    """The measured section of docs/metaworld.md: who measured it (`pages.measurement_paragraph`), when each task
    ran, the per-task table (`markdown_table`) and each evaluation's mean success over the tasks.

    Args:
        results: The contents of the benchmark's `results.json`.
        result_file: That file.
        writer: `inference_benchmark.environment` of the command writing the section.
        from_results: Whether the section is written from an existing result file.
    """
    tasks = results["results"]
    runs = {name: run for result in tasks for name, run in result["policies"].items()}
    finished = sorted(result["finished"] for result in tasks if "finished" in result)
    means = [
        f"{METHODS[runs[name]['method']].label} ({runs[name]['sampler']}) {mean:.1f} % over {count} "
        + ("task" if count == 1 else "tasks")
        for name, (mean, count) in mean_successes(tasks).items()
    ]
    paragraphs = [
        pages.measurement_paragraph(results, result_file, writer, from_results),
        (
            (f"Tasks finished from {finished[0]} to {finished[-1]}" if finished else "No task finished")
            + (" (`--quick`: tiny budgets, the numbers mean nothing)" if results["quick"] else "")
            + ". Each flow's sampling is `--policy.ode_solver` with `--policy.ode_steps` steps, one function "
            "evaluation (NFE) per Euler step; DP samples with its config's scheduler. Success over the evaluation "
            "episodes of seeds from 100000 on, training wall time summed over its sittings, replan median of "
            "`predict_action_chunk` at batch size 1, the evaluations of a task timed in turns in one process."
        ),
        markdown_table(tasks),
        "Mean success: " + "; ".join(means) + ".",
    ]
    pending = [task for task in results.get("tasks", []) if task not in {result["task"] for result in tasks}]
    if pending:
        paragraphs.append(f"Not run yet (the same command resumes where it stopped): {', '.join(pending)}.")
    return "\n\n".join(paragraphs)


def main(argv: list[str] | None = None) -> None:
    from lerobot_rfmp.metaworld.tasks import MT10_TASKS, check_task

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, help="datasets, checkpoints, evaluations, results.json")
    parser.add_argument("--tasks", nargs="+", default=list(MT10_TASKS), help="MetaWorld tasks (default: MT10's)")
    parser.add_argument("--policies", nargs="+", choices=list(METHODS), default=list(POLICIES))
    parser.add_argument("--quick", action="store_true", help="tiny budgets: checks the pipeline, numbers mean nothing")
    parser.add_argument(
        "--retime", action="store_true", help="only time the replans of the finished tasks again (`retime_task`)"
    )
    args = pages.parse_arguments(parser, argv, PAGE_SECTION, ("--output-dir",), results_section, SCRIPT)
    if args is None:
        return
    try:
        for task in args.tasks:
            check_task(task)
    except ValueError as error:
        parser.error(str(error))
    unfinished = [task for task in args.tasks if not (args.output_dir / "runs" / task / "result.json").exists()]
    if args.retime and unfinished:
        parser.error(f"--retime times finished tasks only; {unfinished} have no result.json under {args.output_dir}.")
    budget = QUICK_BUDGET if args.quick else MetaWorldBudget()
    args.output_dir.mkdir(parents=True, exist_ok=True)
    summary = {"tasks": args.tasks, "quick": args.quick, "environment": environment(pages.command_line(SCRIPT, argv))}
    summary["uptime"] = [("start", uptime())]
    for k, task in enumerate(args.tasks, 1):
        print(f"[{k}/{len(args.tasks)}] {task}", flush=True)
        if args.retime:
            retime_task(task, args.output_dir, budget)
        else:
            run_task(task, args.policies, args.output_dir, budget)
        summary["uptime"].append((f"after {task}", uptime()))
        write_results(summary, args.output_dir, args.page)


def write_results(summary: dict, output_dir: Path, page: Path | None) -> None:
    """Write `results.json` (`summary` with every finished task under `output_dir`, also those of earlier
    invocations) and `table.md`, and with `page` replace its section by `results_section`: after every task, so that
    an interrupted run's page shows what it finished."""
    results = [json.loads(p.read_text()) for p in sorted((output_dir / "runs").glob("*/result.json"))]
    table = markdown_table(results)
    result_file = output_dir / "results.json"
    result_file.write_text(json.dumps(summary | {"results": results}, indent=1))
    (output_dir / "table.md").write_text(table + "\n")
    print(f"{table}\n\nWrote {result_file} and table.md.", flush=True)
    if page is not None:
        stored = json.loads(result_file.read_text())
        pages.write_section(page, PAGE_SECTION, results_section(stored, result_file, stored["environment"], False))
        print(f"Wrote the section {PAGE_SECTION} of {page}", flush=True)
