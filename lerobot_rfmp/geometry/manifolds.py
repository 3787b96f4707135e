"""Manifolds of state and action features, built on geoopt.

A manifold is named by a spec string: ``"euclidean"`` (R^D), ``"sphere"`` (S^{D-1} embedded in R^D), or a product
such as ``"euclidean:3,sphere:4,euclidean:1"`` (an end-effector position, a unit quaternion and a gripper), whose
factor sizes must add up to the feature dimension. Points are ambient vectors in the last dimension; every
operation broadcasts over the leading dimensions, so an action chunk (..., T_a, D) lives on M^{T_a} for free.
"""

import functools
import itertools
import math

import geoopt
import torch

MANIFOLD_NAMES = ("euclidean", "sphere")


class Sphere(geoopt.Sphere):
    """The unit sphere with distances accurate at small angles, exact parallel transport, and a cheaper
    exponential map.

    geoopt computes the distance as a clamped ``acos``, which in float32 floors every distance at about 0.014 rad,
    more than a LASA step on S^2. ``atan2`` of the sine and cosine parts is accurate at every angle.
    """

    def proju(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """u - <x, u> x (geoopt's formula in one operation less, without its subspace hook, unused here)."""
        return torch.addcmul(u, (x * u).sum(dim=-1, keepdim=True), x, value=-1)

    def expmap(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """cos(|u|) x + sin(|u|) / |u| u, with sin(|u|) / |u| as ``sinc``, which is exact at |u| = 0: 6 operations
        where geoopt computes a retraction beside it for short steps and picks one of the two (12 operations)."""
        norm = u.norm(dim=-1, keepdim=True)
        return torch.addcmul(x * torch.cos(norm), u, torch.sinc(norm / math.pi))

    @staticmethod
    def _tangent_part_and_angle(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The tangent part of y at x, its norm (the sine of the angle) and the angle, all (..., 1) but the first."""
        cos = (x * y).sum(dim=-1, keepdim=True)
        tangent = torch.addcmul(y, cos, x, value=-1)
        sin = tangent.norm(dim=-1, keepdim=True)
        return tangent, sin, torch.atan2(sin, cos)

    def dist(self, x: torch.Tensor, y: torch.Tensor, *, keepdim: bool = False) -> torch.Tensor:
        angle = self._tangent_part_and_angle(x, y)[2]
        return angle if keepdim else angle.squeeze(-1)

    def logmap(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        tangent, sin, angle = self._tangent_part_and_angle(x, y)
        return tangent * (angle / sin.clamp_min(torch.finfo(x.dtype).tiny))

    def transp(self, x: torch.Tensor, y: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """Parallel transport of ``v`` from ``x`` to ``y`` along the geodesic.

        geoopt projects onto the tangent space at ``y`` instead, which shortens vectors and costs the midpoint and
        Runge-Kutta solvers their order.
        """
        u = self.logmap(x, y)
        angle = u.norm(dim=-1, keepdim=True)
        unit = u / angle.clamp_min(torch.finfo(x.dtype).tiny)
        along = (unit * v).sum(dim=-1, keepdim=True)
        return v + along * ((torch.cos(angle) - 1) * unit - torch.sin(angle) * x)


def _factor(name: str) -> geoopt.Manifold:
    if name == "euclidean":
        return geoopt.Euclidean(ndim=1)
    if name == "sphere":
        return Sphere()
    raise ValueError(f"Unknown manifold '{name}'. Expected one of {MANIFOLD_NAMES}.")


def parse_manifold_spec(spec: str, dim: int | None = None) -> list[tuple[str, int | None]]:
    """Split a spec into ``(factor name, factor size)`` pairs; a single factor takes the whole ``dim``.

    Raises ValueError for an unknown factor, a malformed size, or sizes that do not add up to ``dim``.
    """
    parts = [part.strip() for part in spec.split(",") if part.strip()]
    if not parts:
        raise ValueError(
            f"Empty manifold spec. Expected one of {MANIFOLD_NAMES} or a product like 'euclidean:3,sphere:4'."
        )
    factors = []
    for part in parts:
        name, _, size = part.partition(":")
        _factor(name)  # validates the name
        if size and (not size.isdigit() or int(size) == 0):
            raise ValueError(f"Malformed manifold factor '{part}' in '{spec}': the size must be a positive integer.")
        factors.append((name, int(size) if size else None))
    if len(factors) == 1:
        name, size = factors[0]
        if size is not None and dim is not None and size != dim:
            raise ValueError(f"Manifold '{spec}' has size {size} but the feature has dimension {dim}.")
        factors = [(name, size if size is not None else dim)]
    elif any(size is None for _, size in factors):
        raise ValueError(f"Every factor of the product manifold '{spec}' needs a size, as in 'euclidean:3,sphere:4'.")
    if dim is not None and sum(size for _, size in factors) != dim:
        raise ValueError(f"Manifold '{spec}' has total size {sum(s for _, s in factors)}, the feature has {dim}.")
    for name, size in factors:
        if name == "sphere" and size is not None and size < 2:
            raise ValueError(f"A sphere factor needs at least 2 ambient dimensions. Got {size} in '{spec}'.")
    return factors


def make_manifold(spec: str, dim: int) -> geoopt.Manifold:
    """The geoopt manifold of a spec on features of dimension ``dim``: a single factor or a ProductManifold."""
    factors = parse_manifold_spec(spec, dim)
    if len(factors) == 1:
        return _factor(factors[0][0])
    return geoopt.ProductManifold(*[(_factor(name), size) for name, size in factors])


@functools.cache  # asked for by the settings check of every prediction, always with the same spec
def is_euclidean(spec: str) -> bool:
    """Whether the spec names R^D: what `make_manifold` builds as a `geoopt.Euclidean` (a product is not one)."""
    factors = parse_manifold_spec(spec)
    return len(factors) == 1 and factors[0][0] == "euclidean"


@functools.cache  # asked for by the input checks of every prediction, always with the same spec
def factor_slices(spec: str, dim: int) -> tuple[tuple[str, slice], ...]:
    """The ``(factor name, slice of the last dimension)`` of each factor: used by per-factor code."""
    slices, start = [], 0
    for name, size in parse_manifold_spec(spec, dim):
        slices.append((name, slice(start, start + size)))
        start += size
    return tuple(slices)


def factor_codes(spec: str, dim: int) -> torch.Tensor:
    """The manifold per dimension as integers (dim,): 2 x the factor's index, plus 1 on a sphere factor. A policy
    keeps them with its weights, so that a checkpoint shows the manifold it was trained on (`spec_of_codes`)."""
    codes = [
        2 * index + (name == "sphere")
        for index, (name, size) in enumerate(parse_manifold_spec(spec, dim))
        for _ in range(size)
    ]
    return torch.tensor(codes, dtype=torch.long)


def spec_of_codes(codes: torch.Tensor) -> str:
    """The manifold spec of `factor_codes`: "euclidean:2" or "sphere:3" for one factor, a product otherwise."""
    factors = [(code, len(list(group))) for code, group in itertools.groupby(codes.tolist())]
    return ",".join(f"{'sphere' if code % 2 else 'euclidean'}:{size}" for code, size in factors)


def check_point_on_manifold(x: torch.Tensor, spec: str, atol: float) -> tuple[bool, str | None]:
    """``(ok, reason)``: every sphere factor of ``x`` has unit norm within ``atol`` and every entry is finite."""
    if not torch.isfinite(x).all():
        return False, "it contains NaN or infinite values"
    for name, part in factor_slices(spec, x.shape[-1]):
        if name == "sphere":
            error = (x[..., part].norm(dim=-1) - 1).abs().max().item()
            if error > atol:
                return False, f"its sphere part (dimensions {part.start}-{part.stop - 1}) is {error:.2e} off unit norm"
    return True, None
