"""Seeded outputs of the policy on R^2, S^2 and the pose (losses, gradients, chunks, processor outputs), computed
through LeRobot's registry only, so that the same function measures any layout of the package.

`python tests/helpers/reference_outputs.py OUT.pt [BEFORE.pt]` saves them (and lists the tensors that are not
bit-identical to BEFORE's); `python tests/helpers/reference_outputs.py --digest OUT.json` writes the digest that
`tests/policy/test_reference_outputs.py` compares to tolerance on any CPU.
"""

import json
import sys

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

import lerobot_rfmp  # noqa: F401  (registers the policy type)
from lerobot_rfmp import RFMPConfig

MANIFOLDS = {"euclidean": 2, "sphere": 3, "euclidean:3,sphere:4,euclidean:1": 8}
SPHERE_SLICES = {"sphere": [slice(0, 3)], "euclidean:3,sphere:4,euclidean:1": [slice(3, 7)]}


def _points(manifold: str, *shape: int, generator: torch.Generator) -> torch.Tensor:
    # Frames near one point per row: consecutive unit quaternions then stay in one hemisphere.
    centre = torch.randn(*shape[:1], *[1] * (len(shape) - 1), MANIFOLDS[manifold], generator=generator)
    x = (0.5 * centre + 0.1 * torch.randn(*shape, MANIFOLDS[manifold], generator=generator)).clamp(-1, 1)
    for factor in SPHERE_SLICES.get(manifold, []):
        x[..., factor] = torch.nn.functional.normalize(x[..., factor], dim=-1)
    return x


def _stats(dim: int) -> dict[str, dict[str, torch.Tensor]]:
    ones = torch.ones(dim)
    return {
        key: {"min": -ones, "max": ones, "mean": 0 * ones, "std": ones, "q01": -ones, "q99": ones}
        for key in ("observation.state", "action")
    }


def reference_outputs() -> dict[str, torch.Tensor]:
    """Every tensor a behaviour-preserving change must leave equal, keyed by manifold and what it is."""
    outputs: dict[str, torch.Tensor] = {}
    for manifold, dim in MANIFOLDS.items():
        torch.manual_seed(0)
        config = RFMPConfig(
            manifold=manifold,
            device="cpu",
            references_per_sample=8,
            input_features={"observation.state": PolicyFeature(FeatureType.STATE, (dim,))},
            output_features={"action": PolicyFeature(FeatureType.ACTION, (dim,))},
        )
        policy = get_policy_class("rfmp")(config)
        generator = torch.Generator().manual_seed(1)
        num_obs, num_actions = len(config.observation_delta_indices), len(config.action_delta_indices)
        batch = {
            "observation.state": _points(manifold, 3, num_obs, generator=generator),
            "observation.state_is_pad": torch.zeros(3, num_obs, dtype=torch.bool),
            "action": _points(manifold, 3, num_actions, generator=generator),
            "action_is_pad": torch.zeros(3, num_actions, dtype=torch.bool),
        }
        batch["observation.state_is_pad"][0, :30] = True
        batch["action_is_pad"][1, -5:] = True
        policy.train()
        loss, _ = policy.forward(batch)
        loss.backward()
        outputs[f"{manifold}/loss"] = loss.detach()
        for name, parameter in policy.named_parameters():
            if parameter.grad is None:  # a part the state-only policy never uses
                continue
            outputs[f"{manifold}/grad/{name}"] = parameter.grad.clone()
        policy.eval()
        policy.reset()
        torch.manual_seed(2)
        states = _points(manifold, 12, 1, generator=generator)
        for step in range(12):
            action = policy.select_action({"observation.state": states[step]})
            outputs[f"{manifold}/select_action/{step}"] = action
        policy.reset()
        chunk = policy.predict_action_chunk(
            {"observation.state": states[0]}, noise=_points(manifold, 1, generator=generator)
        )
        outputs[f"{manifold}/chunk"] = chunk
        left_over = chunk[0, 3:9].clone()
        outputs[f"{manifold}/rtc_chunk"] = policy.predict_action_chunk(
            {"observation.state": states[1]}, inference_delay=2, prev_chunk_left_over=left_over
        )
        preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=_stats(dim))
        processed = preprocessor({"observation.state": states[2, 0] * 0.5, "action": states[3, 0] * 0.5})
        outputs[f"{manifold}/preprocessed/state"] = processed["observation.state"]
        outputs[f"{manifold}/postprocessed/action"] = postprocessor(chunk[:, 0])
    return outputs


def compare(expected: dict[str, torch.Tensor], actual: dict[str, torch.Tensor]) -> list[str]:
    """The keys whose tensors are not bit-identical (or missing on one side)."""
    keys = sorted(set(expected) | set(actual))
    return [k for k in keys if k not in expected or k not in actual or not torch.equal(expected[k], actual[k])]


def digest(outputs: dict[str, torch.Tensor], values: int = 6) -> dict[str, dict]:
    """A small summary of each tensor (shape, sum, sum of absolute values, its first values), for a comparison to
    tolerance: the bits of a float32 reduction depend on the CPU's kernels."""
    summary = {}
    for key, tensor in sorted(outputs.items()):
        flat = tensor.detach().double().flatten()
        summary[key] = {
            "shape": list(tensor.shape),
            "sum": flat.sum().item(),
            "abs_sum": flat.abs().sum().item(),
            "first": flat[:values].tolist(),
        }
    return summary


if __name__ == "__main__":
    if sys.argv[1] == "--digest":
        with open(sys.argv[2], "w") as file:
            json.dump(digest(reference_outputs()), file, indent=1)
        sys.exit()
    outputs = reference_outputs()
    if len(sys.argv) > 2:
        different = compare(torch.load(sys.argv[2]), outputs)
        print(f"{len(outputs)} tensors, {len(different)} differ: {different[:10]}")
    torch.save(outputs, sys.argv[1])
