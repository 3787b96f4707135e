"""Base distributions p0 of the flow: N(0, sigma^2 I) on Euclidean factors; on sphere factors a wrapped Gaussian
(RFMP) or the uniform distribution (which SRFMP's authors found better on the sphere, arXiv 2412.10855, Table VI).

The wrapped Gaussian is centred at the pole e = (0, ..., 0, 1): Exp_e(v) with v = (sigma * eps, 0), eps ~ N(0, I).
The uniform distribution is eps / |eps| for eps ~ N(0, I) of the factor's ambient size. A product manifold draws
each factor independently.
"""

from collections.abc import Callable

import torch

from lerobot_rfmp.geometry.manifolds import Sphere, factor_slices

SPHERE_BASE_DISTRIBUTIONS = ("wrapped_gaussian", "uniform")


class ManifoldBaseDistribution:
    """Samples base points on a (product) manifold given by its spec, one sigma per factor type.

    Args:
        spec: The manifold spec (`manifolds.parse_manifold_spec`).
        dim: The ambient dimension of a point.
        euclidean_sigma: The standard deviation on Euclidean factors.
        sphere_sigma: The standard deviation of the wrapped Gaussian on sphere factors.
        sphere_distribution: One of `SPHERE_BASE_DISTRIBUTIONS`: the distribution on sphere factors.
    """

    def __init__(
        self,
        spec: str,
        dim: int,
        euclidean_sigma: float = 1.0,
        sphere_sigma: float = 0.5,
        sphere_distribution: str = "wrapped_gaussian",
    ):
        if sphere_distribution not in SPHERE_BASE_DISTRIBUTIONS:
            raise ValueError(
                f"`sphere_base_distribution` must be one of {SPHERE_BASE_DISTRIBUTIONS}. Got '{sphere_distribution}'."
            )
        self.factors = factor_slices(spec, dim)
        self.dim = dim
        self.euclidean_sigma = euclidean_sigma
        self.sphere_sigma = sphere_sigma
        self.sphere_distribution = sphere_distribution
        self._sphere = Sphere()

    def sample(
        self,
        shape: tuple[int, ...],
        *,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        device=None,
        dtype=None,
        compiled_points: Callable | None = None,
    ):
        """Base points of shape (*shape, dim).

        Args:
            shape: The leading dimensions of the sample.
            temperature: Scales every sigma (0 gives the mean: 0 or the pole). A uniform sphere factor has no sigma:
                below temperature 1 its points are moved toward the pole along their geodesics to the fraction
                `temperature` of the way, so that 0 gives the pole there too.
            generator: The generator of the draw; None: the global RNG.
            device: The device of the sample.
            dtype: The dtype of the sample.
            compiled_points: A compiled replacement of `points`, called as ``compiled_points(self, eps,
                temperature)`` (`policy.compiled_sampler`).
        """
        eps = torch.randn((*shape, self.dim), generator=generator, device=device, dtype=dtype)
        return (compiled_points or type(self).points)(self, eps, temperature)

    def points(self, eps: torch.Tensor, temperature: float) -> torch.Tensor:
        """The base points (..., dim) of standard normal draws `eps` (..., dim) at `temperature` (`sample`)."""
        parts = []
        for name, part in self.factors:
            if name == "euclidean":
                parts.append(temperature * self.euclidean_sigma * eps[..., part])
                continue
            pole = torch.zeros_like(eps[..., part])
            pole[..., -1] = 1
            if self.sphere_distribution == "uniform":
                uniform = self._sphere.projx(eps[..., part])
                if temperature != 1:
                    uniform = self._sphere.expmap(pole, temperature * self._sphere.logmap(pole, uniform))
                parts.append(uniform)
            else:
                tangent = temperature * self.sphere_sigma * eps[..., part]
                tangent[..., -1] = 0  # tangent space at the pole e
                parts.append(self._sphere.expmap(pole, tangent))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)
