"""Visuomotor RFMP: the ResNet-18 encoder, image conditioning, and the errors for bad images."""

from pathlib import Path

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from torch import nn

from lerobot_rfmp.policy import vision
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy
from lerobot_rfmp.policy.vision import ImageEncoder, SpatialSoftmax, cpu_computes_bfloat16

IMAGE = (3, 48, 48)


def visuomotor_config(with_state=True, **kwargs) -> RFMPConfig:
    inputs = {"observation.image": PolicyFeature(FeatureType.VISUAL, IMAGE)}
    if with_state:
        inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (3,))
    return RFMPConfig(
        **{
            "manifold": "sphere",
            "device": "cpu",
            "input_features": inputs,
            "output_features": {"action": PolicyFeature(FeatureType.ACTION, (3,))},
            # Every window field set: the config's own recipe ("custom"), as the tests below size their windows.
            "references_per_sample": 2,
            "samples_per_reference": 3,
            "observation_stride": 1,
            "context_window": 6,
            "references_past_end": 2,
            **kwargs,
        }
    )


def visuomotor_batch(config: RFMPConfig, batch_size=2) -> dict[str, torch.Tensor]:
    num_obs, num_actions = len(config.observation_delta_indices), len(config.action_delta_indices)
    sphere = lambda *shape: torch.nn.functional.normalize(torch.randn(*shape, 3), dim=-1)
    return {
        "observation.image": torch.rand(batch_size, num_obs, *IMAGE),
        "observation.image_is_pad": torch.zeros(batch_size, num_obs, dtype=torch.bool),
        "observation.state": sphere(batch_size, num_obs),
        "observation.state_is_pad": torch.zeros(batch_size, num_obs, dtype=torch.bool),
        "action": sphere(batch_size, num_actions),
        "action_is_pad": torch.zeros(batch_size, num_actions, dtype=torch.bool),
    }


def test_encoder_is_a_resnet18_with_group_norm_and_spatial_softmax():
    encoder = ImageEncoder(IMAGE, num_keypoints=16, feature_dim=32)
    modules = list(encoder.modules())
    assert not any(isinstance(m, nn.BatchNorm2d) for m in modules)
    assert sum(isinstance(m, nn.GroupNorm) for m in modules) == 20  # ResNet-18's 20 normalization layers
    assert isinstance(encoder.pool, SpatialSoftmax)
    assert not any(isinstance(m, (nn.AdaptiveAvgPool2d, nn.AvgPool2d)) for m in modules)
    assert encoder(torch.rand(2, 5, *IMAGE)).shape == (2, 5, 32)


def test_spatial_softmax_finds_a_bright_spot():
    pool = SpatialSoftmax(in_channels=1, num_keypoints=1, height=5, width=5)
    with torch.no_grad():
        pool.keypoint_logits.weight.fill_(50.0)
        pool.keypoint_logits.bias.zero_()
    features = torch.zeros(1, 1, 5, 5)
    features[0, 0, 1, 4] = 1.0  # row 1 (y = -0.5), column 4 (x = 1)
    torch.testing.assert_close(pool(features)[0, 0], torch.tensor([1.0, -0.5]), atol=1e-4, rtol=0)


def test_local_pretrained_weights_are_loaded(tmp_path):
    import torchvision

    resnet = torchvision.models.resnet18(weights=None)
    torch.save(resnet.state_dict(), tmp_path / "resnet18.pth")
    encoder = ImageEncoder(IMAGE, 16, 32, pretrained_weights=tmp_path / "resnet18.pth")
    torch.testing.assert_close(encoder.trunk[0].weight, resnet.conv1.weight)
    torch.save({"something": torch.zeros(1)}, tmp_path / "other.pth")
    with pytest.raises(ValueError, match="no ResNet-18 weights"):
        ImageEncoder(IMAGE, 16, 32, pretrained_weights=tmp_path / "other.pth")


@pytest.mark.parametrize("with_state", [True, False])
def test_visuomotor_training_and_inference(with_state):
    config = visuomotor_config(with_state=with_state, use_state=with_state)
    policy = RFMPPolicy(config)
    assert policy.model.uses_state is with_state
    loss, _ = policy.forward(visuomotor_batch(config))
    loss.backward()
    assert torch.isfinite(loss)
    assert policy.model.image_encoder.trunk[0].weight.grad is not None  # trained end to end
    policy.eval()
    frame = {"observation.image": torch.rand(2, *IMAGE), "observation.state": visuomotor_batch(config)["action"][:, 0]}
    for _ in range(5):
        action = policy.select_action(frame)
    assert action.shape == (2, 3)
    torch.testing.assert_close(action.norm(dim=-1), torch.ones(2), atol=1e-5, rtol=0)


def test_training_encodes_the_whole_window_once_when_the_frames_in_use_outnumber_it(monkeypatch):
    # 4 references x (1 + 3 draws) = 16 frames in use, from a window of 6 + 4 = 10 frames.
    config = visuomotor_config(references_per_sample=4, samples_per_reference=3, state_noise_std=0.05)
    policy = RFMPPolicy(config)
    batch = visuomotor_batch(config)
    encoded = []
    policy.model.image_encoder.register_forward_hook(lambda module, args, out: encoded.append(args[0].shape[:-3]))

    def loss_and_encoder_grad():
        policy.model.zero_grad()
        loss, _ = policy.forward(batch)
        loss.backward()
        return loss.detach(), policy.model.image_encoder.trunk[0].weight.grad.clone()

    assert policy.model.encodes_whole_window(10)
    whole_window = loss_and_encoder_grad()
    assert encoded == [(2, 10)]  # each of the 2 windows' 10 frames once
    monkeypatch.setattr(policy.model, "encodes_whole_window", lambda window_length: False)
    frames_in_use = loss_and_encoder_grad()
    assert encoded[1:] == [(2, 4, 3), (2, 4, 1)]  # the context frames of every draw, then the references
    torch.testing.assert_close(whole_window, frames_in_use, atol=1e-5, rtol=1e-4)


def test_each_frame_is_encoded_once_at_inference():
    policy = RFMPPolicy(visuomotor_config()).eval()
    calls = []
    policy.ema_model.image_encoder.register_forward_hook(lambda *args: calls.append(args[1][0].shape[0]))
    frame = {"observation.image": torch.rand(1, *IMAGE), "observation.state": torch.tensor([[0.0, 0.0, 1.0]])}
    for _ in range(8):
        policy.select_action(frame)
    assert calls == [1] * 8  # one image per step, replans included


@pytest.mark.parametrize(
    "change,message",
    [
        (lambda f: f.pop("observation.image"), "no 'observation.image' feature"),
        (lambda f: f.update({"observation.image": torch.rand(1, 1, 48, 48)}), r"must have shape \(batch, 3, 48, 48\)"),
        (lambda f: f["observation.image"].fill_(float("nan")), "'observation.image' contains NaN"),
    ],
)
def test_bad_images_are_named(change, message):
    policy = RFMPPolicy(visuomotor_config())
    frame = {"observation.image": torch.rand(1, *IMAGE), "observation.state": torch.tensor([[0.0, 0.0, 1.0]])}
    change(frame)
    with pytest.raises(ValueError, match=message):
        policy.select_action(frame)


def test_image_feature_of_the_wrong_shape_in_the_config_is_named():
    config = visuomotor_config()
    config.input_features["observation.image"] = PolicyFeature(FeatureType.VISUAL, (1, 48, 48))
    with pytest.raises(ValueError, match=r"`observation.image` must be a \(3, height, width\) image"):
        RFMPPolicy(config)


def test_training_batch_with_images_of_the_wrong_shape_is_named():
    config = visuomotor_config()
    batch = visuomotor_batch(config)
    batch["observation.image"] = batch["observation.image"][:, :, :, :32]
    with pytest.raises(ValueError, match=r"must have shape \(batch, time, 3, 48, 48\)"):
        RFMPPolicy(config).forward(batch)


@pytest.mark.parametrize(("stages", "maps"), [(1, (64, 12, 12)), (2, (128, 6, 6)), (3, (256, 3, 3)), (4, (512, 2, 2))])
def test_encoder_keeps_the_chosen_resnet_stages(stages, maps):
    encoder = ImageEncoder(IMAGE, num_keypoints=8, feature_dim=16, stages=stages)
    assert encoder.trunk(torch.rand(1, *IMAGE)).shape[1:] == maps
    assert encoder.pool.grid.shape == (maps[1] * maps[2], 2)  # the keypoints pool the trunk's last map
    assert encoder(torch.rand(3, *IMAGE)).shape == (3, 16)


def test_mixed_precision_runs_the_trunk_in_bfloat16_and_the_flow_in_float32():
    from accelerate import Accelerator
    from accelerate.state import AcceleratorState

    config = visuomotor_config(with_state=False, use_state=False, image_encoder_stages=2)
    policy = RFMPPolicy(config)
    trunk_dtypes = []
    policy.model.image_encoder.trunk.register_forward_hook(lambda module, args, out: trunk_dtypes.append(out.dtype))
    field_dtypes = []
    policy.model.vector_field.register_forward_hook(lambda module, args, out: field_dtypes.append(out.dtype))
    # What `lerobot-train --policy.use_amp=true --policy.device=cpu` sets up. Accelerate keeps one state per
    # process (other tests may have made one): start from a fresh state and leave none behind.
    AcceleratorState._reset_state(reset_partial_state=True)
    try:
        accelerator = Accelerator(cpu=True, mixed_precision="bf16")
        with accelerator.autocast():
            loss, _ = policy.forward(visuomotor_batch(config))
    finally:
        AcceleratorState._reset_state(reset_partial_state=True)
    loss.backward()
    assert set(trunk_dtypes) == {torch.bfloat16} and field_dtypes == [torch.float32] and loss.dtype == torch.float32
    assert torch.isfinite(policy.model.image_encoder.trunk[0].weight.grad).all()
    policy.eval()
    with torch.autocast("cpu", dtype=torch.bfloat16):  # what `lerobot-eval --policy.use_amp=true` does
        action = policy.select_action({"observation.image": torch.rand(2, *IMAGE)})
    assert action.dtype == torch.float32
    torch.testing.assert_close(action.norm(dim=-1), torch.ones(2), atol=1e-6, rtol=0)


def test_strided_windows_train_on_the_chunks_of_their_references():
    config = visuomotor_config(
        with_state=False, use_state=False, observation_stride=3, context_window=6, references_per_sample=4
    )
    # 2 context observations and 4 references, 3 frames apart; actions from the first reference on, every frame.
    assert config.observation_delta_indices == [-13, -10, -7, -4, -1, 2]
    assert config.action_delta_indices == list(range(-7, 2 + config.horizon))
    policy = RFMPPolicy(config)
    batch = visuomotor_batch(config)
    targets = []
    policy.model.action_space.path.sample_location_and_conditional_flow = lambda x0, x1, t: (
        targets.append(x1) or (x0, x0)
    )
    policy.forward(batch)
    chunks = targets[0].view(2, 4, config.samples_per_reference, config.horizon, 3)[:, :, 0]
    for j in range(4):
        torch.testing.assert_close(chunks[:, j], batch["action"][:, 3 * j : 3 * j + config.horizon])


def test_context_gaps_at_inference_lie_on_the_training_grid():
    config = visuomotor_config(with_state=False, use_state=False, observation_stride=3, context_window=6)
    policy = RFMPPolicy(config).eval()
    gaps = []
    generate = policy.ema_model.generate_actions
    policy.ema_model.generate_actions = lambda reference, context, gap, **kw: (
        gaps.append(gap) or generate(reference, context, gap, **kw)
    )
    for _ in range(40):
        policy.select_action({"observation.image": torch.rand(1, *IMAGE)})
    gaps = torch.cat(gaps).tolist()
    # A replan per frame: none before 3 frames of history (the training windows' first references have none either).
    assert policy.config.n_action_steps == 1 and gaps[:3] == [0, 0, 0]
    assert set(gaps[3:]) == {3, 6}


def test_a_checkpoint_loads_without_the_backbone_file_it_was_trained_from(tmp_path):
    import torchvision

    torch.save(torchvision.models.resnet18(weights=None).state_dict(), tmp_path / "resnet18.pth")
    policy = RFMPPolicy(visuomotor_config(pretrained_backbone_weights=str(tmp_path / "resnet18.pth")))
    with torch.no_grad():
        policy.ema_model.image_encoder.trunk[0].weight.add_(1.0)  # the checkpoint's weights differ from the file
    policy.save_pretrained(tmp_path / "checkpoint")
    (tmp_path / "resnet18.pth").unlink()  # as on another machine
    loaded = RFMPPolicy.from_pretrained(tmp_path / "checkpoint")
    torch.testing.assert_close(
        loaded.ema_model.image_encoder.trunk[0].weight, policy.ema_model.image_encoder.trunk[0].weight
    )
    assert loaded.config.pretrained_backbone_weights == str(tmp_path / "resnet18.pth")  # still recorded


def test_bfloat16_support_is_read_from_the_cpu_flags():
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.exists():
        pytest.skip("no /proc/cpuinfo on this system")
    flags = set(next(line for line in cpuinfo.read_text().splitlines() if line.startswith("flags")).split())
    assert cpu_computes_bfloat16() == bool(flags & {"avx512_bf16", "amx_bf16"})


@pytest.mark.parametrize("native,use_amp,warned", [(False, True, True), (True, True, False), (False, False, False)])
def test_mixed_precision_on_a_cpu_that_emulates_bfloat16_is_warned_of(monkeypatch, caplog, native, use_amp, warned):
    monkeypatch.setattr(vision, "cpu_computes_bfloat16", lambda: native)  # the CPU's flags cannot be changed here
    with caplog.at_level("WARNING", logger="lerobot_rfmp.policy.vision"):
        RFMPPolicy(visuomotor_config(use_amp=use_amp))
    assert ("--policy.use_amp=false" in caplog.text) == warned
