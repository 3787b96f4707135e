"""One training update at RFMP's defaults on a recording shaped like a user's robot (two RGB cameras and six joints,
written with LeRobot's API; 96x96 and 224x224 by default), measured by `lerobot-train`'s `updt_s`; RFMP with its
image encoder in float32 too (the cost on a CPU without bfloat16 arithmetic), and with `--with-diffusion` LeRobot's
diffusion policy at its defaults on the first resolution, in the same run. Prints a table, writes JSON (and a page).

    python scripts/benchmark_update_cost.py --output-dir outputs/update_cost --with-diffusion --page docs/own-robot.md
"""

import argparse
import sys
from pathlib import Path

from experiments.update_cost import markdown_page, measure_update_cost, prepare_dataset, write_report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output-dir", type=Path, default=Path("outputs/update_cost"))
    parser.add_argument("--cameras", type=int, default=2)
    parser.add_argument("--sizes", type=int, nargs="+", default=[96, 224], help="the cameras' square resolutions")
    parser.add_argument("--videos", action="store_true", help="store the cameras as videos, as lerobot-record does")
    parser.add_argument("--batch-size", type=int, default=8, help="LeRobot's default")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--log-freq", type=int, default=10)
    parser.add_argument("--with-diffusion", action="store_true")
    parser.add_argument("--diffusion-steps", type=int, default=4)
    parser.add_argument("--page", type=Path, help="also write the results as this markdown page (docs/...)")
    args = parser.parse_args()
    if args.steps < 2 * args.log_freq or args.diffusion_steps < 2:
        parser.error("--steps must be at least twice --log-freq, and --diffusion-steps at least 2")
    if args.output_dir.exists() and not args.output_dir.is_dir():
        parser.error(f"--output-dir {args.output_dir} is a file")
    if args.page is not None and args.page.is_dir():
        parser.error(f"--page {args.page} is a directory: name the file to write")
    args.output_dir.mkdir(parents=True, exist_ok=True)
    lerobot_train = str(Path(sys.executable).parent / "lerobot-train")
    results, datasets = [], []
    for size in args.sizes:
        name = f"robot_{args.cameras}cam_{size}x{size}" + ("_video" if args.videos else "")
        dataset_root = args.output_dir / name
        datasets.append(prepare_dataset(dataset_root, args.cameras, size, size, args.videos))
        runs = [("rfmp", args.steps, args.log_freq), ("rfmp-float32", args.steps, args.log_freq)]
        if args.with_diffusion and size == args.sizes[0]:
            runs.append(("diffusion", args.diffusion_steps, 1))
        run_dir = args.output_dir / f"{name}_runs"
        run_dir.mkdir(exist_ok=True)
        for policy, steps, log_freq in runs:
            result = measure_update_cost(policy, dataset_root, run_dir, steps, log_freq, args.batch_size, lerobot_train)
            results.append((size, result))
    report = write_report(results, datasets, args.output_dir / "update_cost.json")
    print(f"\n{report['machine']['cpu']} (bfloat16 arithmetic: {report['machine']['bfloat16_arithmetic']})")
    print(markdown_page(report, "python " + " ".join(sys.argv)).split("\n\n")[-1])
    if args.page is not None:
        args.page.write_text(markdown_page(report, "python " + " ".join(sys.argv)))
        print(f"written: {args.page}")
    print(f"written: {args.output_dir / 'update_cost.json'}")


if __name__ == "__main__":
    main()
