"""Markdown tables of the main job's metrics and of the reproduction's summary (Tables I-IV)."""

import functools

from experiments.definitions import LABELS, POLICIES, TABLES, Experiment

METRIC_ROWS = (
    ("dtwd", "DTWD, demo starts: mean ± std (median)", ".2f"),
    ("ldlj", "LDLJ, all starts (higher is smoother)", ".2f"),
    ("mean_squared_jerk", "Mean squared jerk, all starts (normalized units / s^3)^2, lower is smoother", ".3g"),
    ("jerk_ratio", "Mean squared jerk over the demonstrations' own, all starts (1: as smooth as they are)", ".3g"),
)


def stats_cell(stats: dict | None, spec: str = ".2f") -> str:
    """ "mean ± std (median)" of `pooled_stats`, or "n/a"."""
    if stats is None:
        return "n/a"
    return f"{stats['mean']:{spec}} ± {stats['std']:{spec}} ({stats['median']:{spec}})"


def policy_table(
    label: str, *, columns: list[str], experiments: list[Experiment], summary: dict, cell, rows=tuple(LABELS)
) -> list[str]:
    """A Markdown table, a row per policy and a column per experiment.

    Args:
        label: The line above the table.
        columns: The column headers, one per experiment.
        experiments: The experiments, in the columns' order.
        summary: {experiment name: {policy: stats}}; a missing entry is "n/a".
        cell: Formats one entry's stats as its cell.
        rows: The policies, in the rows' order (keys of `LABELS`).

    Returns:
        The table's lines, followed by an empty one.
    """
    lines = [f"{label}:", "", "| policy | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for policy in rows:
        stats = [summary.get(e.name, {}).get(policy) for e in experiments]
        lines.append(f"| {LABELS[policy]} | " + " | ".join("n/a" if s is None else cell(s) for s in stats) + " |")
    return [*lines, ""]


def _deviation(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1e}"


def metric_table(title: str, experiments: list[Experiment], summary: dict) -> str:
    """The metric, success and budget tables of one of the paper's tables."""
    columns = [e.label + ("" if e.horizon == 8 else f", T_a={e.horizon}") for e in experiments]
    table = functools.partial(policy_table, columns=columns, experiments=experiments, summary=summary)
    lines = [f"### {title}", ""]
    for key, label, spec in METRIC_ROWS:
        lines += table(label, cell=lambda s, key=key, spec=spec: stats_cell(s[key], spec))
    lines += table(
        "Raw actions on the manifold (| ||q|| - 1 | <= 1e-3 on the sphere factor), % of actions; largest | ||q|| - 1 |",
        cell=lambda s: f"{100 * s['fraction_on_manifold']['mean']:.1f}; {_deviation(s['largest_norm_deviation'])}",
    )
    lines += table(
        "Success from the demonstrations' starts / random starts (%)",
        cell=lambda s: f"{s['pc_success_demo']:.0f} / {s['pc_success_random']:.0f}",
    )
    lines += table(
        "Training steps x batch size; seeds", cell=lambda s: f"{', '.join(s['train_steps_x_batch'])}; {s['seeds']}"
    )
    lines += table(
        "`lerobot-train` wall time (s): mean over the seeds; one prediction step at batch size 1 (ms): median",
        cell=lambda s: f"{_wall(s['train_wall_s'])}; {s['inference_median_ms']:.1f}",
        rows=POLICIES,  # the temperature changes neither
    )
    return "\n".join(lines)


def _wall(stats: dict | None) -> str:
    return "n/a" if stats is None else f"{stats['mean']:.0f}"


def inference_table(summary: dict) -> str:
    """Table III: the time of one prediction step of each policy."""
    experiments = [*TABLES["trajectory"][:2], TABLES["visuomotor"][0], TABLES["visuomotor"][2]]
    columns = [f"{e.label} {'visuomotor' if e.visuomotor else 'trajectory'}" for e in experiments]
    lines = ["### Table III: inference time per prediction step", ""]
    lines += policy_table(
        "Milliseconds at batch size 1, median / p90",
        columns=columns,
        experiments=experiments,
        summary=summary,
        cell=lambda s: f"{s['inference_median_ms']:.1f} / {s['inference_p90_ms']:.1f}",
        rows=POLICIES,  # the temperature does not change the time
    )
    return "\n".join(lines)


# The title of each table of `TABLES` in the reproduction's report.
TABLE_TITLES = {
    "trajectory": "Table I: trajectory-based policies, T_a = 8",
    "horizon": "Table II: prediction horizon T_a in {2, 4, 8}, T_e = T_a / 2",
    "visuomotor": "Table IV: visuomotor policies",
    "poses": "Orientations and full poses (not in the paper)",
}


def paper_tables(summary: dict, tables: tuple[str, ...] = tuple(TABLES)) -> str:
    """Tables I-IV of the reproduction and the poses' table, as `tables.md` has them; only those of `tables` (names
    of `TABLES`), Table III with Table II."""
    chosen = []
    for name in tables:
        chosen.append(metric_table(TABLE_TITLES[name], TABLES[name], summary))
        if name == "horizon":
            chosen.append(inference_table(summary))
    return "\n".join(chosen)


def main_job_table(results: dict, variants: list[str]) -> str:
    """The main job's metrics, a row per variant."""
    lines = [
        "| variant | pc_success demo starts (3 seeds x 7) | pc_success random starts (20) | DTWD median (demo starts) | train wall (s) | select_action (ms) |",
        "|---|---|---|---|---|---|",
    ]
    for variant in variants:
        r = results[variant]
        lines.append(
            f"| {variant} | {r['pc_success_demo']:.0f} | {r['pc_success_random']:.0f} | "
            f"{r['rollouts']['demo']['dtwd_median']:.2f} | {r['timings'].get('train_s', float('nan')):.0f} | "
            f"{r['rollouts']['demo']['select_action_ms_mean']:.2f} |"
        )
    return "\n".join(lines)
