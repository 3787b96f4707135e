"""Reproduce the RFMP paper's experiments with RFMP and LeRobot's diffusion policy (DP) on the same LASA data, the
same metric code (`lerobot_rfmp.metrics`) and the same machine: Tables I-IV and Figs. 1, 2, 3 and 5 of Braun et al.

    python scripts/reproduce_paper.py --output-dir outputs/paper            # everything (hours on a 2-core CPU)
    python scripts/reproduce_paper.py --output-dir outputs/paper --experiments trajectory --seeds 0
    python scripts/reproduce_paper.py --output-dir outputs/paper_quick --quick   # a few minutes, tiny budgets

Experiments (T_e = T_a / 2 everywhere, as in the paper): "trajectory" (Table I, Fig. 2): S on R^2, S and W on S^2,
multi-L on S^2, T_a = 8; "horizon" (Table II, Fig. 3): S on R^2 and S^2 with T_a in {2, 4, 8}; "visuomotor"
(Table IV, Fig. 5): S and J on R^2, S and W on S^2 from 48x48 images. Table III times one prediction step of each
trained policy at batch size 1. Fig. 1 draws RFMP's learned flows from the base distribution.

Every (experiment, policy, seed) run trains with `lerobot-train` and the configs under `configs/`, then rolls out
from the demonstrations' starts (DTWD) and from 20 random nearby starts (generalization, jerkiness). A finished run
keeps its `result.json` and is not redone: an interrupted reproduction resumes where it stopped. `--quick` runs one
experiment per table (or those given) with 10 training steps of 4 samples, 2 + 2 short rollouts and 10 DP denoising
steps: it checks the whole pipeline, its numbers mean nothing. The same command runs on a GPU machine with `--device cuda`.
"""

import argparse
import functools
import json
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_main_job import run

REPO = Path(__file__).resolve().parent.parent
POLICIES = ("rfmp", "diffusion")
# RFMP samples at its config's `sampling_temperature`; the paper samples the full base distribution. Both are
# evaluated on the same checkpoints, the second as a table row of its own.
PAPER_SAMPLING = "rfmp_paper_sampling"
LABELS = {"rfmp": "RFMP", PAPER_SAMPLING: "RFMP, temperature 1 (paper)", "diffusion": "DP"}
MANIFOLD_LABELS = {"euclidean": "R^2", "sphere": "S^2"}
RANDOM_STARTS = 20


@dataclass(frozen=True)
class Experiment:
    """One dataset and policy set-up of the paper, trained for both policies."""

    shape: str
    manifold: str
    horizon: int = 8
    visuomotor: bool = False
    rfmp_steps: int | None = None
    """RFMP's training steps where the config's are too few for the dataset; None keeps the config's."""

    @property
    def name(self) -> str:
        return f"{self.shape.lower()}_{self.manifold}_ta{self.horizon}" + ("_visuomotor" if self.visuomotor else "")

    @property
    def label(self) -> str:
        shape = {"Sshape": "S", "WShape": "W", "JShape": "J", "Multi_L": "multi-L"}.get(self.shape, self.shape)
        return f"{shape}, {MANIFOLD_LABELS[self.manifold]}"


TABLES = {
    "trajectory": [
        Experiment("Sshape", "euclidean"),
        Experiment("Sshape", "sphere"),
        # At the configs' 5000 steps RFMP has not learned W's wide-arc demonstration (DTWD 8.2 from its start, DP
        # 3.2); at 20000 it has (2.9-4.5 over three seeds), in about the wall time of DP's runs on W.
        Experiment("WShape", "sphere", rfmp_steps=20_000),
        Experiment("Multi_L", "sphere"),
    ],
    "horizon": [Experiment("Sshape", m, h) for m in ("euclidean", "sphere") for h in (2, 4, 8)],
    "visuomotor": [
        Experiment("Sshape", "euclidean", visuomotor=True),
        Experiment("JShape", "euclidean", visuomotor=True),
        Experiment("Sshape", "sphere", visuomotor=True),
        Experiment("WShape", "sphere", visuomotor=True),
    ],
}
QUICK_EXPERIMENTS = [
    Experiment("Sshape", "euclidean"),
    Experiment("Sshape", "sphere"),
    Experiment("Sshape", "sphere", 2),
    Experiment("Sshape", "euclidean", visuomotor=True),
]


@dataclass(frozen=True)
class Budget:
    """What one run costs: training (steps, batch size, loader workers), rollouts and timing; None keeps the
    configs' training settings, all demonstration starts and the environment's episode length and DP's 100 steps."""

    steps: int | None = None
    batch_size: int | None = None
    num_workers: int | None = None
    demo_starts: int | None = None
    random_starts: int = RANDOM_STARTS
    episode_length: int | None = None
    diffusion_inference_steps: int | None = None
    timing_repeats: int = 20


QUICK_BUDGET = Budget(
    steps=10,
    batch_size=4,
    num_workers=0,
    demo_starts=2,
    random_starts=2,
    episode_length=60,
    diffusion_inference_steps=10,
    timing_repeats=3,
)


def dataset_variant(policy: str, experiment: Experiment) -> tuple[str, list[str]]:
    """The dataset a policy trains on and the converter flags that make it: both policies see the same information
    (DP without images needs `observation.environment_state`, a copy of the state, besides the state)."""
    if experiment.visuomotor:
        return "images", []
    if policy == "diffusion":
        return "envstate", ["--no-images", "--environment-state"]
    return "states", ["--no-images"]


def observation_type(policy: str, experiment: Experiment) -> str:
    """The environment's `obs_type` that gives a policy what its dataset gave it."""
    if experiment.visuomotor:
        return "pixels_agent_pos"
    return "environment_state_agent_pos" if policy == "diffusion" else "state"


def prepare_dataset(policy: str, experiment: Experiment, data_dir: Path, logs: Path) -> tuple[str, Path]:
    variant, flags = dataset_variant(policy, experiment)
    name = f"lasa_{experiment.shape.lower()}_{experiment.manifold}_{variant}"
    root = data_dir / name
    if not (root / "meta" / "info.json").exists():
        shutil.rmtree(root, ignore_errors=True)
        command = ["lerobot-rfmp-convert-lasa", "--shape", experiment.shape, "--manifold", experiment.manifold]
        run([*command, "--root", str(root), *flags], logs / f"convert_{name}.log")
    return f"local/{name}", root


def train_command(
    policy: str,
    experiment: Experiment,
    seed: int,
    repo_id: str,
    root: Path,
    train_dir: Path,
    budget: Budget,
    device: str,
) -> list[str]:
    config_path = (
        REPO
        / "configs"
        / (f"{policy}_lasa_sshape_{experiment.manifold}{'_visuomotor' if experiment.visuomotor else ''}.json")
    )
    command = [
        "lerobot-train",
        f"--config_path={config_path}",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={train_dir}",
        f"--seed={1000 + seed}",
        f"--policy.device={device}",
        f"--policy.horizon={experiment.horizon}",
        f"--policy.n_action_steps={experiment.horizon // 2}",
    ]
    if policy == "diffusion":
        down_dims = json.loads(config_path.read_text())["policy"]["down_dims"]
        # The U-Net halves the horizon at each level but the last: a short horizon keeps fewer levels.
        levels = min(len(down_dims), int(math.log2(experiment.horizon)))
        if levels < len(down_dims):
            command.append(f"--policy.down_dims=[{','.join(map(str, down_dims[:levels]))}]")
        if budget.diffusion_inference_steps is not None:
            command.append(f"--policy.num_inference_steps={budget.diffusion_inference_steps}")
    steps = experiment.rfmp_steps if policy == "rfmp" else None
    steps = budget.steps if budget.steps is not None else steps
    if steps is not None:
        command += [f"--steps={steps}", f"--save_freq={steps}", f"--log_freq={steps}"]
    if budget.batch_size is not None:
        command.append(f"--batch_size={budget.batch_size}")
    if budget.num_workers is not None:
        command.append(f"--num_workers={budget.num_workers}")
    return command


def evaluate_run(checkpoint: Path, policy: str, experiment: Experiment, seed: int, budget: Budget, device: str) -> dict:
    """Rollouts from the demonstrations' and from random starts with their metrics, and the inference time."""
    import gymnasium as gym
    import torch
    from lerobot.envs.utils import preprocess_observation

    from lerobot_rfmp.envs import LASA_GYM_ID
    from lerobot_rfmp.inference_timing import time_action_chunks
    from lerobot_rfmp.lasa import load_demonstrations
    from lerobot_rfmp.metrics import dtw_to_demonstration, rollout_metrics
    from lerobot_rfmp.rollouts import load_policy, run_rollouts

    demonstrations = load_demonstrations(experiment.shape, experiment.manifold)
    n_demo_starts = budget.demo_starts or demonstrations.n_demos
    starts = {
        "demo": [seed * demonstrations.n_demos + k for k in range(n_demo_starts)],
        "random": [10_000 + seed * budget.random_starts + k for k in range(budget.random_starts)],
    }
    obs_type = observation_type(policy, experiment)
    common = {"shape": experiment.shape, "manifold": experiment.manifold, "obs_type": obs_type}

    def evaluate_starts(loaded) -> dict:
        evaluated = {}
        for start, seeds in starts.items():
            rollouts, seconds = run_rollouts(
                loaded, start=start, seeds=seeds, episode_length=budget.episode_length, **common
            )
            evaluated[start] = {
                "paths": [r.positions.tolist() for r in rollouts],
                "is_success": [r.is_success for r in rollouts],
                "metrics": [
                    rollout_metrics(
                        r.positions,
                        r.actions,
                        demonstrations.positions,
                        r.demo_index,
                        experiment.manifold,
                        dt=1.0 / demonstrations.fps,
                    )
                    for r in rollouts
                ],
                "select_action_ms_mean": 1e3 * float(seconds.mean()),
            }
        return evaluated

    loaded = load_policy(checkpoint, device)
    result = {"num_parameters": sum(p.numel() for p in loaded.policy.parameters() if p.requires_grad)}
    result |= evaluate_starts(loaded)
    if policy == "rfmp":
        result["sampling_temperature"] = loaded.policy.config.sampling_temperature
        result[PAPER_SAMPLING] = evaluate_starts(
            load_policy(checkpoint, device, overrides={"sampling_temperature": 1.0})
        )
    if policy == "rfmp" and experiment.manifold == "euclidean":
        # The paper's solver on the same checkpoint, for the 10-step fixed solver against dopri5.
        adaptive = load_policy(checkpoint, device, overrides={"ode_solver": "dopri5"})
        rollouts, _ = run_rollouts(
            adaptive, start="demo", seeds=starts["demo"], episode_length=budget.episode_length, **common
        )
        result["demo"]["dtwd_dopri5"] = [
            dtw_to_demonstration(r.positions, demonstrations.positions, r.demo_index, experiment.manifold)
            for r in rollouts
        ]
    env = gym.make(LASA_GYM_ID, render_mode=None, **common)
    observation, _ = env.reset(seed=0)
    env.close()
    frame = loaded.preprocessor(preprocess_observation({key: value[None] for key, value in observation.items()}))
    frame = {key: value for key, value in frame.items() if isinstance(value, torch.Tensor)}
    timing = time_action_chunks(loaded.policy, frame, warmup=3, repeats=budget.timing_repeats, max_seconds=20.0)
    result["inference"] = {key: value for key, value in timing.to_dict().items() if key != "times_ms"}
    return result


def run_directory(output_dir: Path, experiment: Experiment, policy: str, seed: int) -> Path:
    return output_dir / "runs" / experiment.name / policy / f"seed{seed}"


def checkpoint_path(run_dir: Path) -> Path:
    return run_dir / "train" / "checkpoints" / "last" / "pretrained_model"


def run_experiment(
    experiment: Experiment, policy: str, seed: int, output_dir: Path, budget: Budget, device: str
) -> dict:
    run_dir = run_directory(output_dir, experiment, policy, seed)
    result_path = run_dir / "result.json"
    if result_path.exists():
        result = json.loads(result_path.read_text())
        if policy != "rfmp" or PAPER_SAMPLING in result:
            return result
        # Evaluated before RFMP sampled at a temperature: evaluate its checkpoint again, do not retrain.
    logs = output_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    repo_id, root = prepare_dataset(policy, experiment, output_dir / "data", logs)
    train_dir = run_dir / "train"
    checkpoint = checkpoint_path(run_dir)
    timing_path = run_dir / "train_wall_s.json"
    if not checkpoint.exists():
        shutil.rmtree(train_dir, ignore_errors=True)
        run_dir.mkdir(parents=True, exist_ok=True)
        log = logs / f"train_{experiment.name}_{policy}_seed{seed}.log"
        wall = run(train_command(policy, experiment, seed, repo_id, root, train_dir, budget, device), log)
        timing_path.write_text(json.dumps(wall))
    result = {"experiment": asdict(experiment), "policy": policy, "seed": seed}
    result["train_wall_s"] = json.loads(timing_path.read_text()) if timing_path.exists() else None
    train_config = json.loads((checkpoint / "train_config.json").read_text())
    result["train_steps"], result["batch_size"] = train_config["steps"], train_config["batch_size"]
    result |= evaluate_run(checkpoint, policy, experiment, seed, budget, device)
    result_path.write_text(json.dumps(result))
    return result


# Aggregation: every statistic pools the rollouts of all seeds of an (experiment, policy) pair.


def _stats(values) -> dict | None:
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
    """{experiment name: {policy: statistics}} over the seeds' results."""
    summary: dict[str, dict] = {}
    for r in results:
        experiment = Experiment(**r["experiment"])
        summary.setdefault(experiment.name, {}).setdefault(r["policy"], []).append(r)
    out = {}
    for name, by_policy in summary.items():
        if "rfmp" in by_policy:
            # Results from before the temperature existed were sampled at 1: they count for the paper's row only.
            runs = by_policy.pop("rfmp")
            by_policy[PAPER_SAMPLING] = [{**r, **r.get(PAPER_SAMPLING, {})} for r in runs]
            current = [r for r in runs if PAPER_SAMPLING in r]
            if current:
                by_policy["rfmp"] = current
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
                "dtwd": _stats(m["dtwd"] for m in demo),
                "ldlj": _stats(m["ldlj"] for m in every),
                "mean_squared_jerk": _stats(m["mean_squared_jerk"] for m in every),
                "fraction_on_manifold": _stats(m["fraction_on_manifold"] for m in every),
                "pc_success_demo": success["demo"],
                "pc_success_random": success["random"],
                "inference_median_ms": float(np.median([r["inference"]["median_ms"] for r in runs])),
                "inference_p90_ms": float(np.median([r["inference"]["p90_ms"] for r in runs])),
                "num_parameters": runs[0]["num_parameters"],
                "train_wall_s": _stats(r["train_wall_s"] for r in runs),
                "train_steps_x_batch": sorted({f"{r['train_steps']} x {r['batch_size']}" for r in runs}),
            }
            if all("dtwd_dopri5" in r["demo"] for r in runs):
                stats["dtwd_dopri5"] = _stats(d for r in runs for d in r["demo"]["dtwd_dopri5"])
            out[name][policy] = stats
    return out


def _cell(stats: dict | None, spec: str = ".2f") -> str:
    if stats is None:
        return "n/a"
    return f"{stats['mean']:{spec}} ± {stats['std']:{spec}} ({stats['median']:{spec}})"


METRIC_ROWS = (
    ("dtwd", "DTWD, demo starts: mean ± std (median)", ".2f"),
    ("ldlj", "LDLJ, all starts (higher is smoother)", ".2f"),
    ("mean_squared_jerk", "Mean squared jerk, all starts (normalized units / s^3)^2, lower is smoother", ".3g"),
)


def policy_table(
    label: str, *, columns: list[str], experiments: list[Experiment], summary: dict, cell, rows=tuple(LABELS)
) -> list[str]:
    """A Markdown table, a row per policy and a column per experiment; `cell(stats)` formats one entry."""
    lines = [f"{label}:", "", "| policy | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for policy in rows:
        stats = [summary.get(e.name, {}).get(policy) for e in experiments]
        lines.append(f"| {LABELS[policy]} | " + " | ".join("n/a" if s is None else cell(s) for s in stats) + " |")
    return [*lines, ""]


def metric_table(title: str, experiments: list[Experiment], summary: dict) -> str:
    columns = [e.label + ("" if e.horizon == 8 else f", T_a={e.horizon}") for e in experiments]
    table = functools.partial(policy_table, columns=columns, experiments=experiments, summary=summary)
    lines = [f"### {title}", ""]
    for key, label, spec in METRIC_ROWS:
        lines += table(label, cell=lambda s, key=key, spec=spec: _cell(s[key], spec))
    lines += table(
        "Success from the demonstrations' starts / random starts (%)",
        cell=lambda s: f"{s['pc_success_demo']:.0f} / {s['pc_success_random']:.0f}",
    )
    lines += table(
        "Training steps x batch size; seeds", cell=lambda s: f"{', '.join(s['train_steps_x_batch'])}; {s['seeds']}"
    )
    return "\n".join(lines)


def inference_table(summary: dict) -> str:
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


def plot_rollouts(results: list[dict], experiments: list[Experiment], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lerobot_rfmp.lasa import load_demonstrations
    from lerobot_rfmp.plotting import LEGEND, add_axes, draw_rollouts

    first_seed = {}
    for r in sorted(results, key=lambda r: r["seed"]):
        first_seed.setdefault((Experiment(**r["experiment"]).name, r["policy"]), r)
    fig = plt.figure(figsize=(3.4 * len(experiments), 6.6))
    for row, policy in enumerate(POLICIES):
        for column, experiment in enumerate(experiments):
            ax = add_axes(fig, 2, len(experiments), row * len(experiments) + column + 1, experiment.manifold)
            r = first_seed.get((experiment.name, policy))
            demos = load_demonstrations(experiment.shape, experiment.manifold).positions
            draw_rollouts(ax, demos, r["demo"]["paths"] if r else [], r["random"]["paths"] if r else [])
            horizon = "" if experiment.horizon == 8 else f", T_a={experiment.horizon}"
            ax.set_title(f"{LABELS[policy]}: {experiment.label}{horizon}" + ("" if r else " (not run)"), fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.text(0.5, 0.01, LEGEND + " (first seed)", ha="center", fontsize=8)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def plot_flows(results: list[dict], output_dir: Path, path: Path) -> bool:
    """Fig. 1: RFMP's flow from base samples to the first action of a chunk, for references along a demonstration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from lerobot.utils.constants import OBS_STATE

    from lerobot_rfmp.lasa import load_demonstrations
    from lerobot_rfmp.plotting import add_axes, draw_rollouts
    from lerobot_rfmp.rollouts import load_policy

    runs = {
        Experiment(**r["experiment"]).manifold: r
        for r in sorted(results, key=lambda r: -r["seed"])
        if r["policy"] == "rfmp" and Experiment(**r["experiment"]) in TABLES["trajectory"][:2]
    }
    if not runs:
        return False
    fig = plt.figure(figsize=(5.5 * len(runs), 5.2))
    torch.manual_seed(0)
    for i, (manifold, r) in enumerate(sorted(runs.items())):
        loaded = load_policy(
            checkpoint_path(run_directory(output_dir, Experiment(**r["experiment"]), "rfmp", r["seed"]))
        )
        model = loaded.policy.ema_model
        demos = load_demonstrations("Sshape", manifold).positions
        ax = add_axes(fig, 1, len(runs), i + 1, manifold)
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
                    noise=model.base_distribution.sample((n,)),  # the full base distribution, as in the paper
                    return_trajectory=True,
                )[:, :, 0]  # (steps + 1, n, D): the chunk's first action
            points = loaded.postprocessor(flow.reshape(-1, flow.shape[-1])).reshape(*flow.shape).numpy()
            for k in range(n):
                ax.plot(*points[:, k].T, color=colour, linewidth=0.4, alpha=0.5)
            ax.scatter(*points[0].T, color="0.5", s=3)
            ax.scatter(*points[-1].T, color=colour, s=6)
            ax.scatter(*demos[0, frame], color="black", marker="x", s=40)
        ax.set_title(f"RFMP flows on {MANIFOLD_LABELS[manifold]}: base samples (grey) to first actions", fontsize=9)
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


def write_report(results: list[dict], output_dir: Path, quick: bool) -> None:
    summary = summarize(results)
    report = {"summary": summary, "targets": targets(summary), "quick": quick}
    (output_dir / "results.json").write_text(json.dumps(report, indent=1))
    tables = [
        metric_table("Table I: trajectory-based policies, T_a = 8", TABLES["trajectory"], summary),
        metric_table("Table II: prediction horizon T_a in {2, 4, 8}, T_e = T_a / 2", TABLES["horizon"], summary),
        inference_table(summary),
        metric_table("Table IV: visuomotor policies", TABLES["visuomotor"], summary),
    ]
    (output_dir / "tables.md").write_text("\n".join(tables))
    plot_flows(results, output_dir, output_dir / "fig1_flows.png")
    for figure, table, title in (
        ("fig2_trajectory.png", "trajectory", "Trajectory-based RFMP (top) and DP (bottom)"),
        ("fig3_horizon.png", "horizon", "Prediction horizons T_a = 2, 4, 8"),
        ("fig5_visuomotor.png", "visuomotor", "Visuomotor RFMP (top) and DP (bottom)"),
    ):
        plot_rollouts(results, TABLES[table], output_dir / figure, title)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, required=True)
    parser.add_argument("--quick", action="store_true", help="one experiment per table on tiny budgets (minutes)")
    parser.add_argument(
        "--experiments",
        nargs="+",
        help=f"tables ({', '.join(TABLES)}) or experiment names; default: all (with --quick, one per table)",
    )
    parser.add_argument("--policies", nargs="+", choices=POLICIES, default=list(POLICIES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--steps", type=int, help="training steps of every run (default: the configs')")
    parser.add_argument("--batch-size", type=int, help="training batch size of every run (default: the configs')")
    args = parser.parse_args()

    all_experiments = {e.name: e for table in TABLES.values() for e in table}
    if args.experiments is None:
        chosen = QUICK_EXPERIMENTS if args.quick else [e for table in TABLES.values() for e in table]
    else:
        chosen = []
        for choice in args.experiments:
            if choice not in TABLES and choice not in all_experiments:
                parser.error(f"unknown experiment {choice!r}: use {list(TABLES)} or one of {sorted(all_experiments)}")
            chosen += TABLES.get(choice, [all_experiments.get(choice)])
    experiments = list(dict.fromkeys(chosen))  # in order, each once (T_a = 8 is in two tables)
    budget = QUICK_BUDGET if args.quick else Budget(steps=args.steps, batch_size=args.batch_size)
    seeds = args.seeds[:1] if args.quick else args.seeds
    args.output_dir.mkdir(parents=True, exist_ok=True)
    runs = [(e, p, s) for e in experiments for p in args.policies for s in seeds]
    results, start = [], time.perf_counter()
    for k, (experiment, policy, seed) in enumerate(runs, 1):
        tic = time.perf_counter()
        print(f"[{k}/{len(runs)}] {experiment.name} {policy} seed {seed}", flush=True)
        results.append(run_experiment(experiment, policy, seed, args.output_dir, budget, args.device))
        print(
            f"[{k}/{len(runs)}] done in {time.perf_counter() - tic:.0f} s ({time.perf_counter() - start:.0f} s in all)",
            flush=True,
        )
    # The report covers every finished run under the output directory, also those of earlier invocations.
    finished = [json.loads(p.read_text()) for p in sorted((args.output_dir / "runs").glob("*/*/*/result.json"))]
    write_report(finished, args.output_dir, args.quick)
    print((args.output_dir / "tables.md").read_text())
    print(
        f"Wrote {args.output_dir / 'results.json'}, tables.md and the figures in {time.perf_counter() - start:.0f} s."
    )


if __name__ == "__main__":
    main()
