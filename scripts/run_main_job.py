"""The main job: convert LASA Sshape on R^2 and S^2, train RFMP on each with `lerobot-train`, evaluate each with
`lerobot-eval` (from the 7 demonstration starts with seeds 0, 1, 2 and from 20 random starts), then write a PNG of the rollouts over the
demonstrations and the metrics (JSON and a Markdown table).

Usage: `python scripts/run_main_job.py --output-dir outputs/main` (what `make main` runs). Each step is skipped when
its output exists, so an interrupted run resumes; `--fresh` starts over. `--shape WShape --manifolds sphere` runs the
same pipeline, with the same training settings, on another LASA shape.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MANIFOLDS = ("euclidean", "sphere")
RANDOM_STARTS = 20
DEMO_EVAL_SEEDS = (0, 1, 2)


# A tqdm progress bar in a command's output: "  24%|###   | 1200/5000 [01:35<05:02, 12.5step/s]".
PROGRESS = re.compile(rb"(\d+)/(\d+) \[[\d:]+<([\d:?]+)")
PROGRESS_EVERY_S = 30.0


def run(command: list[str], log: Path) -> float:
    """Run a CLI command with its output in `log`; return its wall time. Every `PROGRESS_EVERY_S` seconds, print
    the progress of the command's progress bar (steps done, estimated time left). Exits with the log's tail on
    failure."""
    print(f"$ {' '.join(command)}\n  (log: {log})", flush=True)
    start = last_report = time.perf_counter()
    with log.open("wb") as out:
        process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=os.environ | {"PYTHONUNBUFFERED": "1"}
        )
        for chunk in iter(lambda: process.stdout.read1(65536), b""):
            out.write(chunk)
            bars = PROGRESS.findall(chunk)
            if bars and time.perf_counter() - last_report >= PROGRESS_EVERY_S:
                done, total, left = bars[-1]
                print(
                    f"  {int(done)}/{int(total)} ({100 * int(done) // int(total)} %), about {left.decode()} left",
                    flush=True,
                )
                last_report = time.perf_counter()
        returncode = process.wait()
    if returncode != 0:
        sys.exit(
            f"Command failed ({returncode}); last lines of {log}:\n"
            + "".join(log.read_text(errors="replace").splitlines(True)[-30:])
        )
    return time.perf_counter() - start


def train_and_evaluate(shape: str, manifold: str, output_dir: Path, data_dir: Path) -> dict:
    logs = output_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    dataset = data_dir / f"lasa_{shape.lower()}_{manifold}"
    train_dir = output_dir / f"train_{manifold}"
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    timings = {}
    if not dataset.exists():
        timings["convert_s"] = run(
            [
                "lerobot-rfmp-convert-lasa",
                "--shape",
                shape,
                "--manifold",
                manifold,
                "--root",
                str(dataset),
                "--no-images",
            ],
            logs / f"convert_{manifold}.log",
        )
    wall_time_file = train_dir / "train_wall_s.json"  # kept beside the checkpoint for resumed jobs
    if not checkpoint.exists():
        shutil.rmtree(train_dir, ignore_errors=True)
        timings["train_s"] = run(
            [
                "lerobot-train",
                f"--config_path={REPO / 'configs' / f'rfmp_lasa_sshape_{manifold}.json'}",
                f"--dataset.repo_id=local/lasa_{shape.lower()}_{manifold}",
                f"--dataset.root={dataset}",
                f"--output_dir={train_dir}",
            ],
            logs / f"train_{manifold}.log",
        )
        wall_time_file.write_text(json.dumps(timings["train_s"]))
    if wall_time_file.exists():
        timings["train_s"] = json.loads(wall_time_file.read_text())
    results = {"timings": timings, "checkpoint": str(checkpoint)}
    # Seven demonstration starts are few: lerobot-eval runs them with three seeds (the policy's draws differ).
    evaluations = [("demo", 7, seed) for seed in DEMO_EVAL_SEEDS] + [("random", RANDOM_STARTS, 0)]
    for start, n_episodes, seed in evaluations:
        name = f"eval_{manifold}_{start}" + (f"_seed{seed}" if seed else "")
        eval_dir = output_dir / name
        if not (eval_dir / "eval_info.json").exists():
            shutil.rmtree(eval_dir, ignore_errors=True)
            timings[f"{name}_s"] = run(
                [
                    "lerobot-eval",
                    f"--policy.path={checkpoint}",
                    "--env.type=lasa",
                    f"--env.task={shape}",
                    f"--env.manifold={manifold}",
                    f"--env.start={start}",
                    f"--eval.n_episodes={n_episodes}",
                    f"--eval.batch_size={min(n_episodes, 10)}",
                    "--eval.use_async_envs=false",
                    "--policy.device=cpu",
                    f"--seed={seed}",
                    f"--output_dir={eval_dir}",
                ],
                logs / f"{name}.log",
            )
        info = json.loads((eval_dir / "eval_info.json").read_text())
        results.setdefault(f"pc_success_{start}_per_seed", []).append(info["overall"]["pc_success"])
    for start in ("demo", "random"):
        results[f"pc_success_{start}"] = sum(results[f"pc_success_{start}_per_seed"]) / len(
            results[f"pc_success_{start}_per_seed"]
        )
    results["rollouts"] = measure_rollouts(checkpoint, shape, manifold)
    return results


def measure_rollouts(checkpoint: Path, shape: str, manifold: str) -> dict:
    """Closed-loop rollouts of the checkpoint in the LASA env: paths, DTWD and `select_action` times."""
    import numpy as np

    from lerobot_rfmp.lasa import load_demonstrations
    from lerobot_rfmp.metrics import dtw_to_demonstration
    from lerobot_rfmp.rollouts import load_policy, run_rollouts

    loaded = load_policy(checkpoint)
    demonstrations = load_demonstrations(shape, manifold)
    out = {}
    for start, n_episodes in (("demo", demonstrations.n_demos), ("random", RANDOM_STARTS)):
        rollouts, seconds = run_rollouts(
            loaded, shape=shape, manifold=manifold, start=start, seeds=list(range(n_episodes))
        )
        dtwd = [dtw_to_demonstration(r.positions, demonstrations.positions, r.demo_index, manifold) for r in rollouts]
        out[start] = {
            "paths": [r.positions.tolist() for r in rollouts],
            "dtwd_mean": float(np.mean(dtwd)),
            "dtwd_median": float(np.median(dtwd)),
            "pc_success": 100 * float(np.mean([r.is_success for r in rollouts])),
            "select_action_ms_mean": 1e3 * float(seconds.mean()),
        }
    return out


def plot(results: dict, shape: str, manifolds: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lerobot_rfmp.lasa import load_demonstrations
    from lerobot_rfmp.plotting import LEGEND, add_axes, draw_rollouts

    fig = plt.figure(figsize=(5.5 * len(manifolds), 5.2))
    for i, manifold in enumerate(manifolds):
        rollouts = results[manifold]["rollouts"]
        ax = add_axes(fig, 1, len(manifolds), i + 1, manifold)
        draw_rollouts(
            ax, load_demonstrations(shape, manifold).positions, rollouts["demo"]["paths"], rollouts["random"]["paths"]
        )
        ax.set_title(
            f"{shape} on {'R^2 (mm)' if manifold == 'euclidean' else 'S^2'}: success "
            f"{results[manifold]['pc_success_demo']:.0f}% (demo starts), {results[manifold]['pc_success_random']:.0f}% (random)",
            fontsize=9,
        )
    fig.text(0.5, 0.02, LEGEND.replace("rollouts", "RFMP"), ha="center")
    fig.savefig(path, dpi=110, bbox_inches="tight")


def markdown_table(results: dict, manifolds: list[str]) -> str:
    lines = [
        "| manifold | pc_success demo starts (3 seeds x 7) | pc_success random starts (20) | DTWD median (demo starts) | train wall (s) | select_action (ms) |",
        "|---|---|---|---|---|---|",
    ]
    for manifold in manifolds:
        r = results[manifold]
        lines.append(
            f"| {manifold} | {r['pc_success_demo']:.0f} | {r['pc_success_random']:.0f} | "
            f"{r['rollouts']['demo']['dtwd_median']:.2f} | {r['timings'].get('train_s', float('nan')):.0f} | "
            f"{r['rollouts']['demo']['select_action_ms_mean']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=Path("outputs/main"))
    parser.add_argument("--data-dir", type=Path, default=Path("data"), help="where the converted datasets go")
    parser.add_argument("--fresh", action="store_true", help="delete earlier outputs of this job first")
    parser.add_argument("--shape", default="Sshape", help="the LASA shape (default: Sshape)")
    parser.add_argument("--manifolds", nargs="+", choices=MANIFOLDS, default=list(MANIFOLDS))
    args = parser.parse_args()
    if args.fresh:
        shutil.rmtree(args.output_dir, ignore_errors=True)
    args.output_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    results = {m: train_and_evaluate(args.shape, m, args.output_dir, args.data_dir) for m in args.manifolds}
    results["main_job_wall_s"] = time.perf_counter() - start
    plot(results, args.shape, args.manifolds, args.output_dir / "rollouts.png")
    summary = {k: v for k, v in results.items()}
    (args.output_dir / "metrics.json").write_text(json.dumps(summary, indent=1))
    table = markdown_table(results, args.manifolds)
    (args.output_dir / "metrics.md").write_text(table + "\n")
    print(table)
    print(
        f"Wrote {args.output_dir / 'rollouts.png'} and {args.output_dir / 'metrics.json'} in {results['main_job_wall_s']:.0f} s."
    )


if __name__ == "__main__":
    main()
