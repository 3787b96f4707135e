"""Integrating a learned vector field from t = 0 (base sample) to t = 1 (data).

Fixed-step solvers on any manifold step with the exponential map: ``euler``, ``midpoint`` and ``rk4``, where the
velocities of the intermediate stages are brought back to the current point by geoopt's vector transport before
they are combined (on R^d this is the classical Runge-Kutta method). ``dopri5`` is the adaptive Dormand-Prince
solver of torchdyn, as in the RFMP paper, and only applies to Euclidean spaces.
"""

import functools
from collections.abc import Callable

import geoopt
import torch

FIXED_STEP_SOLVERS = ("euler", "midpoint", "rk4")
ODE_SOLVERS = (*FIXED_STEP_SOLVERS, "dopri5")

VectorField = Callable[[float | torch.Tensor, torch.Tensor], torch.Tensor]
"""``v(t, x) -> dx/dt``, tangent at ``x``; ``t`` is a float for the fixed-step solvers, a 0-dim tensor for dopri5."""

# The fraction of the step h at which each stage of a fixed-step method evaluates the field.
_STAGE_FRACTIONS = {"euler": (0.0,), "midpoint": (0.0, 0.5), "rk4": (0.0, 0.5, 0.5, 1.0)}


def _stage_times(method: str, t: float, h: float) -> list[float]:
    return [t + fraction * h for fraction in _STAGE_FRACTIONS[method]]


@functools.cache  # asked for once per action chunk, always with the config's solver
def fixed_step_times(method: str, num_steps: int) -> tuple[float, ...]:
    """Every time at which `solve_flow` evaluates the field with a fixed-step method, exactly as it passes them, so
    that a field can prepare its time-dependent terms for all of them at once."""
    h = 1.0 / num_steps
    return tuple(sorted({time for k in range(num_steps) for time in _stage_times(method, k * h, h)}))


def _fixed_step(manifold: geoopt.Manifold, field: VectorField, x: torch.Tensor, t: float, h: float, method: str):
    times = _stage_times(method, t, h)
    if method == "euler":
        return manifold.expmap(x, h * field(times[0], x))
    k1 = field(times[0], x)
    if method == "midpoint":
        x_mid = manifold.expmap(x, 0.5 * h * k1)
        k2 = manifold.transp(x_mid, x, field(times[1], x_mid))
        return manifold.expmap(x, h * k2)
    x2 = manifold.expmap(x, 0.5 * h * k1)
    k2 = manifold.transp(x2, x, field(times[1], x2))
    x3 = manifold.expmap(x, 0.5 * h * k2)
    k3 = manifold.transp(x3, x, field(times[2], x3))
    x4 = manifold.expmap(x, h * k3)
    k4 = manifold.transp(x4, x, field(times[3], x4))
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
        trajectory.append(_fixed_step(manifold, field, trajectory[-1], k * h, h, method))
    return torch.stack(trajectory) if return_trajectory else trajectory[-1]
