"""Integrating a learned vector field from t = 0 (base sample) to t = 1 (data).

Fixed-step solvers on any manifold step with the exponential map: ``euler``, ``midpoint`` and ``rk4``, where the
velocities of the intermediate stages are brought back to the current point by geoopt's vector transport before
they are combined (on R^d this is the classical Runge-Kutta method). ``dopri5`` is the adaptive Dormand-Prince
solver of torchdyn, as in the RFMP paper, and only applies to Euclidean spaces.
"""

from collections.abc import Callable

import geoopt
import torch

FIXED_STEP_SOLVERS = ("euler", "midpoint", "rk4")
ODE_SOLVERS = (*FIXED_STEP_SOLVERS, "dopri5")

VectorField = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``v(t, x) -> dx/dt``, with ``t`` a 0-dim tensor and the result tangent at ``x``."""


def _fixed_step(manifold: geoopt.Manifold, field: VectorField, x: torch.Tensor, t: torch.Tensor, h: float, method: str):
    if method == "euler":
        return manifold.expmap(x, h * field(t, x))
    k1 = field(t, x)
    if method == "midpoint":
        x_mid = manifold.expmap(x, 0.5 * h * k1)
        k2 = manifold.transp(x_mid, x, field(t + 0.5 * h, x_mid))
        return manifold.expmap(x, h * k2)
    x2 = manifold.expmap(x, 0.5 * h * k1)
    k2 = manifold.transp(x2, x, field(t + 0.5 * h, x2))
    x3 = manifold.expmap(x, 0.5 * h * k2)
    k3 = manifold.transp(x3, x, field(t + 0.5 * h, x3))
    x4 = manifold.expmap(x, h * k3)
    k4 = manifold.transp(x4, x, field(t + h, x4))
    return manifold.expmap(x, h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))


def solve_flow(
    field: VectorField,
    x0: torch.Tensor,
    manifold: geoopt.Manifold,
    method: str = "euler",
    num_steps: int = 10,
    atol: float = 1e-4,
    rtol: float = 1e-4,
    return_trajectory: bool = False,
) -> torch.Tensor:
    """Integrate ``dx/dt = field(t, x)`` from ``x0`` at t = 0 to t = 1 and return x(1).

    Args:
        field: The vector field ``v(t, x)``.
        x0: Base samples, shape (..., D), on ``manifold``.
        manifold: The geoopt manifold the points live on.
        method: One of ``ODE_SOLVERS``.
        num_steps: Number of steps of a fixed-step solver (ignored by ``dopri5``).
        atol: Absolute tolerance of ``dopri5``.
        rtol: Relative tolerance of ``dopri5``.
        return_trajectory: Return the points at every step, (num_steps + 1, ..., D) from x0 to x(1), instead of
            x(1) alone (fixed-step solvers only).
    """
    if method == "dopri5":
        if not isinstance(manifold, geoopt.Euclidean):
            raise ValueError(
                "The 'dopri5' solver integrates in Euclidean space only; use one of "
                f"{FIXED_STEP_SOLVERS} on {manifold.name}."
            )
        from torchdyn.numerics import odeint

        t_span = torch.tensor([0.0, 1.0], device=x0.device, dtype=x0.dtype)
        if return_trajectory:
            raise ValueError("`return_trajectory` needs a fixed-step solver: the steps of 'dopri5' are adaptive.")
        _, trajectory = odeint(field, x0, t_span, solver="dopri5", atol=atol, rtol=rtol)
        return trajectory[-1]
    if method not in FIXED_STEP_SOLVERS:
        raise ValueError(f"Unknown ODE solver '{method}'. Expected one of {ODE_SOLVERS}.")
    if num_steps < 1:
        raise ValueError(f"A fixed-step solver needs at least one step. Got num_steps={num_steps}.")
    h = 1.0 / num_steps
    trajectory = [x0]
    for k in range(num_steps):
        t = torch.tensor(k * h, device=x0.device, dtype=x0.dtype)
        trajectory.append(_fixed_step(manifold, field, trajectory[-1], t, h, method))
    return torch.stack(trajectory) if return_trajectory else trajectory[-1]
