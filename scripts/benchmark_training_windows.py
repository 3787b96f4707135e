"""`lerobot-train` of RFMP on the state-only LASA shape on R^2 with its training windows built by LeRobot's loader
and gathered from the dataset in memory (`--policy.in_memory_windows`), then `lerobot-eval` of the in-memory run's
checkpoint. Prints a table, writes JSON (and a page).

    python scripts/benchmark_training_windows.py --output-dir outputs/training_windows --page docs/training-windows.md
"""

import argparse
import sys
from pathlib import Path

from experiments.training_windows import (
    evaluate_checkpoint,
    markdown_page,
    measure_training,
    prepare_dataset,
    run_name,
    write_report,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output-dir", type=Path, default=Path("outputs/training_windows"))
    parser.add_argument("--shape", default="Sshape")
    parser.add_argument("--in-memory-steps", type=int, default=5000, help="the README's recipe")
    parser.add_argument("--loader-steps", type=int, default=500, help="enough for the loader's time per update")
    parser.add_argument("--batch-size", type=int, default=3)
    parser.add_argument("--in-memory-workers", type=int, nargs="+", default=[0, 2], help="a run for each")
    parser.add_argument("--loader-workers", type=int, default=2, help="the README's recipe")
    parser.add_argument("--log-freq", type=int, default=100)
    parser.add_argument("--eval-episodes", type=int, default=7, help="0: no evaluation")
    parser.add_argument("--page", type=Path, help="also write the results as this markdown page (docs/...)")
    args = parser.parse_args()
    if min(args.in_memory_steps, args.loader_steps) < 2 * args.log_freq:
        parser.error("--in-memory-steps and --loader-steps must be at least twice --log-freq")
    if args.page is not None and args.page.is_dir():
        parser.error(f"--page {args.page} is a directory: name the file to write")
    args.output_dir.mkdir(parents=True, exist_ok=True)
    dataset_root = prepare_dataset(args.output_dir / f"lasa_{args.shape.lower()}_euclidean", args.shape)
    settings = [(True, args.in_memory_steps, workers) for workers in args.in_memory_workers]
    settings.append((False, args.loader_steps, args.loader_workers))
    runs = [
        measure_training(dataset_root, args.output_dir, in_memory, steps, args.batch_size, workers, args.log_freq)
        for in_memory, steps, workers in settings
    ]
    evaluation = None
    if args.eval_episodes > 0:
        first = run_name(True, args.in_memory_workers[0])
        checkpoint = args.output_dir / first / "checkpoints" / "last" / "pretrained_model"
        evaluation = evaluate_checkpoint(checkpoint, args.output_dir / "eval_in_memory", args.shape, args.eval_episodes)
    report = write_report(args.shape, runs, evaluation, args.output_dir / "training_windows.json")
    page = markdown_page(report, "python " + " ".join(sys.argv))
    print(page)
    if args.page is not None:
        args.page.write_text(page)
        print(f"written: {args.page}")
    print(f"written: {args.output_dir / 'training_windows.json'}")


if __name__ == "__main__":
    main()
