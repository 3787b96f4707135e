"""RFMP on every device this machine has: the CPU always, CUDA where `torch.cuda.is_available()` (skipped with the
reason elsewhere). Training updates under mixed precision, sampling on the manifold, checkpoints between devices."""

import pytest
import torch
from helpers.commands import BIN, run
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
DEVICES = ["cpu", pytest.param("cuda", marks=CUDA)]
# Mixed precision per device: bfloat16 on the CPU, float16 (LeRobot's AMP with accelerate) and bfloat16 on CUDA.
AUTOCAST = [("cpu", torch.bfloat16), pytest.param("cuda", torch.float16, marks=CUDA)]
SPECS = {"sphere": 3, "euclidean:3,sphere:4,euclidean:1": 8}


def policy_on(device: str, manifold: str, images: bool = False, **kwargs) -> RFMPPolicy:
    dim = SPECS[manifold]
    inputs = {OBS_STATE: PolicyFeature(FeatureType.STATE, (dim,))}
    if images:
        inputs[OBS_IMAGE] = PolicyFeature(FeatureType.VISUAL, (3, 32, 32))
    config = RFMPConfig(
        manifold=manifold,
        device=device,
        input_features=inputs,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (dim,))},
        references_per_sample=4,
        samples_per_reference=2,
        observation_stride=1,
        context_window=4,
        references_past_end=2,
        **kwargs,
    )
    return RFMPPolicy(config).to(device)


def on_manifold(manifold: str, shape: tuple[int, ...], device: str, generator: torch.Generator) -> torch.Tensor:
    points = torch.randn(*shape, SPECS[manifold], generator=generator)
    if manifold == "sphere":
        return torch.nn.functional.normalize(points, dim=-1).to(device)
    points[..., 3:7] = torch.nn.functional.normalize(points[..., 3:7].abs(), dim=-1)  # one hemisphere
    return points.to(device)


def training_batch(policy: RFMPPolicy, device: str) -> dict[str, torch.Tensor]:
    config, generator = policy.config, torch.Generator().manual_seed(0)
    num_obs, num_actions = len(config.observation_delta_indices), len(config.action_delta_indices)
    batch = {
        OBS_STATE: on_manifold(config.manifold, (2, num_obs), device, generator),
        f"{OBS_STATE}_is_pad": torch.zeros(2, num_obs, dtype=torch.bool, device=device),
        ACTION: on_manifold(config.manifold, (2, num_actions), device, generator),
        f"{ACTION}_is_pad": torch.zeros(2, num_actions, dtype=torch.bool, device=device),
    }
    if config.image_features:
        batch[OBS_IMAGE] = torch.rand(2, num_obs, 3, 32, 32, generator=generator).to(device)
        batch[f"{OBS_IMAGE}_is_pad"] = batch[f"{OBS_STATE}_is_pad"]
    return batch


@pytest.mark.parametrize(("device", "dtype"), AUTOCAST)
@pytest.mark.parametrize("manifold", list(SPECS))
def test_a_training_update_under_mixed_precision_and_chunks_on_the_manifold(device, dtype, manifold):
    policy = policy_on(device, manifold, images=True, image_encoder_dtype="float32")
    with torch.autocast(device, dtype=dtype):
        loss, _ = policy.forward(training_batch(policy, device))
    loss.backward()
    grads = [p.grad for p in policy.model.parameters() if p.grad is not None]
    assert loss.dtype == torch.float32 and torch.isfinite(loss) and all(torch.isfinite(g).all() for g in grads)
    policy.update()
    policy.eval()
    generator = torch.Generator().manual_seed(1)
    frame = {OBS_STATE: on_manifold(manifold, (1,), device, generator), OBS_IMAGE: torch.rand(1, 3, 32, 32).to(device)}
    with torch.autocast(device, dtype=dtype):
        chunk = policy.predict_action_chunk(frame)
    assert chunk.device.type == device and chunk.dtype == torch.float32
    sphere = slice(0, 3) if manifold == "sphere" else slice(3, 7)
    torch.testing.assert_close(chunk[..., sphere].norm(dim=-1), torch.ones(1, 16, device=device), atol=1e-5, rtol=0)


@pytest.mark.parametrize("device", DEVICES)
def test_the_encoder_in_bfloat16_where_asked_on_the_device(device):
    policy = policy_on(device, "sphere", images=True, image_encoder_dtype="bfloat16")
    loss, _ = policy.forward(training_batch(policy, device))
    loss.backward()
    assert torch.isfinite(loss) and policy.model.image_encoder.trunk[0].weight.grad.dtype == torch.float32


@pytest.mark.parametrize("device", DEVICES)
def test_a_checkpoint_saved_on_the_cpu_acts_alike_on_the_device(device, tmp_path):
    trained = policy_on("cpu", "sphere")
    trained.save_pretrained(tmp_path)
    loaded = RFMPPolicy.from_pretrained(
        tmp_path, config=RFMPConfig.from_pretrained(tmp_path, cli_overrides=[f"--device={device}"])
    )
    assert next(loaded.parameters()).device.type == device
    frame = {OBS_STATE: torch.tensor([[0.0, 0.6, 0.8]])}
    noise = torch.tensor([[0.0, 0.0, 1.0]])
    expected = trained.eval().predict_action_chunk(frame, noise=noise)
    actual = loaded.eval().predict_action_chunk({OBS_STATE: frame[OBS_STATE].to(device)}, noise=noise.to(device))
    torch.testing.assert_close(actual.cpu(), expected, atol=1e-4, rtol=0)


@CUDA
@pytest.mark.slow
def test_lerobot_train_and_eval_on_cuda_with_amp(sshape_dataset, tmp_path):
    output_dir = tmp_path / "train"
    run(
        BIN / "lerobot-train",
        "--policy.type=rfmp",
        "--dataset.repo_id=local/lasa_sshape_sphere",
        f"--dataset.root={sshape_dataset('sphere', images=False)}",
        "--policy.device=cuda",
        "--policy.use_amp=true",
        "--policy.push_to_hub=false",
        "--policy.references_per_sample=16",
        "--steps=4",
        "--batch_size=4",
        "--save_freq=4",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={output_dir}",
    )
    log = run(
        BIN / "lerobot-eval",
        f"--policy.path={output_dir / 'checkpoints' / 'last' / 'pretrained_model'}",
        "--policy.device=cuda",
        "--env.type=lasa",
        "--env.variant=sphere",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--eval.use_async_envs=false",
        f"--output_dir={tmp_path / 'eval'}",
    )
    assert "pc_success" in log
