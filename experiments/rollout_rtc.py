"""Real-time rollouts through `lerobot-rollout` on the simulated LASA robot, with and without real-time chunking, at
simulated inference times of 0 to 3 control steps (`scripts/rollout_rtc.py`).

Every run is one `lerobot-rollout --strategy.type=episodic` subprocess (through `logged_rollout`, which aligns the RTC
engine's left-over with the new chunk and keeps its per-chunk log) on `--robot.type=lasa_sim` from one start,
recording its episodes as a LeRobotDataset; the episodes are then read back from the dataset and measured against
the demonstrations with `lerobot_rfmp.metrics.rollout_metrics`, and success is the LASA environment's test at an
episode's last step.

Modes:
- "sync": LeRobot's synchronous engine (`--inference.type=sync`): `select_action` on every control step, inference
  blocking the loop, so a simulated inference time would only slow the loop down; run once, without one.
- "rtc": LeRobot's real-time chunking engine (`--inference.type=rtc`): chunks computed in a background thread from
  `predict_action_chunk(..., inference_delay, prev_chunk_left_over)`, each replacing the queue less the first
  `inference_delay` actions.
- "no_rtc": the same asynchronous engine with `--inference.rtc.enabled=false`: LeRobot appends every new chunk to
  the queue instead of replacing it (what LeRobot does without RTC).

The simulated inference time of k steps is a copy of the checkpoint whose postprocessor waits k / fps seconds per
chunk (`lerobot_rfmp.robots.simulated_inference`); the RTC engine then passes `inference_delay` k + 1 or more (the
run's log says which: "delays", see `chunk_log`).
"""

import argparse
import itertools
import json
import re
import shutil
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_STATE

from experiments.commands import run_command
from experiments.inference_benchmark import uptime
from experiments.pages import (
    measurement_paragraph,
    parse_arguments,
    write_results,
)
from lerobot_rfmp.envs.lasa_env import DEFAULT_EPISODE_LENGTH, STARTS, project_action
from lerobot_rfmp.lasa import ALL_VARIANTS, AVAILABLE_SHAPES, load_demonstrations
from lerobot_rfmp.metrics import jerk_ratio, rollout_metrics
from lerobot_rfmp.robots import LasaRobotConfig, lasa_environment, with_simulated_inference_time

MODES = ("sync", "rtc", "no_rtc")
PAGE_SECTION = "rollout-rtc-results"  # the section of docs/rollout.md that `--page` writes


def rtc_queue_settings(
    horizon: int, queue_threshold: int | None = None, execution_horizon: int | None = None
) -> tuple[int, int]:
    """The RTC engine's queue threshold and execution horizon for chunks of `horizon` actions.

    Args:
        horizon: The policy's chunk length.
        queue_threshold: The queue length at which a new chunk is asked for; None: half the chunk, so it can take
            up to that many steps to arrive.
        execution_horizon: The left-over rows passed on; None: the whole left-over (docs/rollout.md, "RTC settings
            for RFMP").

    Returns:
        The queue threshold and the execution horizon.
    """
    return (
        horizon // 2 if queue_threshold is None else queue_threshold,
        horizon if execution_horizon is None else execution_horizon,
    )


# The RTC engine's debug lines that `logged_rollout` keeps: one per chunk, and one per chunk merged with RTC (the
# actions dropped from its start).
_CHUNK_LINE = re.compile(r"RTC inference latency=")
_DELAY_LINE = re.compile(r"real_delay: (\d+)")
# The table's columns (row key, title, format); the rows' other metrics follow them.
_COLUMNS = (
    ("success", "success", ".0%"),
    ("dtwd", "DTWD", ".2f"),
    ("mean_squared_jerk", "mean sq. jerk", ".3g"),
    ("jerk_ratio", "jerk / demos'", ".3g"),
    ("jerk_ratio_after_first_chunk", "after the first chunk", ".3g"),
    ("ldlj", "LDLJ", ".2f"),
    ("fraction_on_manifold", "on manifold", ".1%"),
    ("largest_norm_deviation", "max norm dev.", ".1e"),
    ("frames_per_episode", "frames/episode", ".0f"),
    ("chunks_per_frame", "chunks/frame", ".2f"),
)


@dataclass
class RolloutSettings:
    """What every run shares.

    Args:
        checkpoint: The policy checkpoint directory (`.../pretrained_model`).
        shape, variant, start: The robot's LASA shape, variant and kind of start (`LasaRobotConfig`).
        episodes: Episodes per run (each from the run's start: `lerobot-rollout` brings the robot back between
            episodes).
        episode_length: Control steps per episode (the episode lasts episode_length / fps seconds of the control
            loop; fewer frames are recorded when the loop falls behind or the queue runs empty).
        queue_threshold: `--inference.queue_threshold`: the RTC engine asks for a new chunk once this many actions
            are left in its queue. None: half the checkpoint's horizon (`rtc_queue_settings`).
        execution_horizon: `--inference.rtc.execution_horizon`: the left-over chunk's length (zero-padded). None:
            the checkpoint's horizon.
        extra_args: More `lerobot-rollout` arguments for every run (e.g. `--policy.sampling_temperature=1`).
    """

    checkpoint: Path
    shape: str = "Sshape"
    variant: str = "euclidean"
    start: str = "demo"
    episodes: int = 1
    episode_length: int = DEFAULT_EPISODE_LENGTH
    queue_threshold: int | None = None
    execution_horizon: int | None = None
    extra_args: list[str] = field(default_factory=list)

    def __post_init__(self):
        self.queue_threshold, self.execution_horizon = rtc_queue_settings(
            self.horizon, self.queue_threshold, self.execution_horizon
        )

    @property
    def horizon(self) -> int:
        """The checkpoint's chunk length."""
        return json.loads((Path(self.checkpoint) / "config.json").read_text())["horizon"]

    def robot(self, seed: int) -> LasaRobotConfig:
        """The config of `lasa_sim` that starts from the start of `seed`."""
        return LasaRobotConfig(shape=self.shape, variant=self.variant, start=self.start, seed=seed)

    @property
    def fps(self) -> int:
        return load_demonstrations(self.shape, self.variant).fps


def rollout_arguments(
    settings: RolloutSettings, mode: str, seed: int, checkpoint: Path, root: Path, calibration_dir: Path
) -> list[str]:
    """The `lerobot-rollout` arguments of one run: `settings.episodes` episodes from the start of `seed`.

    Args:
        settings: The rollout's settings (shape, variant, episodes, RTC queue).
        mode: One of `MODES`: LeRobot's synchronous inference, its RTC engine, or the engine with RTC off.
        seed: The start of the episodes.
        checkpoint: The checkpoint to run (the settings' with a simulated inference time).
        root: The new directory the episodes are recorded to.
        calibration_dir: The simulated robot's calibration directory.

    Raises:
        ValueError: `mode` is not one of `MODES`.
    """
    if mode not in MODES:
        raise ValueError(f"`mode` must be one of {MODES}. Got {mode!r}.")
    fps = settings.fps
    arguments = [
        "--strategy.type=episodic",
        *robot_arguments(settings, seed, calibration_dir),
        f"--policy.path={checkpoint}",
        f"--fps={fps}",
        "--play_sounds=false",
        "--return_to_initial_position=false",
        "--dataset.repo_id=local/rollout_lasa",
        f"--dataset.root={root}",
        "--dataset.no_stamp=true",
        f"--dataset.fps={fps}",
        f"--dataset.num_episodes={settings.episodes}",
        f"--dataset.episode_time_s={settings.episode_length / fps}",
        "--dataset.reset_time_s=0",
        "--dataset.video=false",
        "--dataset.push_to_hub=false",
        f"--dataset.single_task={load_demonstrations(settings.shape, settings.variant).task}",
    ]
    if mode == "sync":
        arguments.append("--inference.type=sync")
    else:
        arguments += [
            "--inference.type=rtc",
            f"--inference.queue_threshold={settings.queue_threshold}",
            f"--inference.rtc.execution_horizon={settings.execution_horizon}",
        ]
        if mode == "no_rtc":
            arguments.append("--inference.rtc.enabled=false")
    return arguments + settings.extra_args


def robot_arguments(settings: RolloutSettings, seed: int, calibration_dir: Path) -> list[str]:
    """The `--robot.*` arguments of `lasa_sim` on the settings' shape and variant, from the start of `seed`."""
    return [
        "--robot.type=lasa_sim",
        f"--robot.shape={settings.shape}",
        f"--robot.variant={settings.variant}",
        f"--robot.start={settings.start}",
        f"--robot.seed={seed}",
        f"--robot.calibration_dir={calibration_dir}",
    ]


def recorded_episodes(root: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (states (N, D), actions (N, D)) of every episode of the LeRobotDataset at `root`, in frame order."""
    data = LeRobotDataset("local/rollout_lasa", root=root).hf_dataset.with_format("numpy")
    episode_index = np.asarray(data["episode_index"])
    states, actions = np.asarray(data[OBS_STATE]), np.asarray(data[ACTION])
    return [(states[episode_index == e], actions[episode_index == e]) for e in np.unique(episode_index)]


def episode_results(settings: RolloutSettings, seed: int, root: Path) -> list[dict]:
    """`measure_episode` of every episode recorded at `root` from the start of `seed`."""
    return [measure_episode(settings, seed, states, actions) for states, actions in recorded_episodes(root)]


def measure_episode(settings: RolloutSettings, seed: int, states: np.ndarray, actions: np.ndarray) -> dict:
    """The measures of one recorded episode. The path is the states and the position the last action moves to
    (projected as the robot does).

    Args:
        settings: The rollout's settings (shape, variant, horizon).
        seed: The episode's start.
        states: The observed states (N, D).
        actions: The actions sent (N, D).

    Returns:
        "success", "frames", the `rollout_metrics` against the demonstrations and the jerk ratio from the frame
        `horizon` on, "jerk_ratio_after_first_chunk": without the start, where the robot holds while the first
        chunk is computed and the RTC engine then drops as many of its rows as that took (a jump that depends on
        the first latency, not on the policy).
    """
    env = lasa_environment(settings.robot(seed))
    _, info = env.reset(seed=seed)
    demos = env.demos
    final = project_action(actions[-1], settings.variant, demos.dim)
    path = np.concatenate([states, final[None]]).astype(np.float64)
    metrics = rollout_metrics(path, actions, demos.positions, info["demo_index"], settings.variant, 1 / demos.fps)
    later = jerk_ratio(path[settings.horizon :], demos.positions, settings.variant, 1 / demos.fps)
    return {
        "success": env.reached_goal(final),
        "frames": len(states),
        **metrics,
        "jerk_ratio_after_first_chunk": later,
    }


def chunk_log(log: Path) -> dict:
    """From `logged_rollout`'s log: "chunks", the chunks computed, and, for the chunks merged with RTC, "dropped",
    the actions dropped from each chunk's start (its own latency in control steps, rounded up), and "delays", the
    `inference_delay` each chunk was computed with: LeRobot passes ceil(largest latency so far * fps), which is the
    largest of the earlier chunks' "dropped" (0 for the first). Both as {steps: chunks}."""
    text = log.read_text() if log.exists() else ""
    dropped = [int(d) for d in _DELAY_LINE.findall(text)]
    delays = [0, *itertools.accumulate(dropped, max)][: len(dropped)]
    return {
        "chunks": len(_CHUNK_LINE.findall(text)),
        "dropped": dict(sorted(Counter(dropped).items())),
        "delays": dict(sorted(Counter(delays).items())),
    }


def run_one(settings: RolloutSettings, mode: str, steps: int, seed: int, output_dir: Path) -> dict:
    """One `lerobot-rollout` run (cached in `output_dir/runs/`): its settings, its chunk log and its episodes."""
    name = f"{mode}_k{steps}_seed{seed}"
    result_file = output_dir / "runs" / f"{name}.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    checkpoint = output_dir / "checkpoints" / f"inference_steps_{steps}"
    if not checkpoint.exists():
        with_simulated_inference_time(settings.checkpoint, checkpoint, steps / settings.fps)
    root, logs = output_dir / "datasets" / name, output_dir / "logs"
    shutil.rmtree(root, ignore_errors=True)  # an interrupted run's dataset
    logs.mkdir(parents=True, exist_ok=True)
    chunks = logs / f"{name}.chunks.log"
    chunks.unlink(missing_ok=True)
    arguments = rollout_arguments(settings, mode, seed, checkpoint, root, output_dir / "calibration")
    wall_s = run_command(
        [sys.executable, "-m", "experiments.logged_rollout", str(chunks), *arguments],
        logs / f"{name}.log",
    )
    result = {
        "mode": mode,
        "inference_steps": steps,
        "seed": seed,
        "wall_s": wall_s,
        **chunk_log(chunks),
        "episodes": episode_results(settings, seed, root),
    }
    result_file.parent.mkdir(parents=True, exist_ok=True)
    result_file.write_text(json.dumps(result, indent=1))
    return result


def summarize(runs: list[dict]) -> list[dict]:
    """One row per (mode, inference steps): success rate, the means of the metrics over all episodes, the largest
    norm deviation of any action, frames per episode, the chunks per recorded frame and the RTC delays and dropped
    actions of all chunks (`chunk_log`)."""
    rows = []
    for mode, steps in dict.fromkeys((run["mode"], run["inference_steps"]) for run in runs):
        group = [run for run in runs if (run["mode"], run["inference_steps"]) == (mode, steps)]
        episodes = [episode for run in group for episode in run["episodes"]]
        delays, dropped = Counter(), Counter()
        for run in group:
            delays.update({int(d): n for d, n in run["delays"].items()})
            dropped.update({int(d): n for d, n in run["dropped"].items()})
        frames = sum(episode["frames"] for episode in episodes)
        # The metrics every episode has (runs cached by an earlier version may lack newer ones).
        metrics = set.intersection(*({k for k, v in episode.items() if isinstance(v, float)} for episode in episodes))
        rows.append(
            {
                "mode": mode,
                "inference_steps": steps,
                "episodes": len(episodes),
                "success": float(np.mean([episode["success"] for episode in episodes])),
                **{key: float(np.mean([episode[key] for episode in episodes])) for key in sorted(metrics)},
                "largest_norm_deviation": max(episode["largest_norm_deviation"] for episode in episodes),
                "frames_per_episode": frames / len(episodes),
                "delays": dict(sorted(delays.items())),
                "dropped": dict(sorted(dropped.items())),
                "chunks_per_frame": sum(run["chunks"] for run in group) / frames if mode != "sync" else None,
            }
        )
    return rows


def table(rows: list[dict]) -> str:
    """The summary rows as a Markdown table: the metrics of `_COLUMNS`, then any other metric of the rows."""
    metrics = {key for row in rows for key, value in row.items() if isinstance(value, float)}
    columns = [*_COLUMNS, *((key, key, ".3g") for key in sorted(metrics - {key for key, _, _ in _COLUMNS}))]
    header = ["mode", "inference steps", "episodes", *(title for _, title, _ in columns), "RTC delays (count)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [row["mode"], str(row["inference_steps"]), str(row["episodes"])]
        cells += ["-" if row.get(key) is None else f"{row[key]:{spec}}" for key, _, spec in columns]
        cells.append(", ".join(f"{d}: {n}" for d, n in row["delays"].items()) or "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def rollout_parser(description: str) -> argparse.ArgumentParser:
    """The arguments of every measurement of rollouts on `lasa_sim`: the checkpoint, the output directory, the
    robot's shape, variant and kind of start, the seeds (one start each) and the episode length; `pages.parse_arguments`
    adds the docs page to write the results into."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--checkpoint", type=Path, help="an RFMP checkpoint (.../pretrained_model)")
    parser.add_argument("--output-dir", type=Path, help="datasets, logs, runs/*.json, results.json")
    parser.add_argument("--shape", default="Sshape", choices=AVAILABLE_SHAPES)
    parser.add_argument("--variant", default="euclidean", choices=ALL_VARIANTS)
    parser.add_argument("--start", default="demo", choices=STARTS)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(7)), help="one run per seed and setting")
    parser.add_argument("--episode-length", type=int, default=DEFAULT_EPISODE_LENGTH, help="control steps")
    return parser


def rollout_section(results: dict, result_file: Path, writer: dict, from_results: bool) -> str:
    """The measured section of a rollout page: who measured it (`pages.measurement_paragraph`), the settings
    shared by every run, the runs' count and wall time, and the summary table (`table`).

    Args:
        results: A `results.json` of `rollout_rtc` or `async_inference`: "settings", "rows", "runs", and where
            recorded "client", "environment" and "uptime".
        result_file: The file `results` was read from or written to.
        writer: `inference_benchmark.environment` of the command writing the section.
        from_results: Whether the section is written from an existing result file.
    """
    described = [f"Settings of every run: {_listing(results['settings'])}."]
    if "client" in results:
        described.append(f"The robot client and server: {_listing(results['client'])}.")
    wall_s = sum(run["wall_s"] for run in results["runs"])
    described.append(f"{len(results['runs'])} runs, {wall_s:.0f} s of wall time in all.")
    paragraphs = [measurement_paragraph(results, result_file, writer, from_results), " ".join(described)]
    return "\n\n".join([*paragraphs, table(results["rows"])])


def _listing(settings: dict) -> str:
    return ", ".join(
        f"`{key}` {value:.4g}" if isinstance(value, float) else f"`{key}` {value}" for key, value in settings.items()
    )


def save_results(
    results: dict, output_dir: Path, script: str, argv: list[str] | None, page: Path | None, section: str
) -> None:
    """Write `output_dir`/results.json (with the measuring command's `environment`) and results.md, print the
    section, and with `page` replace its `section` by `rollout_section` (`pages.write_results`)."""
    write_results(results, output_dir / "results.json", page, section, rollout_section, script, argv)
    (output_dir / "results.md").write_text(table(results["rows"]) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = rollout_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--inference-steps", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    parser.add_argument("--episodes", type=int, default=1, help="episodes per run")
    parser.add_argument("--queue-threshold", type=int, help="default: half the checkpoint's horizon")
    parser.add_argument("--execution-horizon", type=int, help="default: the checkpoint's horizon")
    parser.add_argument("--extra", nargs=argparse.REMAINDER, default=[], help="more lerobot-rollout arguments")
    required = ("--checkpoint", "--output-dir")
    args = parse_arguments(parser, argv, PAGE_SECTION, required, rollout_section, "scripts/rollout_rtc.py")
    if args is None:
        return
    settings = RolloutSettings(
        checkpoint=args.checkpoint,
        shape=args.shape,
        variant=args.variant,
        start=args.start,
        episodes=args.episodes,
        episode_length=args.episode_length,
        queue_threshold=args.queue_threshold,
        execution_horizon=args.execution_horizon,
        extra_args=args.extra,
    )
    loads = [("before", uptime())]
    runs = []
    for mode in args.modes:
        # The synchronous engine blocks on inference: a simulated inference time would not change the motion.
        for steps in [0] if mode == "sync" else args.inference_steps:
            for seed in args.seeds:
                runs.append(run_one(settings, mode, steps, seed, args.output_dir))
    loads.append(("after", uptime()))
    results = {
        "settings": {**asdict(settings), "checkpoint": str(settings.checkpoint)},
        "rows": summarize(runs),
        "runs": runs,
        "uptime": loads,
    }
    save_results(results, args.output_dir, "scripts/rollout_rtc.py", argv, args.page, PAGE_SECTION)
