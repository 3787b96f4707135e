"""One training update at RFMP's defaults on a recording shaped like a user's robot (two RGB cameras at 96x96 and
six joints by default, written with LeRobot's API), measured by `lerobot-train`'s `updt_s`; `--with-diffusion`
measures LeRobot's diffusion policy at its defaults on the same data in the same run, and on a CPU that computes
bfloat16 RFMP runs with `--policy.use_amp=true` too. Prints a table, writes JSON.

    python scripts/benchmark_update_cost.py --output-dir outputs/update_cost [--with-diffusion]
"""

import argparse
import sys
from pathlib import Path

from lerobot_rfmp.experiments.update_cost import markdown_page, measure_update_cost, prepare_dataset, write_report
from lerobot_rfmp.vision import cpu_computes_bfloat16


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output-dir", type=Path, default=Path("outputs/update_cost"))
    parser.add_argument("--cameras", type=int, default=2)
    parser.add_argument("--height", type=int, default=96)
    parser.add_argument("--width", type=int, default=96)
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
    output = args.output_dir / "update_cost.json"
    for path, what in ((args.output_dir, "--output-dir"), (args.page, "--page")):
        if path is not None and (path.is_dir() if what == "--page" else path.exists() and not path.is_dir()):
            parser.error(f"{what} {path} is a {'directory' if what == '--page' else 'file'}")
    args.output_dir.mkdir(parents=True, exist_ok=True)
    name = f"robot_{args.cameras}cam_{args.height}x{args.width}" + ("_video" if args.videos else "")
    dataset_root = args.output_dir / name
    dataset = prepare_dataset(dataset_root, args.cameras, args.height, args.width, args.videos)
    lerobot_train = str(Path(sys.executable).parent / "lerobot-train")
    runs = [("rfmp", args.steps, args.log_freq)]
    if cpu_computes_bfloat16():
        runs.append(("rfmp-bf16", args.steps, args.log_freq))
    if args.with_diffusion:
        runs.append(("diffusion", args.diffusion_steps, 1))
    results = []
    for policy, steps, log_freq in runs:
        run_dir = args.output_dir / f"{name}_runs"
        run_dir.mkdir(exist_ok=True)
        results.append(
            measure_update_cost(policy, dataset_root, run_dir, steps, log_freq, args.batch_size, lerobot_train)
        )
    report = write_report(results, dataset, output)
    print(f"\n{report['machine']['cpu']} (bfloat16 arithmetic: {report['machine']['bfloat16_arithmetic']}), {name}")
    print("| policy | batch | updt_s (median) | data_s (median) | updates timed |")
    print("|---|---|---|---|---|")
    for result in report["results"]:
        data = sorted(result["data_s"])[len(result["data_s"]) // 2]
        print(
            f"| {result['policy']} | {result['batch_size']} | {result['median_update_s']:.3f} | {data:.3f} | "
            f"{len(result['update_s'])} log lines |"
        )
    if args.page is not None:
        args.page.write_text(markdown_page(report, "python " + " ".join(sys.argv)))
        print(f"written: {args.page}")
    print(f"\nwritten: {output}")


if __name__ == "__main__":
    main()
