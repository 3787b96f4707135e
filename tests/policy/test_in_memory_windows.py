"""The training windows gathered from the dataset in memory against those of LeRobot's loader and preprocessor."""

import pytest
import torch
from helpers.commands import BIN, run
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_STATE
from safetensors.torch import load_file
from torch.utils.data import default_collate

from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

# Episodes of the LASA Sshape hold 200 frames each: the first and last frames of episodes, frames near their bounds
# (whose windows reach into the episode before or after) and frames inside them.
FRAMES = [0, 1, 5, 99, 100, 150, 199, 200, 201, 395, 399, 400, 750, 1198, 1200, 1399]


def policy_and_preprocessor(root, **settings):
    meta = LeRobotDatasetMetadata("local/sshape", root=root)
    policy = make_policy(RFMPConfig(device="cpu", in_memory_windows=True, **settings), ds_meta=meta)
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats, dataset_meta=meta)
    return policy, preprocessor


def loaded_batch(root, indices, delta_indices=None):
    """LeRobot's batch of the frames `indices`, windowed by `delta_indices` ({key: deltas}) as its loader does."""
    fps = LeRobotDatasetMetadata("local/sshape", root=root).fps
    delta_timestamps = {key: [d / fps for d in deltas] for key, deltas in (delta_indices or {}).items()} or None
    dataset = LeRobotDataset("local/sshape", root=root, delta_timestamps=delta_timestamps)
    return default_collate([dataset[i] for i in indices])


@pytest.mark.parametrize(
    ("variant", "settings"),
    [
        ("euclidean", {}),  # the state recipe: 200 observations and 165 actions per window
        ("euclidean", {"references_per_sample": 4, "samples_per_reference": 2, "observation_stride": 5}),
        ("sphere", {}),
        ("pose", {}),  # R^3 x S^3 x R: the per-factor normalization
    ],
)
def test_the_windows_in_memory_equal_lerobots_after_normalization(sshape_dataset, variant, settings):
    root = sshape_dataset(variant, images=False)
    policy, preprocessor = policy_and_preprocessor(root, **settings)
    config = policy.config
    windows = {OBS_STATE: config.observation_window, ACTION: config.action_window}
    expected = preprocessor(loaded_batch(root, FRAMES, windows))
    frames = preprocessor(loaded_batch(root, FRAMES))
    assert frames[ACTION].shape == (len(FRAMES), config.action_feature.shape[0])
    gathered = policy.in_memory_windows.windows(frames["index"])
    for key in windows:
        assert torch.equal(gathered[f"{key}_is_pad"], expected[f"{key}_is_pad"])
        torch.testing.assert_close(gathered[key], expected[key], rtol=0, atol=0)
    # The windows cross the episode bounds on both sides, which the masks show.
    assert gathered[f"{OBS_STATE}_is_pad"][:, 0].any() and gathered[f"{OBS_STATE}_is_pad"][:, -1].any()
    # The loss of the frames is the loss of LeRobot's windows (the same draws: the update count is unchanged).
    loss_of_frames, _ = policy.forward(frames)
    loss_of_windows, _ = policy.forward(expected)
    torch.testing.assert_close(loss_of_frames, loss_of_windows)


def test_frames_normalized_otherwise_than_the_held_ones_are_refused(sshape_dataset):
    root = sshape_dataset("euclidean", images=False)
    policy, preprocessor = policy_and_preprocessor(root)
    frames = preprocessor(loaded_batch(root, FRAMES[:3]))
    frames[OBS_STATE] = frames[OBS_STATE] * 1.1  # as with other statistics
    with pytest.raises(ValueError, match="differs from the one held in memory"):
        policy.forward(frames)


def test_the_loader_delivers_frames_only_in_memory_mode(sshape_dataset):
    config = RFMPConfig(device="cpu", in_memory_windows=True)
    assert config.observation_delta_indices is None and config.action_delta_indices is None
    assert len(config.observation_window) == 200 and len(config.action_window) == 165
    config = RFMPConfig(device="cpu")  # outside lerobot-train: the loader builds the windows
    assert config.observation_delta_indices == config.observation_window


def test_a_batch_of_frames_without_a_dataset_in_memory_is_refused(sshape_dataset):
    root = sshape_dataset("euclidean", images=False)
    meta = LeRobotDatasetMetadata("local/sshape", root=root)
    policy = make_policy(RFMPConfig(device="cpu", in_memory_windows=False), ds_meta=meta)
    assert policy.in_memory_windows is None
    preprocessor, _ = make_pre_post_processors(policy.config, dataset_stats=meta.stats, dataset_meta=meta)
    with pytest.raises(ValueError, match="holds no dataset in memory"):
        policy.forward(preprocessor(loaded_batch(root, FRAMES[:2])))


@pytest.mark.slow
def test_lerobot_train_in_memory_trains_the_same_weights_as_with_the_loaders_windows(sshape_dataset, tmp_path):
    root = sshape_dataset("euclidean", images=False)
    weights, logs = {}, {}
    for mode in ("auto", "false"):
        output_dir = tmp_path / mode
        logs[mode] = run(
            BIN / "lerobot-train",
            "--policy.type=rfmp",
            "--dataset.repo_id=local/lasa_sshape",
            f"--dataset.root={root}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            *([] if mode == "auto" else [f"--policy.in_memory_windows={mode}"]),
            "--steps=3",
            "--batch_size=3",
            "--save_freq=3",
            "--env_eval_freq=0",
            "--num_workers=0",
            "--seed=7",
            "--wandb.enable=false",
            f"--output_dir={output_dir}",
        )
        checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
        weights[mode] = load_file(checkpoint / "model.safetensors")
    assert "held in memory" in logs["auto"] and "held in memory" not in logs["false"]
    assert weights["auto"].keys() == weights["false"].keys()
    for name, value in weights["auto"].items():
        torch.testing.assert_close(value, weights["false"][name], msg=name)
    # The checkpoint loads and acts as any other.
    policy = RFMPPolicy.from_pretrained(tmp_path / "auto" / "checkpoints" / "last" / "pretrained_model")
    assert policy.in_memory_windows is None
