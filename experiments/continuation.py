"""How each new chunk continues the previous one, compared on trained checkpoints: rollouts from the
demonstrations' starts with the chunk continuation's settings switched on and off, at two sampling temperatures;
success, DTWD, the jerk over the demonstrations' own, LDLJ and the largest distance of a raw action from the
manifold, as a Markdown table and JSON.

`python scripts/compare_chunk_continuation.py --run NAME=CHECKPOINT:SHAPE:LASA_VARIANT ... --output FILE.json`; with
`--page docs/smooth-motions.md` it also writes the page's measured section (`continuation_section`), and
`--from-results FILE.json --page docs/smooth-motions.md` writes it from an earlier run's file without running.
"""

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from experiments import pages
from experiments.commands import check_output_files
from experiments.inference_benchmark import uptime
from lerobot_rfmp.policy.configuration_rfmp import CONTINUATION_SETTINGS, RFMPConfig

# The settings of the chunk continuation and the replanning cadence (`n_action_steps`), at RFMPConfig's defaults:
# every option below sets all of them, so that a row means the same on every checkpoint, also on one saved with other
# values (or before a setting existed). The default starts from the state: None, the config's default, resolves to
# True on the LASA datasets, whose action declares that it commands the state. "Every 4 steps" is the paper's T_e
# (half its horizon of 8), which the earlier defaults kept.
CONTINUATION_DEFAULTS = {
    **{
        f.name: f.default
        for f in dataclasses.fields(RFMPConfig)
        if f.name in (*CONTINUATION_SETTINGS, "n_action_steps")
    },
    "start_from_state": True,
}
PAPER_CADENCE = {"n_action_steps": 4}
AS_SAMPLED = {"smoothing_degree": None, "continuation_schedule": "zeros", "start_from_state": False}
VARIANTS = {
    name: {**CONTINUATION_DEFAULTS, **overrides}
    for name, overrides in {
        "as sampled (no continuation)": {**AS_SAMPLED, **PAPER_CADENCE},
        "as sampled, replanned every step": AS_SAMPLED,
        "blend + cubic refit": {
            "smoothing_past_steps": 2,
            "smoothing_jerk_weight": 0.0,
            "start_from_state": False,
            **PAPER_CADENCE,
        },
        "blend + refit with the jerk penalty": {
            "smoothing_jerk_weight": 300.0,
            "start_from_state": False,
            **PAPER_CADENCE,
        },
        "+ start from the state (the earlier default)": {"smoothing_jerk_weight": 300.0, **PAPER_CADENCE},
        "one base sample per episode": {"episode_base_sample": True},
        "the default continuation, every 4 steps": PAPER_CADENCE,
        # A lighter refit: the trade of jerk for DTWD between the default and no continuation.
        "lighter refit (weight 30, schedule zeros)": {"smoothing_jerk_weight": 30.0, "continuation_schedule": "zeros"},
        "default (blend + refit with the jerk penalty + start from the state, replanned every step)": {},
    }.items()
}
BEFORE = "as sampled (no continuation)"
DEFAULT = "default (blend + refit with the jerk penalty + start from the state, replanned every step)"
TEMPERATURES = (0.25, 1.0)
PAGE_SECTION = "continuation-results"  # the section of docs/smooth-motions.md that `--page` writes
SCRIPT = "scripts/compare_chunk_continuation.py"


def compare(
    runs: dict[str, tuple[Path, str, str]],
    temperatures=TEMPERATURES,
    variants=VARIANTS,
    num_starts: int | None = None,
    draws: int = 1,
) -> list[dict]:
    """One row per (run, temperature, variant): the rollouts' statistics from the first `num_starts`
    demonstration starts (None: every one), over `draws` rollouts from each start.

    Draw k rolls out from start i with seed k n + i (n: the number of demonstrations, so the same start with other
    noise); draw 0 is seed i. "per_draw" has each draw's success, mean DTWD and mean jerk ratio; "paths" are draw 0's.
    """
    if draws < 1:
        raise ValueError(f"The number of draws must be at least 1. Got {draws}.")
    from experiments.evaluation import evaluate_rollouts
    from experiments.rollouts import load_policy
    from lerobot_rfmp.lasa import load_demonstrations

    rows = []
    for name, (checkpoint, shape, lasa_variant) in runs.items():
        demonstrations = load_demonstrations(shape, lasa_variant)
        count = demonstrations.n_demos
        seeds = [[k * count + i for i in range(num_starts or count)] for k in range(draws)]
        for temperature in temperatures:
            for variant, overrides in variants.items():
                loaded = load_policy(checkpoint, overrides={**overrides, "sampling_temperature": temperature})
                tic = time.perf_counter()
                evaluated = [evaluate_rollouts(loaded, demonstrations, {"demo": draw})["demo"] for draw in seeds]
                metrics = [m for draw in evaluated for m in draw["metrics"]]
                rows.append(
                    {
                        "run": name,
                        "shape": shape,
                        "lasa_variant": lasa_variant,
                        "temperature": temperature,
                        "variant": variant,
                        "overrides": overrides,
                        "pc_success": 100 * float(np.mean([ok for draw in evaluated for ok in draw["is_success"]])),
                        **_means(metrics),
                        "jerk_ratio_max": float(np.max([m["jerk_ratio"] for m in metrics])),
                        "ldlj_mean": float(np.mean([m["ldlj"] for m in metrics])),
                        "largest_norm_deviation": float(max(m["largest_norm_deviation"] for m in metrics)),
                        "per_draw": [
                            {"pc_success": 100 * float(np.mean(draw["is_success"])), **_means(draw["metrics"])}
                            for draw in evaluated
                        ],
                        "select_action_ms_mean": float(np.mean([draw["select_action_ms_mean"] for draw in evaluated])),
                        "paths": evaluated[0]["paths"],
                        "wall_s": time.perf_counter() - tic,
                    }
                )
                print(table_line(rows[-1]), flush=True)
    return rows


def _means(metrics: list[dict]) -> dict[str, float]:
    return {
        "dtwd_mean": float(np.mean([m["dtwd"] for m in metrics])),
        "jerk_ratio_mean": float(np.mean([m["jerk_ratio"] for m in metrics])),
    }


def replan_times(checkpoint: Path, shape: str, lasa_variant: str, rounds: int = 200) -> dict[str, float]:
    """Median milliseconds of one `predict_action_chunk` at batch size 1 on the environment's first observation: as
    sampled, and continuing a left-over with an inference delay (blend + refit), timed in turns
    (`inference_timing.time_replans`)."""
    from experiments.evaluation import first_observation, observation_frame
    from experiments.inference_timing import time_replans
    from experiments.rollouts import load_policy

    observation = first_observation(shape, lasa_variant)
    policies = {}
    for label, overrides in (("plain", VARIANTS[BEFORE]), ("continued", VARIANTS[DEFAULT])):
        loaded = load_policy(checkpoint, overrides=overrides)
        policies[label] = (loaded.policy, observation_frame(loaded, observation))
    timings = time_replans(policies, rounds=rounds, continued=("continued",))
    return {f"{label}_ms": timing.median_ms for label, timing in timings.items()}


def plot_before_after(rows: list[dict], path: Path, temperature: float = 0.25) -> None:
    """Rollouts as sampled (top) and with the default continuation (bottom), a column per run on R^2 or S^2."""
    from experiments.figures import pyplot_agg
    from experiments.plotting import DEMO_START_LEGEND, add_axes, draw_rollouts
    from lerobot_rfmp.lasa import load_demonstrations

    before, after = BEFORE, DEFAULT
    chosen = [r for r in rows if r["temperature"] == temperature and r["lasa_variant"] in ("euclidean", "sphere")]
    runs = list(dict.fromkeys(r["run"] for r in chosen))
    plt = pyplot_agg()
    fig = plt.figure(figsize=(5.5 * len(runs), 10))
    for column, run in enumerate(runs):
        for line, variant in enumerate((before, after)):
            row = next(r for r in chosen if r["run"] == run and r["variant"] == variant)
            ax = add_axes(fig, 2, len(runs), line * len(runs) + column + 1, row["lasa_variant"])
            draw_rollouts(ax, load_demonstrations(row["shape"], row["lasa_variant"]).positions, row["paths"], [])
            jerk = row["jerk_ratio_mean"]
            ax.set_title(
                f"{run}, {('as sampled', 'default continuation')[line]}: jerk {jerk:.{0 if jerk >= 10 else 1}f}x the "
                f"demonstrations', DTWD {row['dtwd_mean']:.2f}",
                fontsize=8,
            )
    fig.text(0.5, 0.02, f"temperature {temperature}; {DEMO_START_LEGEND}", ha="center", fontsize=8)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


TABLE_HEADER = (
    "| run | T | variant | success (%) | DTWD | jerk / demos' (mean, max) | LDLJ | max dist. off manifold | "
    "select_action (ms) |\n|---|---|---|---|---|---|---|---|---|"
)


def table_line(row: dict) -> str:
    return (
        f"| {row['run']} | {row['temperature']:g} | {row['variant']} | {row['pc_success']:.0f} | "
        f"{row['dtwd_mean']:.2f} | {row['jerk_ratio_mean']:.1f}, {row['jerk_ratio_max']:.1f} | "
        f"{row['ldlj_mean']:.2f} | {row['largest_norm_deviation']:.1e} | {row['select_action_ms_mean']:.2f} |"
    )


def parse_run(text: str) -> tuple[str, tuple[Path, str, str]]:
    """NAME=CHECKPOINT:SHAPE:LASA_VARIANT."""
    name, _, rest = text.partition("=")
    parts = rest.rsplit(":", 2)
    if not name or len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--run must be NAME=CHECKPOINT:SHAPE:LASA_VARIANT. Got {text!r}.")
    return name, (Path(parts[0]), parts[1], parts[2])


def variant_settings(variants: dict[str, dict]) -> list[str]:
    """Each compared option as a Markdown list item: its name and the settings in which it differs from the default
    (the default's: all of them)."""
    default = VARIANTS[DEFAULT]
    lines = []
    for name, settings in variants.items():
        changed = {key: value for key, value in settings.items() if default.get(key) != value}
        listed = ", ".join(f"`{key}={value}`" for key, value in (changed or settings).items())
        lines.append(f"- {name}: {listed if changed else 'the policy defaults, ' + listed}")
    return lines


def continuation_section(results: dict, result_file: Path, writer: dict, from_results: bool) -> str:
    """The measured section of docs/smooth-motions.md: who measured it (`pages.measurement_paragraph`), the runs and
    the draws, the options compared, a row per run, temperature and option (`table_line`), and the replan times.

    Args:
        results: The result file of `main`: "settings", "variants", "rows", "replan_ms", and where recorded
            "environment" and "uptime".
        result_file: The file `results` was read from or written to.
        writer: `inference_benchmark.environment` of the command writing the section.
        from_results: Whether the section is written from an existing result file.
    """
    settings, rows = results["settings"], results["rows"]
    runs = "; ".join(
        f"{name}: `{checkpoint}`, {shape} on {variant}"
        for name, (checkpoint, shape, variant) in settings["runs"].items()
    )
    draws = settings["draws"]
    described = (
        f"Runs: {runs}. From each demonstration start, {draws} rollout{'s' if draws > 1 else ''} (draw k from start i "
        f"with seed k n + i, n the number of starts) at each sampling temperature "
        f"({', '.join(f'{t:g}' for t in settings['temperatures'])}) and option; "
        f"{sum(row['wall_s'] for row in rows):.0f} s of rollouts in all. The options:"
    )
    replans = [
        f"- {name}: {timing['plain_ms']:.2f} ms as sampled, {timing['continued_ms']:.2f} ms continued"
        for name, timing in results["replan_ms"].items()
    ]
    return "\n\n".join(
        [
            pages.measurement_paragraph(results, result_file, writer, from_results),
            "\n".join([described, *variant_settings(results["variants"])]),
            "\n".join([TABLE_HEADER, *(table_line(row) for row in rows)]),
            "\n".join(["One replan at batch size 1, median (`replan_times`):", *replans]),
        ]
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=parse_run, action="append", help="NAME=CHECKPOINT:SHAPE:LASA_VARIANT")
    parser.add_argument("--temperatures", type=float, nargs="+", default=list(TEMPERATURES))
    parser.add_argument(
        "--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS), help="the options compared (all)"
    )
    parser.add_argument("--draws", type=int, default=1, help="rollouts from each start, with other seeds (1)")
    parser.add_argument("--output", type=Path, help="the JSON file of the rows")
    parser.add_argument("--figure", type=Path, help="a PNG of the rollouts before and after (R^2 and S^2 runs)")
    args = pages.parse_arguments(parser, argv, PAGE_SECTION, ("--run", "--output"), continuation_section, SCRIPT)
    if args is None:
        return
    check_output_files(parser, {"--output": args.output, "--figure": args.figure})
    print(TABLE_HEADER, flush=True)
    runs = dict(args.run)
    variants = {name: VARIANTS[name] for name in args.variants}
    loads = [("before", uptime())]
    rows = compare(runs, args.temperatures, variants, draws=args.draws)
    timings = {name: replan_times(*run) for name, run in runs.items()}
    loads.append(("after", uptime()))
    print("\nOne replan at batch size 1, median ms (plain / continued):")
    for name, timing in timings.items():
        print(f"  {name}: {timing['plain_ms']:.2f} / {timing['continued_ms']:.2f}")
    results = {
        "settings": {
            "runs": {name: [str(checkpoint), shape, variant] for name, (checkpoint, shape, variant) in runs.items()},
            "temperatures": args.temperatures,
            "draws": args.draws,
        },
        "variants": variants,
        "rows": rows,
        "replan_ms": timings,
        "uptime": loads,
    }
    if args.figure is not None:
        plot_before_after(rows, args.figure, temperature=args.temperatures[0])
        print(f"Wrote {args.figure}")
    pages.write_results(results, args.output, args.page, PAGE_SECTION, continuation_section, SCRIPT, argv)
