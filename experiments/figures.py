"""Figures of the main job and of the reproduction (Figs. 1, 2, 3 and 5): rollouts over the demonstrations and
RFMP's learned flows. Matplotlib is imported when a figure is drawn."""

from pathlib import Path

from experiments.definitions import (
    LABELS,
    POLICIES,
    TABLES,
    VARIANT_LABELS,
    Experiment,
    checkpoint_path,
    run_directory,
)
from lerobot_rfmp.lasa import load_demonstrations


def pyplot_agg():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_main_job_rollouts(results: dict, shape: str, variants: list[str], path: Path) -> None:
    """The main job's rollouts from the demonstration and random starts, a panel per variant, with success."""
    from experiments.plotting import LEGEND, add_axes, draw_rollouts

    plt = pyplot_agg()
    fig = plt.figure(figsize=(5.5 * len(variants), 5.2))
    for i, variant in enumerate(variants):
        rollouts = results[variant]["rollouts"]
        ax = add_axes(fig, 1, len(variants), i + 1, variant)
        draw_rollouts(
            ax, load_demonstrations(shape, variant).positions, rollouts["demo"]["paths"], rollouts["random"]["paths"]
        )
        ax.set_title(
            f"{shape} on {'R^2 (mm)' if variant == 'euclidean' else 'S^2'}: success "
            f"{results[variant]['pc_success_demo']:.0f}% (demo starts), {results[variant]['pc_success_random']:.0f}% (random)",
            fontsize=9,
        )
    fig.text(0.5, 0.02, LEGEND.replace("rollouts", "RFMP"), ha="center")
    fig.savefig(path, dpi=110, bbox_inches="tight")


def plot_rollouts(results: list[dict], experiments: list[Experiment], path: Path, title: str) -> None:
    """Both policies' rollouts (first seed) on each experiment: RFMP in the top row, DP in the bottom one."""
    from experiments.plotting import LEGEND, add_axes, draw_rollouts

    plt = pyplot_agg()
    first_seed = {}
    for r in sorted(results, key=lambda r: r["seed"]):
        first_seed.setdefault((Experiment(**r["experiment"]).name, r["policy"]), r)
    fig = plt.figure(figsize=(3.4 * len(experiments), 6.6))
    for row, policy in enumerate(POLICIES):
        for column, experiment in enumerate(experiments):
            ax = add_axes(fig, 2, len(experiments), row * len(experiments) + column + 1, experiment.variant)
            r = first_seed.get((experiment.name, policy))
            demos = load_demonstrations(experiment.shape, experiment.variant).positions
            draw_rollouts(ax, demos, r["demo"]["paths"] if r else [], r["random"]["paths"] if r else [])
            horizon = "" if experiment.horizon == 8 else f", T_a={experiment.horizon}"
            ax.set_title(f"{LABELS[policy]}: {experiment.label}{horizon}" + ("" if r else " (not run)"), fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.text(0.5, 0.01, LEGEND + " (first seed)", ha="center", fontsize=8)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def plot_flows(results: list[dict], output_dir: Path, path: Path) -> bool:
    """Fig. 1: RFMP's flow from base samples to the first action of a chunk, for references along a demonstration.
    False, and no figure, when no RFMP run of S on R^2 or S^2 is among the results."""
    import torch
    from lerobot.utils.constants import OBS_STATE

    from experiments.plotting import add_axes, draw_rollouts
    from experiments.rollouts import load_policy

    runs = {
        Experiment(**r["experiment"]).variant: r
        for r in sorted(results, key=lambda r: -r["seed"])
        if r["policy"] == "rfmp" and Experiment(**r["experiment"]) in TABLES["trajectory"][:2]
    }
    if not runs:
        return False
    plt = pyplot_agg()
    fig = plt.figure(figsize=(5.5 * len(runs), 5.2))
    torch.manual_seed(0)
    for i, (variant, r) in enumerate(sorted(runs.items())):
        loaded = load_policy(
            checkpoint_path(run_directory(output_dir, Experiment(**r["experiment"]), "rfmp", r["seed"]))
        )
        model = loaded.policy.ema_model
        demos = load_demonstrations("Sshape", variant).positions
        ax = add_axes(fig, 1, len(runs), i + 1, variant)
        draw_rollouts(ax, demos, [], [])
        for frame, colour in ((0, "tab:green"), (60, "tab:purple"), (120, "tab:red")):
            gap = 10 if frame else 0
            states = torch.as_tensor(demos[0, [frame, frame - gap]], dtype=torch.float32)
            features = model.encode_observations({OBS_STATE: loaded.preprocessor({OBS_STATE: states})[OBS_STATE]})
            n = 64
            with torch.inference_mode():
                flow = model.generate_actions(
                    features[:1].expand(n, -1),
                    features[1:].expand(n, -1),
                    torch.full((n,), gap),
                    # The full base distribution, as in the paper.
                    noise=model.action_space.base_distribution.sample((n,)),
                    return_trajectory=True,
                )[:, :, 0]  # (steps + 1, n, D): the chunk's first action
            points = loaded.postprocessor(flow.reshape(-1, flow.shape[-1])).reshape(*flow.shape).numpy()
            for k in range(n):
                ax.plot(*points[:, k].T, color=colour, linewidth=0.4, alpha=0.5)
            ax.scatter(*points[0].T, color="0.5", s=3)
            ax.scatter(*points[-1].T, color=colour, s=6)
            ax.scatter(*demos[0, frame], color="black", marker="x", s=40)
        ax.set_title(f"RFMP flows on {VARIANT_LABELS[variant]}: base samples (grey) to first actions", fontsize=9)
    fig.text(
        0.5,
        0.02,
        "references (x) at steps 0, 60 and 120 of demonstration 1; black: demonstrations",
        ha="center",
        fontsize=8,
    )
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return True
