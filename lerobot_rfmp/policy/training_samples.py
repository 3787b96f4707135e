"""RFMP's flow-matching samples from LeRobot's training windows.

A loaded window holds `C + R` observations `observation_stride` frames apart, C = context_window / stride of context
behind the first of the R = `references_per_sample` references (`RFMPConfig.observation_delta_indices`), and every
action from the first reference to the end of the last reference's chunk (`RFMPConfig.action_delta_indices`).
Reference j sits at window position C + j; each one yields K = `samples_per_reference` samples, each with its own
context observation, drawn uniformly from the C observations before it (fewer near the episode start). Frames padded
after the episode end hold its last frame (the demonstration rests there); references padded before its start
hold nothing and are masked out of the loss.

Nothing here runs a network: the observations come back as frames, the model encodes them.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig


@dataclass
class TrainingSamples:
    """The B * R * K = N samples of a batch of B windows, one per (window, reference, draw).

    reference: {key: (B, R, K, ...)} the reference observations, per draw for the state (each draw gets its own state
        noise), {key: (B, R, 1, ...)} for images (one encoding shared by the draws).
    context: {key: (B, R, K, ...)} the context observation of each draw.
    gap: (N,) frames from the context to the reference observation, a multiple of `observation_stride`; 0 where the
        reference has no observation before it.
    target: (N, horizon, action_dim) the action chunk starting at the reference frame.
    mask: (N, horizon) the chunk steps that count in the loss.
    """

    reference: dict[str, Tensor]
    context: dict[str, Tensor]
    gap: Tensor
    target: Tensor
    mask: Tensor


def build_training_samples(
    batch: dict[str, Tensor],
    config: RFMPConfig,
    observation_keys: Sequence[str],
    generator: torch.Generator | None = None,
    encode_images: Callable[[str, Tensor], Tensor] | None = None,
) -> TrainingSamples:
    """The training samples of a batch of windows (shapes in `RFMPPolicy.forward`); draws the context gaps.

    observation_keys: the observation features to gather, as the model conditions on them.
    encode_images: when given, every image frame of the windows is encoded with it first (it takes the feature's
        key and its frames), and the samples hold image features instead of frames (cheaper when the samples use
        more frames than a window holds).
    """
    obs_pad = batch[f"{observation_keys[0]}_is_pad"]
    batch_size, num_refs, num_draws = obs_pad.shape[0], config.references_per_sample, config.samples_per_reference
    stride, num_context = config.observation_stride, config.context_window // config.observation_stride
    device = obs_pad.device

    frames = {}
    for key in observation_keys:
        frames[key], num_before_start = hold_after_episode_end(batch[key], obs_pad)
    actions, _ = hold_after_episode_end(batch[ACTION], batch[f"{ACTION}_is_pad"])

    # A reference needs a frame inside the episode or after its end.
    positions = num_context + torch.arange(num_refs, device=device)
    ref_valid = positions.unsqueeze(0) >= num_before_start  # (B, R)
    num_previous = (positions.unsqueeze(0) - num_before_start).clamp(min=0)  # (B, R)
    gap = sample_context_gap(num_previous.unsqueeze(-1).expand(-1, -1, num_draws), num_context, generator)

    if encode_images is not None:
        frames.update({key: encode_images(key, value) for key, value in frames.items() if key != OBS_STATE})
    batch_index = torch.arange(batch_size, device=device).view(-1, 1, 1)
    context = {key: value[batch_index, positions.view(1, -1, 1) - gap] for key, value in frames.items()}
    reference = {
        key: value[:, positions].unsqueeze(2).expand(-1, -1, num_draws, *value.shape[2:])
        if key == OBS_STATE
        else value[:, positions].unsqueeze(2)
        for key, value in frames.items()
    }

    target, mask = reference_chunks(actions, batch[f"{ACTION}_is_pad"], ref_valid, config)
    # Every draw of a reference trains on its chunk.
    target = target.unsqueeze(2).expand(-1, -1, num_draws, -1, -1).reshape(-1, *target.shape[2:])
    mask = mask.unsqueeze(2).expand(-1, -1, num_draws, -1).reshape(-1, config.horizon)
    return TrainingSamples(reference, context, stride * gap.reshape(-1), target, mask)


def reference_chunks(
    actions: Tensor, action_pad: Tensor, ref_valid: Tensor, config: RFMPConfig
) -> tuple[Tensor, Tensor]:
    """The chunk of each reference and its loss mask, (B, R, horizon, D) and (B, R, horizon).

    The chunk of reference j is actions[stride * j : stride * j + horizon] of the window (held past the episode end);
    without `hold_final_action` the steps padded after the end do not count.
    """
    horizon, stride = config.horizon, config.observation_stride
    chunks = actions.unfold(1, horizon, 1)[:, ::stride].transpose(-1, -2)
    mask = ref_valid.unsqueeze(-1).expand(-1, -1, horizon)
    if not config.hold_final_action:
        mask = mask & ~action_pad.unfold(1, horizon, 1)[:, ::stride]
    return chunks, mask


def hold_after_episode_end(values: Tensor, is_pad: Tensor) -> tuple[Tensor, Tensor]:
    """Replace the frames padded after the episode end by its last frame: the demonstration rests there.

    values: (B, L, ...) frames of a window, is_pad: (B, L). Returns the values and the number (B, 1) of frames
    padded before the episode start, which hold nothing.
    """
    positions = torch.arange(values.shape[1], device=values.device)
    inside = ~is_pad
    num_before_start = torch.where(inside, positions, values.shape[1]).amin(dim=1, keepdim=True)
    last_inside = torch.where(inside, positions, -1).amax(dim=1, keepdim=True).clamp(min=0)
    index = last_inside.view(-1, 1, *([1] * (values.ndim - 2))).expand(-1, 1, *values.shape[2:])
    after_end = (positions > last_inside).view(*is_pad.shape, *([1] * (values.ndim - 2)))
    return torch.where(after_end, values.gather(1, index), values), num_before_start


def sample_context_gap(
    num_previous: Tensor | int,
    context_window: int,
    generator: torch.Generator | None = None,
    size: tuple[int, ...] = (),
    device: torch.device | str | None = None,
) -> Tensor:
    """Gaps tau - c, uniform in {1, ..., min(context_window, num_previous)}; 0 where there is no previous frame.

    num_previous: integer tensor (...,) of the frames available before each reference frame, or one int shared by
        `size` reference frames on `device` (the sampler's case: a single draw, no tensor arithmetic).
    """
    if isinstance(num_previous, int):
        limit = min(num_previous, context_window)
        if limit == 0:
            return torch.zeros(size, dtype=torch.long, device=device)
        return torch.randint(1, limit + 1, size, generator=generator, device=device)
    limit = num_previous.clamp(max=context_window)
    u = torch.rand(limit.shape, device=limit.device, generator=generator)
    return torch.where(limit > 0, (u * limit).long().clamp(max=limit - 1) + 1, torch.zeros_like(limit)).long()
