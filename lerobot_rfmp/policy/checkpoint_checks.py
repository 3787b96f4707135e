"""The checks of a checkpoint before an RFMP policy acts on it: its config, its features, its weights and the
normalization statistics saved beside them, each failure a ValueError that names the file and the way out."""

import json
from pathlib import Path

import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies.utils import log_model_loading_keys
from lerobot.utils.constants import ACTION
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import Tensor

from lerobot_rfmp.geometry.manifolds import spec_of_codes
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.processor_rfmp import NORMALIZATION_STATISTICS, check_finite_statistics

# The buffer of the manifold the weights were trained on (`factor_codes`); checkpoints written before it had none.
MANIFOLD_BUFFER = "action_manifold"
# The statistics that LeRobot's normalization modes scale by, one value per dimension of a feature ("count" is not).
SCALING_STATISTICS = {name for names in NORMALIZATION_STATISTICS.values() for name in names}


def checked_weights(
    model_file: str, expected: dict[str, Tensor], config: RFMPConfig, action_dim: int, strict: bool
) -> dict[str, Tensor]:
    """The tensors of `model_file`, checked against the policy's state dict `expected`.

    Args:
        model_file: The checkpoint's `model.safetensors`.
        expected: The state dict of the policy its config describes.
        config: That config (its manifold and horizon name what disagrees).
        action_dim: The dimension of an action.
        strict: Refuse missing and unexpected tensors (else LeRobot's warnings list them).

    Returns:
        The tensors, which read, have the policy's shapes, are finite and were trained on the config's manifold.

    Raises:
        ValueError: naming the file, the tensors and the way out, for each of these failures.
    """
    try:
        tensors = load_file(model_file)
    except (SafetensorError, OSError) as error:
        raise ValueError(
            f"{model_file} cannot be read as a safetensors file ({error}): it is truncated or not the weights "
            "file that LeRobot wrote. Copy the checkpoint's model.safetensors again."
        ) from error
    missing = [key for key in expected if key not in tensors and key != MANIFOLD_BUFFER]
    unexpected = [key for key in tensors if key not in expected]
    if not strict:
        log_model_loading_keys(missing, unexpected)  # LeRobot's warnings, as without strict loading
    elif missing or unexpected:
        raise ValueError(
            f"{model_file} does not hold the tensors of the RFMP policy its config.json describes: missing "
            f"{_some(missing)}, unexpected {_some(unexpected)}. A policy would act on random weights where "
            "tensors are missing: use the complete model.safetensors that was saved with this config.json."
        )
    for key, tensor in tensors.items():
        if key in expected and tensor.shape != expected[key].shape:
            raise ValueError(
                f"The tensor '{key}' of {model_file} has shape {tuple(tensor.shape)}; the policy its config.json "
                f"describes has {tuple(expected[key].shape)}: the config's features, horizon ({config.horizon}, "
                f"chunks of {config.horizon} x {action_dim} values), hidden_dim or num_layers are "
                "not those the weights were trained with. Use the config.json saved with the weights."
            )
    nonfinite = [key for key, tensor in tensors.items() if tensor.is_floating_point() and not tensor.isfinite().all()]
    if nonfinite:
        raise ValueError(
            f"The weights {_some(nonfinite)} of {model_file} hold NaN or infinite values (the training diverged, "
            "or the file is corrupt): the policy would give NaN actions. Use an earlier checkpoint."
        )
    trained_on = tensors.get(MANIFOLD_BUFFER)
    if trained_on is not None and not torch.equal(trained_on, expected[MANIFOLD_BUFFER].cpu()):
        raise ValueError(
            f"The weights of {model_file} were trained on the manifold '{spec_of_codes(trained_on)}', but the "
            f"config says '{config.manifold}': the policy would sample its actions on the wrong manifold. Put "
            "the manifold the checkpoint was trained on back into its config.json (or --policy.manifold)."
        )
    return tensors


def require_rfmp_config(config) -> None:
    """Raise TypeError with the way out if `config` is not an RFMPConfig (a checkpoint of another policy type).

    `RFMPPolicy.from_pretrained` builds the policy from whatever config the checkpoint's `config.json` names.
    """
    if not isinstance(config, RFMPConfig):
        policy_type = getattr(config, "type", type(config).__name__)
        raise TypeError(
            f"This checkpoint holds a '{policy_type}' policy ({type(config).__name__}), not an RFMP one "
            f"(type 'rfmp'). Load it with its own class: "
            f"`lerobot.policies.factory.get_policy_class('{policy_type}').from_pretrained(...)`, or let "
            "`lerobot-eval --policy.path=...` pick the class from config.json."
        )


def _some(keys: list[str], shown: int = 4) -> str:
    """The first `shown` of `keys` and how many there are, for a message."""
    if not keys:
        return "none"
    return f"{keys[:shown]}" + (f" and {len(keys) - shown} more" if len(keys) > shown else "")


def read_config(directory: Path, **kwargs) -> PreTrainedConfig:
    """The config of the checkpoint in `directory`; a ValueError names its config.json where it does not parse."""
    config_file = directory / "config.json"
    hub_kwargs = {k: kwargs[k] for k in ("force_download", "local_files_only", "revision") if k in kwargs}
    try:
        return PreTrainedConfig.from_pretrained(directory, **hub_kwargs)
    except FileNotFoundError:
        raise
    except Exception as error:  # draccus and json raise many types; every one means the file is unusable
        raise ValueError(
            f"{config_file} is not a valid policy config ({type(error).__name__}: {error}). Use the config.json "
            "that was saved with the checkpoint."
        ) from error


def check_features_as_trained(config: RFMPConfig, directory: Path) -> None:
    """Raise ValueError when `config` (made from an environment or a dataset, as `lerobot-eval` and `make_policy`
    do) gives a feature another shape than the checkpoint's `config.json`."""
    if not (directory / "config.json").is_file():
        return  # LeRobot's loading names what is missing
    saved = json.loads((directory / "config.json").read_text())
    features = {**config.input_features, **config.output_features}
    for key, feature in {**saved.get("input_features", {}), **saved.get("output_features", {})}.items():
        if key in features and tuple(features[key].shape) != tuple(feature["shape"]):
            raise ValueError(
                f"The checkpoint {directory} was trained with '{key}' of shape {tuple(feature['shape'])} on the "
                f"manifold '{saved.get('manifold')}' (its config.json), but the environment or dataset it is used "
                f"with gives {tuple(features[key].shape)}: use it where its features are (for the LASA environment, "
                "the --env.variant it was trained on)."
            )


def check_processor_statistics(config: RFMPConfig, directory: Path) -> None:
    """The normalization statistics saved beside the weights (LeRobot's processor state files, `*.safetensors`)
    must be finite and fit the config's state and action; raises ValueError naming the file and the statistic."""
    for path in sorted(directory.glob("*processor*.safetensors")):
        try:
            flat = load_file(path)
        except (SafetensorError, OSError) as error:
            raise ValueError(f"{path} cannot be read as a safetensors file ({error}): it is truncated.") from error
        stats: dict[str, dict[str, Tensor]] = {}
        for name, value in flat.items():
            key, _, statistic = name.rpartition(".")
            stats.setdefault(key, {})[statistic] = value
        check_finite_statistics(stats, str(path))
        for key, feature in (("observation.state", config.robot_state_feature), (ACTION, config.action_feature)):
            for statistic, value in stats.get(key, {}).items():
                scales = statistic in SCALING_STATISTICS
                if feature is not None and scales and tuple(value.shape) != tuple(feature.shape):
                    raise ValueError(
                        f"The normalization statistic '{key}.{statistic}' in {path} has shape {tuple(value.shape)}, "
                        f"but the config's '{key}' has {tuple(feature.shape)}: the processors are not this "
                        "policy's. Use the files saved with the checkpoint."
                    )
