"""Aggregation of the reproduction's runs: every statistic pools the rollouts of all seeds of an (experiment,
policy) pair."""

import numpy as np

from experiments.definitions import PAPER_SAMPLING, POLICIES, TABLES, Experiment


def pooled_stats(values) -> dict | None:
    """Mean, standard deviation, median and count of the finite values; None when there are none."""
    values = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=np.float64)
    if values.size == 0:
        return None
    return {
        "mean": float(values.mean()),
        "std": float(values.std()),
        "median": float(np.median(values)),
        "n": int(values.size),
    }


def summarize(results: list[dict]) -> dict:
    """{experiment name: {policy: statistics}} over the seeds' results; an RFMP run's evaluation at the paper's
    sampling counts under `PAPER_SAMPLING`."""
    summary: dict[str, dict] = {}
    for r in results:
        experiment = Experiment(**r["experiment"])
        summary.setdefault(experiment.name, {}).setdefault(r["policy"], []).append(r)
    out = {}
    for name, by_policy in summary.items():
        if "rfmp" in by_policy:
            by_policy[PAPER_SAMPLING] = [{**r, **r[PAPER_SAMPLING]} for r in by_policy["rfmp"]]
        out[name] = {}
        for policy, runs in by_policy.items():
            demo = [m for r in runs for m in r["demo"]["metrics"]]
            every = demo + [m for r in runs for m in r["random"]["metrics"]]
            success = {
                start: 100 * float(np.mean([s for r in runs for s in r[start]["is_success"]]))
                for start in ("demo", "random")
            }
            stats = {
                "seeds": sorted(r["seed"] for r in runs),
                "dtwd": pooled_stats(m["dtwd"] for m in demo),
                "ldlj": pooled_stats(m["ldlj"] for m in every),
                "mean_squared_jerk": pooled_stats(m["mean_squared_jerk"] for m in every),
                "jerk_ratio": pooled_stats(m.get("jerk_ratio") for m in every),
                "fraction_on_manifold": pooled_stats(m["fraction_on_manifold"] for m in every),
                # Runs evaluated before the metric existed do not have it.
                "largest_norm_deviation": max(
                    (m["largest_norm_deviation"] for m in every if "largest_norm_deviation" in m), default=None
                ),
                "pc_success_demo": success["demo"],
                "pc_success_random": success["random"],
                "inference_median_ms": float(np.median([r["inference"]["median_ms"] for r in runs])),
                "inference_p90_ms": float(np.median([r["inference"]["p90_ms"] for r in runs])),
                "num_parameters": runs[0]["num_parameters"],
                "train_wall_s": pooled_stats(r["train_wall_s"] for r in runs),
                "train_steps_x_batch": sorted({f"{r['train_steps']} x {r['batch_size']}" for r in runs}),
            }
            if all("dtwd_dopri5" in r["demo"] for r in runs):
                stats["dtwd_dopri5"] = pooled_stats(d for r in runs for d in r["demo"]["dtwd_dopri5"])
            out[name][policy] = stats
    return out


def targets(summary: dict) -> dict:
    """The issue's quality targets, checked on the trajectory-based datasets that have both policies."""
    pairs = [(e, summary[e.name]) for e in TABLES["trajectory"] if set(POLICIES) <= set(summary.get(e.name, {}))]
    dtwd_wins = sum(s["rfmp"]["dtwd"]["mean"] <= s["diffusion"]["dtwd"]["mean"] for _, s in pairs)
    smoother = sum(s["rfmp"]["ldlj"]["mean"] > s["diffusion"]["ldlj"]["mean"] for _, s in pairs)
    lower_jerk = sum(
        s["rfmp"]["mean_squared_jerk"]["mean"] < s["diffusion"]["mean_squared_jerk"]["mean"] for _, s in pairs
    )
    solver = {
        e.name: s["rfmp"]["dtwd"]["mean"] / s["rfmp"]["dtwd_dopri5"]["mean"] - 1
        for e, s in ((e, summary.get(e.name, {})) for e in TABLES["trajectory"] + TABLES["horizon"])
        if "rfmp" in s and s["rfmp"].get("dtwd_dopri5")
    }
    return {
        "datasets_with_both_policies": [e.name for e, _ in pairs],
        "rfmp_dtwd_no_worse_than_dp": f"{dtwd_wins} of {len(pairs)} (target: 3 of 4)",
        "rfmp_smoother_ldlj": f"{smoother} of {len(pairs)} (target: all 4)",
        "rfmp_lower_mean_squared_jerk": f"{lower_jerk} of {len(pairs)} (target: all 4)",
        "euler10_vs_dopri5_dtwd_relative": solver,
    }
