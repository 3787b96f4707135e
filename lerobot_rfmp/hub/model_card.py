"""The Hub model card of a trained RFMP policy (LeRobot's push writes it through `RFMPPolicy.generate_model_card`)."""

import importlib.metadata
from typing import Any

from huggingface_hub import ModelCard, ModelCardData

from lerobot_rfmp.geometry.manifolds import manifold_description
from lerobot_rfmp.lasa.data import parse_task_description
from lerobot_rfmp.lasa.dataset_card import LASA_BIBTEX
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig

DISTRIBUTION = "lerobot_policy_rfmp"
"""The plugin's distribution name (what `pip install` takes and what LeRobot's CLIs discover)."""

PAPER_BIBTEX = """@inproceedings{braun2024rfmp,
    author = {Braun, Max and Jaquier, No{\\'e}mie and Rozo, Leonel and Asfour, Tamim},
    title = {Riemannian Flow Matching Policy for Robot Motion Learning},
    booktitle = {IEEE/RSJ International Conference on Intelligent Robots and Systems (IROS)},
    year = {2024}
}"""


def _manifold_description(config: RFMPConfig) -> str:
    dim = config.action_feature.shape[0] if config.action_feature is not None else None
    return manifold_description(config.manifold, dim)


def summarize_eval_info(eval_info: dict) -> dict:
    """The overall metrics of a `lerobot-eval` `eval_info.json`: pc_success, avg_sum_reward, avg_max_reward,
    n_episodes (the keys present)."""
    overall = eval_info.get("overall", eval_info)
    keys = ("pc_success", "avg_sum_reward", "avg_max_reward", "n_episodes")
    return {key: overall[key] for key in keys if key in overall}


def _plugin_version() -> str | None:
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return None


def _normalization(config: RFMPConfig, feature_type: str) -> str:
    """The normalization of a feature type; on a product with a sphere factor, that of its Euclidean factors."""
    per_factor = config.factor_normalization_mapping if config.normalizes_per_factor else None
    if per_factor and feature_type in per_factor:
        return f"{per_factor[feature_type].value} on the Euclidean factors, none on the sphere factors"
    mode = config.normalization_mapping.get(feature_type)
    return mode.value if mode is not None else "-"


def _table(rows: list[tuple[str, Any]]) -> str:
    lines = ["| Setting | Value |", "| --- | --- |"]
    lines += [f"| {name} | {value} |" for name, value in rows if value is not None]
    return "\n".join(lines)


def _overview(config: RFMPConfig, repo_id: str) -> list[str]:
    steps = config.n_action_steps
    executed = "the first action" if steps == 1 else f"the first {steps}"
    return [
        f"# RFMP policy `{repo_id}`",
        (
            "A Riemannian Flow Matching Policy (RFMP; Braun, Jaquier, Rozo and Asfour, IROS 2024) trained with "
            "[LeRobot](https://github.com/huggingface/lerobot) and the `lerobot-rfmp` plugin. RFMP learns a vector field "
            "on the manifold of action chunks by conditional flow matching along geodesics, conditioned on the latest "
            "observation, one context observation drawn from the last `context_window` ones, and their distance in "
            "steps. To act, it integrates the field from a sample of the base distribution (t = 0) to an action chunk "
            f"(t = 1) and executes {executed} of its {config.horizon} actions before planning again. Inference uses "
            "the exponential moving average (EMA) of the trained weights."
        ),
    ]


def _model_details(policy: Any, license: str) -> list[str]:
    config: RFMPConfig = policy.config
    solver = (
        f"{config.ode_solver}, {config.ode_steps} steps"
        if config.ode_solver != "dopri5"
        else f"dopri5, atol {config.ode_atol}, rtol {config.ode_rtol}"
    )
    rows = [
        ("Manifold of states and actions", f"{_manifold_description(config)} (`manifold={config.manifold}`)"),
        ("Prediction horizon (T_a, `horizon`)", config.horizon),
        ("Executed actions per chunk (T_e, `n_action_steps`)", config.n_action_steps),
        ("Context window (`context_window`)", config.context_window),
        ("ODE solver", solver),
        ("Vector field", f"MLP, {config.num_layers} layers of width {config.hidden_dim}"),
        ("Trained parameters", sum(p.numel() for p in policy.model.parameters())),
        ("EMA decay (updates so far)", f"{config.ema_decay} ({int(policy.ema_updates)})"),
        ("Licence", license),
    ]
    return ["## Model details", _table(rows)]


def _inputs_and_outputs(config: RFMPConfig) -> list[str]:
    feature_rows = ["| Feature | Role | Shape | Normalization |", "| --- | --- | --- | --- |"]
    for role, features in (("input", config.input_features), ("output", config.output_features)):
        for name, feature in features.items():
            feature_rows.append(
                f"| `{name}` | {role} | `{tuple(feature.shape)}` | {_normalization(config, feature.type.value)} |"
            )
    return ["## Inputs and outputs", "\n".join(feature_rows)]


def _training_dataset(
    dataset_repo_id: str, dataset_meta: Any, tasks: list[str], cfg: Any, lasa: tuple[str, str] | None
) -> list[str]:
    dataset_lines = [f"- **Repository:** `{dataset_repo_id}`"]
    if dataset_meta is not None:
        dataset_lines += [
            f"- **Episodes:** {dataset_meta.total_episodes}",
            f"- **Frames:** {dataset_meta.total_frames}",
            f"- **Frame rate:** {dataset_meta.fps} FPS",
        ]
        if tasks:
            dataset_lines.append("- **Task(s):** " + ", ".join(f'"{task}"' for task in tasks))
    if cfg is not None and getattr(cfg.dataset, "root", None) is not None:
        dataset_lines.append(
            "- Trained from a local copy of the dataset: the repository id is its label and need not exist on the Hub."
        )
    if lasa is not None:
        dataset_lines.append(
            f"- Made by `lerobot-rfmp-convert-lasa --shape {lasa[0]} --variant {lasa[1]}` from the LASA handwriting "
            "demonstrations (Khansari-Zadeh and Billard, 2011)."
        )
    return ["## Training dataset", "\n".join(dataset_lines)]


def _training(config: RFMPConfig, cfg: Any) -> list[str]:
    if cfg is None:
        return []
    optimizer = getattr(cfg, "optimizer", None)
    rows = [
        ("Steps", cfg.steps),
        ("Batch size", cfg.batch_size),
        ("Training recipe", config.training_recipe),
        ("Observations per window, frames apart", config.observation_stride),
        ("Reference frames per sample", config.references_per_sample),
        ("Draws per reference", config.samples_per_reference),
        ("Seed", cfg.seed),
        ("Optimizer", getattr(optimizer, "type", None)),
        ("Learning rate", getattr(optimizer, "lr", None)),
        ("LeRobot version", importlib.metadata.version("lerobot")),
        (f"`{DISTRIBUTION}` version", _plugin_version()),
    ]
    return ["## Training", _table(rows)]


def _evaluation(eval_info: dict | None, eval_cli: str, repo_id: str) -> list[str]:
    if not eval_info:
        return [
            "## Evaluation",
            (
                "_No evaluation results have been provided for this policy yet._ Evaluate it in the LASA environment "
                f"with\n\n```bash\n{eval_cli}\n```\n\nand add the results to this card with "
                "`lerobot-rfmp-push-eval-results --checkpoint <pretrained_model dir> --eval-info "
                f"<output_dir>/eval_info.json --repo-id {repo_id}`."
            ),
        ]
    metrics = summarize_eval_info(eval_info)
    rows = [
        ("Success rate (%)", f"{metrics['pc_success']:.1f}" if "pc_success" in metrics else None),
        ("Average return", f"{metrics['avg_sum_reward']:.3f}" if "avg_sum_reward" in metrics else None),
        ("Episodes", metrics.get("n_episodes")),
    ]
    return ["## Evaluation", _table(rows), f"Measured with:\n\n```bash\n{eval_cli}\n```"]


def _how_to_use(config: RFMPConfig, repo_id: str, eval_cli: str, shape: str, variant: str) -> list[str]:
    return [
        "## How to use",
        (
            f"Install the plugin (distribution `{DISTRIBUTION}`, which brings LeRobot >= 0.6.1). LeRobot's command-line "
            "tools import it by themselves:"
        ),
        f"```bash\n{eval_cli}\n```",
        (
            "In Python, import `lerobot_rfmp` first: it registers the `rfmp` policy type. Without it LeRobot answers "
            "\"Policy type 'rfmp' ... is not registered\"."
        ),
        (
            "```python\n"
            "import lerobot_rfmp  # registers the 'rfmp' policy type with LeRobot\n"
            "from lerobot.policies.factory import make_pre_post_processors\n"
            "from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy\n\n"
            f'policy = RFMPPolicy.from_pretrained("{repo_id}")\n'
            f'preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path="{repo_id}")\n'
            "policy.reset()  # at the start of every episode\n"
            "action = postprocessor(policy.select_action(preprocessor(observation)))\n"
            "```"
        ),
        "Train your own:",
        (
            "```bash\n"
            f"lerobot-rfmp-convert-lasa --shape {shape} --variant {variant} --root data/lasa --no-images\n"
            f"lerobot-train --policy.type=rfmp --policy.manifold={config.manifold} --dataset.repo_id=local/lasa_{shape.lower()}_"
            f"{variant} --dataset.root=data/lasa --policy.repo_id=${{HF_USER}}/<policy_repo_id> --output_dir=outputs/train/rfmp\n"
            "```"
        ),
        "## Citation",
        f"```bibtex\n{PAPER_BIBTEX}\n```",
    ]


def policy_model_card(
    policy: Any,
    dataset_repo_id: str,
    license: str | None = None,
    tags: list[str] | None = None,
    cfg: Any = None,
    dataset_meta: Any = None,
    eval_info: dict | None = None,
    eval_command: str | None = None,
) -> ModelCard:
    """The model card of a trained RFMP policy.

    Args:
        policy: The RFMPPolicy (its config gives the manifold, horizons, features and solver).
        dataset_repo_id: The training dataset's repository id (its label when trained from a local root).
        license: The card's licence identifier (default "apache-2.0", as LeRobot's).
        tags: Extra tags.
        cfg: The TrainPipelineConfig of the run, if known (training settings, dataset root, environment).
        dataset_meta: The LeRobotDatasetMetadata of the training dataset, if known (episodes, frames, tasks).
        eval_info: The contents of a `lerobot-eval` `eval_info.json`, if known.
        eval_command: The command that produced `eval_info`, shown with the results.
    """
    config: RFMPConfig = policy.config
    license = license or "apache-2.0"
    repo_id = config.repo_id or "<hf_user>/<policy_repo_id>"
    tasks = [str(task) for task in dataset_meta.tasks.index] if dataset_meta is not None else []
    lasa = next(filter(None, map(parse_task_description, tasks)), None)
    card_data = ModelCardData(
        license=license,
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted(set(tags or []) | {"robotics", "lerobot", "rfmp", "flow-matching", "riemannian-flow-matching"}),
        model_name="rfmp",
        datasets=[dataset_repo_id] if dataset_repo_id else None,
    )
    shape, variant = lasa if lasa is not None else ("<shape>", config.manifold)
    eval_cli = eval_command or (
        f"lerobot-eval --policy.path={repo_id} --env.type=lasa --env.task={shape} --env.variant={variant} "
        "--eval.n_episodes=7 --eval.batch_size=7 --policy.device=cpu --output_dir=outputs/eval/rfmp"
    )
    sections = [
        *_overview(config, repo_id),
        *_model_details(policy, license),
        *_inputs_and_outputs(config),
        *_training_dataset(dataset_repo_id, dataset_meta, tasks, cfg, lasa),
        *_training(config, cfg),
        *_evaluation(eval_info, eval_cli, repo_id),
        *_how_to_use(config, repo_id, eval_cli, shape, variant),
    ]
    if lasa is not None:
        sections.append(f"```bibtex\n{LASA_BIBTEX}\n```")

    content = f"---\n{card_data.to_yaml()}\n---\n\n" + "\n\n".join(sections) + "\n"
    return ModelCard(content)
