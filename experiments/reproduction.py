"""Reproduce the RFMP paper's experiments with RFMP and LeRobot's diffusion policy (DP) on the same LASA data, the
same metric code (`lerobot_rfmp.metrics`) and the same machine: Tables I-IV and Figs. 1, 2, 3 and 5 of Braun et al.

Experiments (T_e = T_a / 2 everywhere, as in the paper; `TABLES` lists them): "trajectory" (Table I, Fig. 2),
"horizon" (Table II, Fig. 3) and "visuomotor" (Table IV, Fig. 5); Table III times one prediction step of each
trained policy at batch size 1, Fig. 1 draws RFMP's learned flows from the base distribution.

Every (experiment, policy, seed) run trains with `lerobot-train` and the configs under `configs/`, then rolls out
from the demonstrations' starts (DTWD) and from random nearby starts (generalization, jerkiness). A finished run
keeps its `result.json` and is not redone: an interrupted reproduction resumes where it stopped. `--quick` runs one
experiment per table (or those given) on `QUICK_BUDGET`: it checks the whole pipeline, its numbers mean nothing.
`--page` writes the tables of the chosen experiments into a page's section `reproduction-results`
(`reproduction_section`), after the runs or, with `--from-results`, from an earlier run's `results.json`.
"""

import argparse
import json
import shutil
import time
from dataclasses import asdict
from pathlib import Path

from experiments import pages
from experiments.commands import run_command
from experiments.definitions import (
    PAPER_SAMPLING,
    POLICIES,
    QUICK_BUDGET,
    QUICK_EXPERIMENTS,
    TABLES,
    Budget,
    Experiment,
    checkpoint_path,
    observation_type,
    prepare_dataset,
    run_directory,
    train_command,
)
from experiments.figures import plot_flows, plot_rollouts
from experiments.inference_benchmark import uptime
from experiments.summary import summarize, targets
from experiments.tables import paper_tables

PAGE_SECTION = "reproduction-results"  # the section of a docs page that `--page` writes
SCRIPT = "scripts/reproduce_paper.py"


def evaluate_run(checkpoint: Path, policy: str, experiment: Experiment, seed: int, budget: Budget, device: str) -> dict:
    """Rollouts from the demonstrations' and from random starts with their metrics, and the inference time; RFMP
    also at the paper's sampling and, on R^2, with the paper's adaptive solver.

    Args:
        checkpoint: The run's checkpoint directory.
        policy: "rfmp" or "diffusion".
        experiment: The experiment (shape, variant, inputs).
        seed: The run's seed index, which picks the rollouts' seeds.
        budget: The starts, episode length and timing repeats.
        device: The policies' device.
    """
    from experiments.evaluation import evaluate_rollouts, time_prediction_step
    from experiments.rollouts import load_policy
    from lerobot_rfmp.lasa import load_demonstrations

    demonstrations = load_demonstrations(experiment.shape, experiment.variant)
    n_demo_starts = budget.demo_starts or demonstrations.n_demos
    starts = {
        "demo": [seed * demonstrations.n_demos + k for k in range(n_demo_starts)],
        "random": [10_000 + seed * budget.random_starts + k for k in range(budget.random_starts)],
    }
    obs_type = observation_type(policy, experiment)
    options = {"obs_type": obs_type, "episode_length": budget.episode_length}

    loaded = load_policy(checkpoint, device)
    result = {"num_parameters": sum(p.numel() for p in loaded.policy.parameters() if p.requires_grad)}
    result |= evaluate_rollouts(loaded, demonstrations, starts, **options)
    if policy == "rfmp":
        result["sampling_temperature"] = loaded.policy.config.sampling_temperature
        paper_sampling = load_policy(checkpoint, device, overrides={"sampling_temperature": 1.0})
        result[PAPER_SAMPLING] = evaluate_rollouts(paper_sampling, demonstrations, starts, **options)
    if policy == "rfmp" and experiment.variant == "euclidean":
        # The paper's solver on the same checkpoint, for the 10-step fixed solver against dopri5.
        adaptive = load_policy(checkpoint, device, overrides={"ode_solver": "dopri5"})
        evaluated = evaluate_rollouts(adaptive, demonstrations, {"demo": starts["demo"]}, **options)
        result["demo"]["dtwd_dopri5"] = [m["dtwd"] for m in evaluated["demo"]["metrics"]]
    result["inference"] = time_prediction_step(
        loaded, shape=experiment.shape, variant=experiment.variant, obs_type=obs_type, repeats=budget.timing_repeats
    )
    return result


def run_experiment(
    experiment: Experiment, policy: str, seed: int, output_dir: Path, budget: Budget, device: str
) -> dict:
    """Train and evaluate one run unless its `result.json` exists; the run's result."""
    run_dir = run_directory(output_dir, experiment, policy, seed)
    result_path = run_dir / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    logs = output_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    repo_id, root = prepare_dataset(policy, experiment, output_dir / "data", logs)
    train_dir = run_dir / "train"
    checkpoint = checkpoint_path(run_dir)
    timing_path = run_dir / "train_wall_s.json"
    if not checkpoint.exists():
        shutil.rmtree(train_dir, ignore_errors=True)
        run_dir.mkdir(parents=True, exist_ok=True)
        log = logs / f"train_{experiment.name}_{policy}_seed{seed}.log"
        wall = run_command(train_command(policy, experiment, seed, repo_id, root, train_dir, budget, device), log)
        timing_path.write_text(json.dumps(wall))
    result = {"experiment": asdict(experiment), "policy": policy, "seed": seed}
    result["train_wall_s"] = json.loads(timing_path.read_text()) if timing_path.exists() else None
    train_config = json.loads((checkpoint / "train_config.json").read_text())
    result["train_steps"], result["batch_size"] = train_config["steps"], train_config["batch_size"]
    result |= evaluate_run(checkpoint, policy, experiment, seed, budget, device)
    result_path.write_text(json.dumps(result))
    return result


def write_report(results: list[dict], output_dir: Path, quick: bool) -> dict:
    """`tables.md` and the figures of the given runs; returns the report of `results.json`: summary and targets."""
    summary = summarize(results)
    report = {"summary": summary, "targets": targets(summary), "quick": quick}
    (output_dir / "tables.md").write_text(paper_tables(summary))
    plot_flows(results, output_dir, output_dir / "fig1_flows.png")
    for figure, table, title in (
        ("fig2_trajectory.png", "trajectory", "Trajectory-based RFMP (top) and DP (bottom)"),
        ("fig3_horizon.png", "horizon", "Prediction horizons T_a = 2, 4, 8"),
        ("fig5_visuomotor.png", "visuomotor", "Visuomotor RFMP (top) and DP (bottom)"),
    ):
        plot_rollouts(results, TABLES[table], output_dir / figure, title)
    return report


def reproduction_section(results: dict, result_file: Path, writer: dict, from_results: bool) -> str:
    """The measured section of a page: who measured it (`pages.measurement_paragraph`), what ran, and the tables
    (`tables.paper_tables`) of the tables of `TABLES` that hold a chosen experiment.

    Args:
        results: A `results.json` of `main`: "summary", "quick", and where recorded "settings" (the chosen
            experiments, policies, seeds, budget, device), "environment" and "uptime".
        result_file: The file `results` was read from or written to.
        writer: `inference_benchmark.environment` of the command writing the section.
        from_results: Whether the section is written from an existing result file.
    """
    settings = results.get("settings")
    chosen = set(settings["experiments"]) if settings else set(results["summary"])
    tables = tuple(name for name, experiments in TABLES.items() if chosen & {e.name for e in experiments})
    described = (
        "The run's settings are not recorded in its result file."
        if settings is None
        else (
            f"Experiments {', '.join(settings['experiments'])}; policies {', '.join(settings['policies'])}; seeds "
            f"{', '.join(map(str, settings['seeds']))}; device {settings['device']}; budget "
            + ", ".join(f"`{key}` {value}" for key, value in settings["budget"].items())
            + " (None: the configs' training settings, every demonstration start, the environment's episode length)."
        )
    )
    if results["quick"]:
        described += " `--quick`: tiny budgets that check the pipeline; the numbers mean nothing."
    described += (
        " The tables pool the finished runs of these experiments under the output directory; a policy without one"
        " is n/a."
    )
    paragraphs = [pages.measurement_paragraph(results, result_file, writer, from_results), described]
    return "\n\n".join([*paragraphs, paper_tables(results["summary"], tables).strip("\n")])


def choose_experiments(choices: list[str] | None, quick: bool) -> list[Experiment]:
    """The experiments of the given tables or names, in order and each once; by default all of them, or
    `QUICK_EXPERIMENTS` when quick. Raises ValueError on an unknown name."""
    all_experiments = {e.name: e for table in TABLES.values() for e in table}
    if choices is None:
        chosen = QUICK_EXPERIMENTS if quick else [e for table in TABLES.values() for e in table]
    else:
        chosen = []
        for choice in choices:
            if choice not in TABLES and choice not in all_experiments:
                raise ValueError(
                    f"unknown experiment {choice!r}: use {list(TABLES)} or one of {sorted(all_experiments)}"
                )
            chosen += TABLES.get(choice, [all_experiments.get(choice)])
    return list(dict.fromkeys(chosen))  # T_a = 8 is in two tables


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path)
    parser.add_argument("--quick", action="store_true", help="one experiment per table on tiny budgets (minutes)")
    parser.add_argument(
        "--experiments",
        nargs="+",
        help=f"tables ({', '.join(TABLES)}) or experiment names; default: all (with --quick, one per table)",
    )
    parser.add_argument("--policies", nargs="+", choices=POLICIES, default=list(POLICIES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--steps", type=int, help="training steps of every run (default: the configs')")
    parser.add_argument("--batch-size", type=int, help="training batch size of every run (default: the configs')")
    args = pages.parse_arguments(parser, argv, PAGE_SECTION, ("--output-dir",), reproduction_section, SCRIPT)
    if args is None:
        return
    try:
        experiments = choose_experiments(args.experiments, args.quick)
    except ValueError as error:
        parser.error(str(error))
    budget = QUICK_BUDGET if args.quick else Budget(steps=args.steps, batch_size=args.batch_size)
    seeds = args.seeds[:1] if args.quick else args.seeds
    args.output_dir.mkdir(parents=True, exist_ok=True)
    runs = [(e, p, s) for e in experiments for p in args.policies for s in seeds]
    results, start = [], time.perf_counter()
    loads = [("before", uptime())]
    for k, (experiment, policy, seed) in enumerate(runs, 1):
        tic = time.perf_counter()
        print(f"[{k}/{len(runs)}] {experiment.name} {policy} seed {seed}", flush=True)
        results.append(run_experiment(experiment, policy, seed, args.output_dir, budget, args.device))
        print(
            f"[{k}/{len(runs)}] done in {time.perf_counter() - tic:.0f} s ({time.perf_counter() - start:.0f} s in all)",
            flush=True,
        )
    loads.append(("after", uptime()))
    # The report covers every finished run under the output directory, also those of earlier invocations.
    finished = [json.loads(p.read_text()) for p in sorted((args.output_dir / "runs").glob("*/*/*/result.json"))]
    report = write_report(finished, args.output_dir, args.quick)
    report["settings"] = {
        "experiments": [e.name for e in experiments],
        "policies": args.policies,
        "seeds": seeds,
        "device": args.device,
        "budget": asdict(budget),
    }
    report["uptime"] = loads
    result_file = args.output_dir / "results.json"
    pages.write_results(report, result_file, args.page, PAGE_SECTION, reproduction_section, SCRIPT, argv)
    print(f"Wrote tables.md and the figures beside it in {time.perf_counter() - start:.0f} s.")
