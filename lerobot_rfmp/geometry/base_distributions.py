"""Base distributions p0 of the flow: N(0, sigma^2 I) on Euclidean factors, a wrapped Gaussian on sphere factors.

The wrapped Gaussian is centred at the pole e = (0, ..., 0, 1): Exp_e(v) with v = (sigma * eps, 0), eps ~ N(0, I).
A product manifold draws each factor independently.
"""

import torch

from lerobot_rfmp.geometry.manifolds import Sphere, factor_slices


class ManifoldBaseDistribution:
    """Samples base points on a (product) manifold given by its spec, one sigma per factor type."""

    def __init__(self, spec: str, dim: int, euclidean_sigma: float = 1.0, sphere_sigma: float = 0.5):
        self.factors = factor_slices(spec, dim)
        self.dim = dim
        self.euclidean_sigma = euclidean_sigma
        self.sphere_sigma = sphere_sigma
        self._sphere = Sphere()

    def sample(
        self,
        shape: tuple[int, ...],
        *,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        device=None,
        dtype=None,
    ):
        """Base points of shape (*shape, dim); `temperature` scales every sigma (0 gives the mean: 0 or the pole)."""
        eps = torch.randn((*shape, self.dim), generator=generator, device=device, dtype=dtype)
        parts = []
        for name, part in self.factors:
            if name == "euclidean":
                parts.append(temperature * self.euclidean_sigma * eps[..., part])
            else:
                tangent = temperature * self.sphere_sigma * eps[..., part]
                tangent[..., -1] = 0  # tangent space at the pole e
                pole = torch.zeros_like(tangent)
                pole[..., -1] = 1
                parts.append(self._sphere.expmap(pole, tangent))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)
