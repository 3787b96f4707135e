"""Evaluation results on the model card of a pushed policy: `lerobot-rfmp-push-eval-results`."""

import argparse
import json
import math
from pathlib import Path

from huggingface_hub import HfApi

from lerobot_rfmp.hub.checks import MissingHubTokenError, check_repo_id, check_token
from lerobot_rfmp.hub.model_card import policy_model_card


def read_eval_info(path: Path) -> dict:
    """The contents of a `lerobot-eval` `eval_info.json`; raises ValueError naming the file unless it is a JSON
    object whose overall results ("overall", or the object itself) hold at least one episode (`n_episodes`) and a
    finite success rate (`pc_success`): a card without them would say that no results were provided."""
    try:
        eval_info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not JSON ({error}); pass the eval_info.json that lerobot-eval wrote.") from error
    overall = eval_info.get("overall", eval_info) if isinstance(eval_info, dict) else None
    if not isinstance(overall, dict):
        raise ValueError(  # noqa: TRY004  (a file's contents: the command reports ValueErrors as usage errors)
            f"{path} holds a JSON {type(eval_info).__name__}, not lerobot-eval's results (an object with "
            "'overall': {'pc_success': ..., 'n_episodes': ...}); pass the eval_info.json that lerobot-eval wrote."
        )
    episodes, success = overall.get("n_episodes"), overall.get("pc_success")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(
            f"{path} has no evaluated episodes ('n_episodes' of its overall results is {episodes!r}): there are no "
            "results to put on the card. Pass the eval_info.json of a lerobot-eval run with --eval.n_episodes >= 1."
        )
    if isinstance(success, bool) or not isinstance(success, int | float) or not math.isfinite(success):
        raise ValueError(
            f"{path} has no success rate ('pc_success' of its overall results is {success!r}): there are no "
            "results to put on the card. Pass the eval_info.json that lerobot-eval wrote."
        )
    return eval_info


def push_eval_results(
    checkpoint: str | Path,
    eval_info_path: str | Path,
    repo_id: str | None = None,
    eval_command: str | None = None,
) -> str:
    """Rewrite the model card of a pushed policy with the results of a `lerobot-eval` run; returns the commit URL.

    Args:
        checkpoint: The local `pretrained_model` directory that was pushed (with `config.json`, `model.safetensors`
            and `train_config.json`).
        eval_info_path: The `eval_info.json` written by `lerobot-eval`.
        repo_id: The policy's repository (default: the `repo_id` of the checkpoint's config).
        eval_command: The `lerobot-eval` command line, shown with the results.
    """
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

    checkpoint, eval_info_path = Path(checkpoint), Path(eval_info_path)
    # A local directory, checked here: `from_pretrained` would take a missing path for a Hub repo id.
    missing = [name for name in ("config.json", "model.safetensors") if not (checkpoint / name).is_file()]
    if missing:
        raise ValueError(
            f"{checkpoint} is not a saved policy directory (no {' or '.join(missing)}); pass the "
            "`checkpoints/<step>/pretrained_model` directory that was pushed."
        )
    if not eval_info_path.is_file():
        raise ValueError(f"{eval_info_path} does not exist; pass the eval_info.json that lerobot-eval wrote.")
    eval_info = read_eval_info(eval_info_path)
    policy = RFMPPolicy.from_pretrained(checkpoint)
    repo_id = check_repo_id(repo_id or policy.config.repo_id, "repo_id")
    check_token("write the card on the Hub's web page")
    policy.config.repo_id = repo_id
    cfg = TrainPipelineConfig.from_pretrained(checkpoint) if (checkpoint / "train_config.json").exists() else None
    dataset_meta = None
    if cfg is not None and cfg.dataset.root is not None and Path(cfg.dataset.root).exists():
        from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

        dataset_meta = LeRobotDatasetMetadata(cfg.dataset.repo_id, root=cfg.dataset.root)
    card = policy_model_card(
        policy,
        cfg.dataset.repo_id if cfg is not None else "",
        policy.config.license,
        policy.config.tags,
        cfg=cfg,
        dataset_meta=dataset_meta,
        eval_info=eval_info,
        eval_command=eval_command,
    )
    info = HfApi().upload_file(
        path_or_fileobj=str(card).encode(),
        path_in_repo="README.md",
        repo_id=repo_id,
        repo_type="model",
        commit_message="Add evaluation results to the model card",
    )
    return info.commit_url


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="lerobot-rfmp-push-eval-results",
        description="Add the results of a lerobot-eval run to the model card of a pushed RFMP policy.",
    )
    parser.add_argument("--checkpoint", required=True, type=Path, help="the pushed pretrained_model directory")
    parser.add_argument("--eval-info", required=True, type=Path, help="eval_info.json written by lerobot-eval")
    parser.add_argument("--repo-id", help="the policy's repository (default: the repo_id of the checkpoint)")
    parser.add_argument("--eval-command", help="the lerobot-eval command line, shown with the results")
    args = parser.parse_args(argv)
    try:
        url = push_eval_results(args.checkpoint, args.eval_info, args.repo_id, args.eval_command)
    except (ValueError, MissingHubTokenError) as error:
        parser.error(str(error))
    print(f"Updated the model card: {url}")
