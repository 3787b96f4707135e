"""The paper's experiments, the budgets a run trains and evaluates with, the datasets each policy trains on and the
`lerobot-train` command of a run."""

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from experiments.commands import lerobot_train_command, run_command

# The training configs are files of the repository, beside this package.
CONFIGS_DIR = Path(__file__).resolve().parents[1] / "configs"
POLICIES = ("rfmp", "diffusion")
# RFMP samples at its config's `sampling_temperature`; the paper samples the full base distribution. Both are
# evaluated on the same checkpoints, the second as a table row of its own.
PAPER_SAMPLING = "rfmp_paper_sampling"
LABELS = {"rfmp": "RFMP", PAPER_SAMPLING: "RFMP, temperature 1 (paper)", "diffusion": "DP"}
VARIANT_LABELS = {"euclidean": "R^2", "sphere": "S^2", "orientation": "S^3", "pose": "R^3 x S^3 x R"}
RANDOM_STARTS = 20


@dataclass(frozen=True)
class Experiment:
    """One dataset and policy set-up of the paper, trained for both policies."""

    shape: str
    variant: str
    horizon: int = 8
    visuomotor: bool = False
    rfmp_steps: int | None = None
    """RFMP's training steps where the config's are too few for the dataset; None keeps the config's."""

    @property
    def name(self) -> str:
        return f"{self.shape.lower()}_{self.variant}_ta{self.horizon}" + ("_visuomotor" if self.visuomotor else "")

    @property
    def label(self) -> str:
        shape = {"Sshape": "S", "WShape": "W", "JShape": "J", "Multi_L": "multi-L"}.get(self.shape, self.shape)
        return f"{shape}, {VARIANT_LABELS[self.variant]}"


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
    # Not in the paper: orientations and full poses (docs/poses.md), where a Euclidean policy's quaternions leave S^3.
    "poses": [Experiment("Sshape", "orientation"), Experiment("Sshape", "pose")],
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
    configs' training settings, all demonstration starts and the environment's episode length and DP's
    denoising steps."""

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


@dataclass(frozen=True)
class Method:
    """A policy of a comparison: its name and label, its LeRobot policy, its training flags (`--KEY=VALUE` of
    `lerobot-train`), whether it is compared only where the actions lie on S^2, and its steps-of-sampling field."""

    name: str
    label: str
    policy: str
    train_flags: dict = field(default_factory=dict)
    sphere_only: bool = False

    def evaluation_overrides(self, function_evaluations: int) -> dict:
        """The config fields that sample with `function_evaluations` evaluations of the network."""
        if self.policy == "diffusion":
            return {"noise_scheduler_type": "DDIM", "num_inference_steps": function_evaluations}
        return {"ode_steps": function_evaluations}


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
    """Convert the policy's dataset of the experiment under `data_dir` unless it is there; return its repo id and
    root."""
    inputs, flags = dataset_variant(policy, experiment)
    name = f"lasa_{experiment.shape.lower()}_{experiment.variant}_{inputs}"
    root = data_dir / name
    if not (root / "meta" / "info.json").exists():
        shutil.rmtree(root, ignore_errors=True)
        command = ["lerobot-rfmp-convert-lasa", "--shape", experiment.shape, "--variant", experiment.variant]
        run_command([*command, "--root", str(root), *flags], logs / f"convert_{name}.log")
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
    """The `lerobot-train` command of one run: the policy's config for the experiment's variant and inputs, with
    the experiment's horizon and the budget's overrides.

    Args:
        policy: "rfmp" or "diffusion".
        experiment: The experiment (variant, inputs, horizon, RFMP's steps).
        seed: The run's seed index (the training seed is 1000 + `seed`).
        repo_id: The training dataset's label.
        root: The training dataset's directory.
        train_dir: The run's output directory.
        budget: The overrides of steps, batch size, workers and diffusion's inference steps.
        device: The policy's device.
    """
    config_path = CONFIGS_DIR / (
        f"{policy}_lasa_sshape_{experiment.variant}{'_visuomotor' if experiment.visuomotor else ''}.json"
    )
    flags = {
        "seed": 1000 + seed,
        "policy.device": device,
        "policy.horizon": experiment.horizon,
        "policy.n_action_steps": experiment.horizon // 2,
    }
    command = lerobot_train_command(train_dir, config_path=config_path, dataset=(repo_id, root), flags=flags)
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


def lasa_eval_command(
    checkpoint: Path,
    shape: str,
    variant: str,
    start: str,
    n_episodes: int,
    seed: int,
    eval_dir: Path,
    policy_overrides: dict | None = None,
) -> list[str]:
    """The `lerobot-eval` command of a checkpoint on the LASA environment, on the CPU, in one process.

    Args:
        checkpoint: The checkpoint directory (`.../pretrained_model`).
        shape: The LASA shape.
        variant: The LASA variant.
        start: The kind of start, "demo" or "random".
        n_episodes: The episodes to evaluate.
        seed: The evaluation's `--seed`.
        eval_dir: The evaluation's output directory.
        policy_overrides: `--policy.KEY=VALUE` for each entry; None: none.
    """
    return [
        "lerobot-eval",
        f"--policy.path={checkpoint}",
        "--env.type=lasa",
        f"--env.task={shape}",
        f"--env.variant={variant}",
        f"--env.start={start}",
        f"--eval.n_episodes={n_episodes}",
        f"--eval.batch_size={min(n_episodes, 10)}",
        "--eval.use_async_envs=false",
        "--policy.device=cpu",
        f"--seed={seed}",
        f"--output_dir={eval_dir}",
        *(f"--policy.{key}={value}" for key, value in (policy_overrides or {}).items()),
    ]


def run_directory(output_dir: Path, experiment: Experiment, policy: str, seed: int) -> Path:
    """Where a reproduction run keeps its checkpoint, training time and `result.json`."""
    return output_dir / "runs" / experiment.name / policy / f"seed{seed}"


def checkpoint_path(run_dir: Path) -> Path:
    """The last checkpoint of a run's training."""
    return run_dir / "train" / "checkpoints" / "last" / "pretrained_model"
