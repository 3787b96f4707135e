"""RFMP's training recipe chosen from the inputs (`lerobot_rfmp.policy.training_recipe`), and the processor factory that
leaves the caller's config alone."""

import json
import sys

import pytest
import torch
from helpers.commands import BIN, run
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_STATE

from experiments.update_cost import LOG_TIMES
from lerobot_rfmp.policy import vision
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy
from lerobot_rfmp.policy.training_recipe import STATE_RECIPE, WINDOW_PIXEL_BUDGET, choose_recipe
from lerobot_rfmp.policy.vision import ImageEncoder


def camera_config(cameras=2, height=96, width=96, **kwargs) -> RFMPConfig:
    inputs = {
        f"observation.images.camera_{index}": PolicyFeature(FeatureType.VISUAL, (3, height, width))
        for index in range(cameras)
    }
    inputs[OBS_STATE] = PolicyFeature(FeatureType.STATE, (6,))
    return RFMPConfig(
        device="cpu",
        input_features=inputs,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (6,))},
        **kwargs,
    )


def test_a_state_policy_keeps_the_state_recipe():
    config = RFMPConfig(
        device="cpu",
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (2,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (2,))},
    )
    RFMPPolicy(config)
    assert config.training_recipe == "state"
    assert {name: getattr(config, name) for name in STATE_RECIPE} == STATE_RECIPE
    assert config.resize_shape is None and config.crop_ratio is None


def test_cameras_give_the_visuomotor_recipe_sized_by_their_number_and_resolution():
    two = choose_recipe({"a": (3, 96, 96), "b": (3, 96, 96)}, context_window=50)
    assert two.name == "visuomotor"
    assert two.values["resize_shape"] == (64, 64) and two.values["observation_stride"] == 10
    # Larger frames are resized to the same working size; more cameras or wider frames: fewer per window.
    assert choose_recipe({"a": (3, 224, 224), "b": (3, 224, 224)}, 50).values == two.values
    three = choose_recipe({key: (3, 96, 96) for key in "abc"}, 50).values
    wide = choose_recipe({"a": (3, 480, 640), "b": (3, 480, 640)}, 50).values
    assert wide["resize_shape"] == (64, 85)
    for values in (three, wide):
        assert values["references_per_sample"] < two.values["references_per_sample"]
    # The encoded pixels per window stay within the budget (the fewest frames excepted).
    window = two.values["references_per_sample"] + 50 // two.values["observation_stride"]
    assert 2 * window * 57 * 57 <= WINDOW_PIXEL_BUDGET
    small = choose_recipe({"a": (3, 48, 48)}, 50).values
    assert small["resize_shape"] == (48, 48)  # never enlarged
    assert choose_recipe({"a": (3, 96, 96)}, 7).values["observation_stride"] == 7  # a divisor of the window


def test_the_recipe_fills_only_the_fields_left_unset():
    config = camera_config(references_per_sample=5, crop_ratio=1.0)
    policy = RFMPPolicy(config)
    assert config.training_recipe == "visuomotor"
    assert config.references_per_sample == 5 and config.crop_ratio == 1.0  # the user's
    assert config.observation_stride == 10 and config.resize_shape == (64, 64)  # the recipe's
    assert policy.model.image_encoder.crop_shape is None
    assert config.observation_delta_indices == list(range(100 - 10 * 9, 101, 10))


def test_a_config_that_sets_its_window_keeps_its_frames_as_they_are():
    config = camera_config(references_per_sample=4, samples_per_reference=2, observation_stride=5)
    policy = RFMPPolicy(config)
    assert config.training_recipe == "custom"
    assert config.resize_shape is None and config.crop_ratio is None and config.image_encoder_dtype is None
    assert policy.model.image_encoder.crop_shape is None and policy.model.image_encoder.resize_shape is None


def test_the_window_comes_from_the_dataset_on_the_command_line(robot_dataset, monkeypatch):
    # What `lerobot-train` does: the window is read before the policy's features are set.
    monkeypatch.setattr(sys, "argv", ["lerobot-train", "--policy.type=rfmp", f"--dataset.root={robot_dataset}"])
    config = RFMPConfig(device="cpu")
    indices = config.observation_delta_indices
    assert config.training_recipe == "visuomotor" and config.observation_stride == 10
    assert len(indices) == config.references_per_sample + 5
    monkeypatch.setattr(sys, "argv", ["lerobot-train", "--policy.type=rfmp"])
    assert len(RFMPConfig(device="cpu").observation_delta_indices) == 50 + 150  # no dataset named: the state recipe


def test_frames_are_resized_and_cropped_at_random_in_training_and_at_the_centre_at_inference():
    encoder = ImageEncoder((3, 96, 96), 8, 16, stages=1, resize_shape=(72, 72), crop_ratio=0.9)
    images = torch.rand(2, 3, 96, 96)
    crops = [encoder.preprocess(images, torch.Generator().manual_seed(seed)) for seed in range(6)]
    assert all(crop.shape == (2, 3, 64, 64) for crop in crops)
    assert any(not torch.equal(crops[0], crop) for crop in crops[1:])
    torch.testing.assert_close(encoder.preprocess(images, torch.Generator().manual_seed(0)), crops[0])
    encoder.eval()
    resized = torch.nn.functional.interpolate(images, size=(72, 72), mode="bilinear", antialias=True)
    torch.testing.assert_close(encoder.preprocess(images), resized[..., 4:68, 4:68])


def test_the_encoder_runs_in_bfloat16_only_where_the_device_computes_it(monkeypatch):
    cpu = torch.device("cpu")
    assert vision.encoder_autocast_dtype("float32", cpu) is None and vision.encoder_autocast_dtype(None, cpu) is None
    assert vision.encoder_autocast_dtype("bfloat16", cpu) is torch.bfloat16
    for computes, expected in ((True, torch.bfloat16), (False, None)):
        monkeypatch.setattr(vision, "cpu_computes_bfloat16", lambda computes=computes: computes)
        assert vision.encoder_autocast_dtype("auto", cpu) is expected
    policy = RFMPPolicy(camera_config(image_encoder_dtype="bfloat16"))
    features = policy.model.encode_images("observation.images.camera_0", torch.rand(2, 3, 96, 96))
    assert features.dtype == torch.float32 and features.shape == (2, policy.config.image_feature_dim)


def test_one_encoder_per_camera_when_asked():
    shared = RFMPPolicy(camera_config())
    separate = RFMPPolicy(camera_config(use_separate_rgb_encoder_per_camera=True))
    assert shared.model.camera_encoders is None and len(separate.model.camera_encoders) == 2
    count = lambda policy: sum(p.numel() for p in policy.model.parameters())
    assert count(separate) > count(shared)
    frame = {f"observation.images.camera_{index}": torch.rand(1, 3, 96, 96) for index in range(2)}
    frame[OBS_STATE] = torch.zeros(1, 6)
    assert torch.isfinite(separate.eval().select_action(frame)).all()


def test_the_processor_factory_leaves_the_callers_config_alone(sshape_dataset):
    # As LeRobot's own policy test does: the processors first, without a dataset, then the policy.
    meta = LeRobotDatasetMetadata("local/lasa_sshape_sphere", root=sshape_dataset("sphere", images=False))
    config = RFMPConfig(device="cpu")
    make_pre_post_processors(config, None)
    assert config.manifold is None
    policy = make_policy(config, ds_meta=meta)
    assert policy.config.manifold == "sphere"


@pytest.mark.slow
def test_lerobot_train_on_a_two_camera_recording_takes_the_visuomotor_recipe(robot_dataset, tmp_path):
    output_dir = tmp_path / "train"
    log = run(
        BIN / "lerobot-train",
        "--policy.type=rfmp",
        "--dataset.repo_id=local/robot",
        f"--dataset.root={robot_dataset}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=2",
        "--save_freq=2",
        "--log_freq=1",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={output_dir}",
    )
    assert "RFMP training recipe 'visuomotor' (2 cameras at 96x96" in log
    assert len(LOG_TIMES.findall(log)) == 2  # the update-cost benchmark reads one update and data time per line
    model_dir = output_dir / "checkpoints" / "last" / "pretrained_model"
    saved = json.loads((model_dir / "config.json").read_text())
    assert saved["training_recipe"] == "visuomotor" and saved["resize_shape"] == [64, 64]
    policy = RFMPPolicy.from_pretrained(model_dir).eval()
    frame = {f"observation.images.camera_{index}": torch.rand(1, 3, 96, 96) for index in range(2)}
    frame[OBS_STATE] = torch.zeros(1, 6)
    assert policy.select_action(frame).shape == (1, 6)


def test_a_manifold_filled_in_without_a_dataset_is_named_as_such(sshape_dataset):
    meta = LeRobotDatasetMetadata("local/lasa_sshape_sphere", root=sshape_dataset("sphere", images=False))
    config = RFMPConfig(
        device="cpu",
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (3,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (3,))},
    )
    RFMPPolicy(config)  # no dataset: Euclidean
    with pytest.raises(ValueError, match="'euclidean' \\(the default of a policy built without a dataset"):
        config.resolve_manifold(meta)
