"""The success of visuomotor RFMP checkpoints from the LASA demonstration starts, from pixels, with `lerobot-eval`
(`scripts/evaluate_visuomotor.py`): the camera section of docs/visuomotor.md.

Each run is a checkpoint on a LASA shape and variant, evaluated by `lerobot-eval --env.obs_type=pixels` with the
cameras and image size of its dataset from every demonstration start at several `--seed`s (the seed changes the
policy's base samples). An evaluation whose `eval_info.json` exists is not run again, so an interrupted run resumes.
"""

import argparse
import json
import re
import time
from pathlib import Path

from experiments import pages
from experiments.commands import check_output_files, run_command
from experiments.definitions import lasa_eval_command
from experiments.inference_benchmark import uptime
from experiments.main_job import VARIANT_SYMBOLS
from lerobot_rfmp.lasa import ALL_VARIANTS, AVAILABLE_SHAPES, load_demonstrations

PAGE_SECTION = "visuomotor-camera-results"  # the section of docs/visuomotor.md that `--page` writes
SCRIPT = "scripts/evaluate_visuomotor.py"
# `lerobot-train`'s progress bar after an update: "Training:  40%|####  | 801/2000 [35:42<21:25, 1.07s/step]".
TRAINING_PROGRESS = re.compile(r"(\d+)/\d+ \[(\d+(?::\d+)+)<")


def eval_command(run: dict, settings: dict, seed: int, eval_dir: Path) -> list[str]:
    """The `lerobot-eval` command of `run` ({"checkpoint", "shape", "variant"}) from pixels at `seed`.

    Args:
        run: The checkpoint and its LASA shape and variant.
        settings: "cameras" (None: the environment's single camera), "image_size" (None: the environment's),
            "episode_length" (None: the environment's).
        seed: The evaluation's `--seed`.
        eval_dir: Its output directory.
    """
    n_episodes = load_demonstrations(run["shape"], run["variant"]).n_demos
    command = lasa_eval_command(
        Path(run["checkpoint"]), run["shape"], run["variant"], "demo", n_episodes, seed, eval_dir
    )
    command.append("--env.obs_type=pixels")
    if settings["cameras"] is not None:
        command.append(f"--env.cameras=[{','.join(settings['cameras'])}]")
    if settings["image_size"] is not None:
        command.append(f"--env.image_size={settings['image_size']}")
    if settings["episode_length"] is not None:
        command.append(f"--env.episode_length={settings['episode_length']}")
    return command


def checkpoint_step(checkpoint: Path) -> int | None:
    """The training step of a `lerobot-train` checkpoint (`.../pretrained_model`), from its `training_state`."""
    step_file = checkpoint.parent / "training_state" / "training_step.json"
    return json.loads(step_file.read_text())["step"] if step_file.is_file() else None


def training_wall_s(log: Path, step: int) -> float | None:
    """The time `lerobot-train`'s progress bar in `log` shows at `step` (from the start of that training run, not
    counting its set-up), in seconds; None if the log shows no such step."""
    text = log.read_text(errors="replace")
    elapsed = [elapsed for done, elapsed in TRAINING_PROGRESS.findall(text) if int(done) == step]
    if not elapsed:
        return None
    seconds = 0
    for part in elapsed[-1].split(":"):
        seconds = 60 * seconds + int(part)
    return float(seconds)


def evaluate_run(run: dict, settings: dict, output_dir: Path) -> dict:
    """`run` evaluated at every seed of `settings`, each unless `output_dir`/NAME/seedS/eval_info.json exists.

    Args:
        run: "name", "checkpoint", "shape", "variant" and "train_log" (its `lerobot-train` output, or None).
        settings: The evaluation's settings (`eval_command`) and "seeds".
        output_dir: Where the evaluations go.

    Returns:
        `run` with its checkpoint's "updates", "train_wall_s" (`training_wall_s`, or None), and per seed
        "pc_success_per_seed", "eval_wall_s" (None for an evaluation that was there) and "eval_dates" (the
        `eval_info.json`'s modification time).
    """
    run_dir = output_dir / run["name"]
    run_dir.mkdir(parents=True, exist_ok=True)
    evaluated = {"pc_success_per_seed": [], "eval_wall_s": [], "eval_dates": []}
    for seed in settings["seeds"]:
        eval_dir = run_dir / f"seed{seed}"
        info_file = eval_dir / "eval_info.json"
        wall_s = None
        if not info_file.exists():
            wall_s = run_command(eval_command(run, settings, seed, eval_dir), run_dir / f"seed{seed}.log")
        evaluated["pc_success_per_seed"].append(json.loads(info_file.read_text())["overall"]["pc_success"])
        evaluated["eval_wall_s"].append(wall_s)
        evaluated["eval_dates"].append(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(info_file.stat().st_mtime)))
    updates = checkpoint_step(Path(run["checkpoint"]))
    train_log = run["train_log"]
    train_wall_s = None if train_log is None or updates is None else training_wall_s(Path(train_log), updates)
    return {**run, "updates": updates, "train_wall_s": train_wall_s, **evaluated}


def camera_section(results: dict, result_file: Path, writer: dict, from_results: bool) -> str:
    """The camera section of docs/visuomotor.md: who measured it (`pages.measurement_paragraph`), the evaluation
    command, and a row per run: its dataset, updates, training wall time (from its log), success per seed, and per
    seed the `lerobot-eval` wall time or, for an evaluation that was there, when it was made.

    Args:
        results: The `results.json` of `main`: "settings", "runs", "environment", "uptime".
        result_file: The file `results` was read from or written to.
        writer: `inference_benchmark.environment` of the command writing the section.
        from_results: Whether the section is written from an existing result file.
    """
    settings, runs = results["settings"], results["runs"]
    seeds = " / ".join(map(str, settings["seeds"]))
    example = eval_command(runs[0], settings, settings["seeds"][0], Path("OUT") / runs[0]["name"] / "seed0")
    lines = [
        pages.measurement_paragraph(results, result_file, writer, from_results),
        "",
        f"Each evaluation (here the first run's at the first seed): `{' '.join(example)}`.",
        "",
        (
            f"| run | dataset | checkpoint | updates | `lerobot-train` wall (min) | success, demo starts (seeds {seeds}) | "
            "`lerobot-eval` wall (s), or when a kept evaluation was made |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    return "\n".join([*lines, *(run_row(run) for run in runs)])


def run_row(run: dict) -> str:
    """The table row of an evaluated run (`evaluate_run`)."""
    per_seed = run["pc_success_per_seed"]
    success = f"{sum(per_seed) / len(per_seed):.0f} ({' / '.join(f'{p:.0f}' for p in per_seed)})"
    evaluations = " / ".join(
        f"kept, {date}" if wall_s is None else f"{wall_s:.0f}"
        for wall_s, date in zip(run["eval_wall_s"], run["eval_dates"], strict=True)
    )
    updates = "n/a" if run["updates"] is None else run["updates"]
    train = "n/a" if run["train_wall_s"] is None else f"{run['train_wall_s'] / 60:.1f}"
    dataset = f"{run['shape']}, {VARIANT_SYMBOLS.get(run['variant'], run['variant'])}"
    return f"| {run['name']} | {dataset} | `{run['checkpoint']}` | {updates} | {train} | {success} | {evaluations} |"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run",
        nargs=4,
        action="append",
        metavar=("NAME", "CHECKPOINT", "SHAPE", "VARIANT"),
        help="a checkpoint (.../pretrained_model) on a LASA shape and variant; NAME names its row and directory",
    )
    parser.add_argument(
        "--train-log",
        nargs=2,
        action="append",
        default=[],
        metavar=("NAME", "LOG"),
        help="the lerobot-train output of run NAME: its wall time at the checkpoint's step goes to the table",
    )
    parser.add_argument("--output-dir", type=Path, help="NAME/seedS/eval_info.json, the logs, results.json")
    parser.add_argument("--cameras", nargs="+", help="the dataset's cameras (default: the environment's one)")
    parser.add_argument("--image-size", type=int, help="the cameras' size in pixels (default: the environment's)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="one evaluation per seed and run")
    parser.add_argument("--episode-length", type=int, help="control steps (default: the environment's)")
    args = pages.parse_arguments(parser, argv, PAGE_SECTION, ("--run", "--output-dir"), camera_section, SCRIPT)
    if args is None:
        return
    runs = [dict(zip(("name", "checkpoint", "shape", "variant"), run, strict=True)) for run in args.run]
    train_logs = dict(args.train_log)
    if unknown := set(train_logs) - {run["name"] for run in runs}:
        parser.error(f"--train-log names no --run: {sorted(unknown)}.")
    for run in runs:
        run["train_log"] = train_logs.get(run["name"])
    for run in runs:
        if run["shape"] not in AVAILABLE_SHAPES or run["variant"] not in ALL_VARIANTS:
            parser.error(
                f"--run {run['name']}: SHAPE must be one of {AVAILABLE_SHAPES}, VARIANT one of {ALL_VARIANTS}."
            )
        if not (Path(run["checkpoint"]) / "config.json").is_file():
            parser.error(f"--run {run['name']}: {run['checkpoint']} is not a checkpoint (no config.json).")
    check_output_files(parser, {"--output-dir": args.output_dir / "results.json"})
    settings = {
        "cameras": args.cameras,
        "image_size": args.image_size,
        "seeds": args.seeds,
        "episode_length": args.episode_length,
    }
    loads = [("before", uptime())]
    start = time.perf_counter()
    evaluated = [evaluate_run(run, settings, args.output_dir) for run in runs]
    loads.append(("after", uptime()))
    results = {
        "settings": settings,
        "runs": evaluated,
        "wall_s": time.perf_counter() - start,
        "uptime": loads,
    }
    pages.write_results(
        results, args.output_dir / "results.json", args.page, PAGE_SECTION, camera_section, SCRIPT, argv
    )
