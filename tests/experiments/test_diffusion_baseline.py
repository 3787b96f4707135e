"""LeRobot's diffusion policy, the baseline, trained with our configs by `lerobot-train` and evaluated by
`lerobot-eval` in the LASA environment."""

import json
from pathlib import Path

import pytest
from helpers.commands import BIN, lerobot_eval_on_lasa, run

pytest.importorskip("diffusers")

CONFIGS = Path(__file__).parents[2] / "configs"

# The state-based diffusion policy observes `observation.environment_state`, a copy of the state, besides the state
# (LeRobot's diffusion policy needs an image or an environment state).
ENV_STATE_OBS_TYPE = "environment_state_agent_pos"


def train_then_evaluate(config: Path, dataset: Path, obs_type: str, variant: str, tmp_path: Path) -> dict:
    train_dir = tmp_path / "train"
    run(
        str(BIN / "lerobot-train"),
        f"--config_path={config}",
        f"--dataset.root={dataset}",
        "--steps=5",
        "--batch_size=4",
        "--save_freq=5",
        "--log_freq=5",
        "--num_workers=0",
        f"--output_dir={train_dir}",
    )
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    config_json = json.loads((checkpoint / "config.json").read_text())
    lerobot_eval_on_lasa(
        checkpoint,
        tmp_path / "eval",
        variant,
        "--policy.num_inference_steps=10",  # fewer denoising steps than the config's 100, to keep the test short
        f"--env.obs_type={obs_type}",
        "--env.episode_length=40",
    )
    return config_json


@pytest.mark.slow
def test_visuomotor_diffusion_trains_and_evaluates_from_pixels(sshape_dataset, tmp_path):
    dataset = sshape_dataset("euclidean")
    config = train_then_evaluate(
        CONFIGS / "diffusion_lasa_sshape_euclidean_visuomotor.json", dataset, "pixels_agent_pos", "euclidean", tmp_path
    )
    assert config["type"] == "diffusion"
    assert set(config["input_features"]) == {"observation.state", "observation.image"}
    assert (config["horizon"], config["n_action_steps"], config["n_obs_steps"]) == (8, 4, 2)
    assert config["down_dims"] == [64, 128, 256] and config["pretrained_backbone_weights"] is None


@pytest.mark.slow
def test_state_diffusion_trains_and_evaluates_from_states(sshape_dataset, tmp_path):
    dataset = sshape_dataset("sphere", images=False, environment_state=True)
    config = train_then_evaluate(
        CONFIGS / "diffusion_lasa_sshape_sphere.json", dataset, ENV_STATE_OBS_TYPE, "sphere", tmp_path
    )
    assert set(config["input_features"]) == {"observation.state", "observation.environment_state"}


@pytest.mark.parametrize("name", ["euclidean", "sphere", "euclidean_visuomotor", "sphere_visuomotor"])
def test_diffusion_configs_satisfy_the_policy_constraints(name):
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    policy = json.loads((CONFIGS / f"diffusion_lasa_sshape_{name}.json").read_text())["policy"]
    policy.pop("type")
    policy["down_dims"] = tuple(policy["down_dims"])
    policy.pop("normalization_mapping")
    config = DiffusionConfig(**policy)  # checks horizon % 2 ** len(down_dims) == 0
    assert config.n_action_steps <= config.horizon - config.n_obs_steps + 1
    assert config.pretrained_backbone_weights is None and config.use_group_norm
