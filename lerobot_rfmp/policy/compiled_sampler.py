"""The sampler's fixed-step solve and the chunk continuation, each as one compiled function on the CPU
(`compiled_sampler`, the `compiled` extra).

At small batch sizes a solve of the field is about a hundred tensor operations of a few microseconds of dispatch
each, whatever their size: compiled into one function (`compiled_kernels`, numba), the same steps cost about their
arithmetic. It computes what the tensor path computes (Euler, midpoint and RK4 on R^n, spheres and products, with
SRFMP's clock) in float64 from the same folded weights, and the continuation from the same plan
(`chunk_continuation.ChunkContinuation`), and returns float32, so the two agree to float32 rounding.
The first solve in a process imports numba and loads the functions from numba's on-disk cache (compiles them on a
machine's first use): seconds, once.
"""

import functools
import importlib.util
import weakref

import numpy as np
import torch

from lerobot_rfmp.geometry.action_space import ChunkGeometry
from lerobot_rfmp.geometry.base_distributions import ManifoldBaseDistribution
from lerobot_rfmp.policy.vector_field import ConditionedVectorField, FoldedWeights

COMPILED_METHODS = {"euler": 0, "midpoint": 1, "rk4": 2}  # `compiled_kernels.EULER`, `MIDPOINT`, `RK4`
# The most chunks a compiled solve takes: it integrates one row after another, and beyond a few rows the tensor
# path's batched matrix products cost less (docs/benchmark.md, "Batch size").
COMPILED_MAX_BATCH = 8

# The folded weights as the compiled function reads them, kept as long as the folded weights they came from
# (`MLPVectorField` folds again when a parameter changes).
_kernel_weights: "weakref.WeakKeyDictionary[FoldedWeights, tuple]" = weakref.WeakKeyDictionary()


def check_compiled_sampler_available() -> None:
    """Raise ImportError naming the extra unless numba is installed."""
    if importlib.util.find_spec("numba") is None:
        raise ImportError(
            "`compiled_sampler=true` needs numba, this package's `compiled` extra: pip install "
            "'lerobot_policy_rfmp[compiled]' (or `uv sync --extra compiled`), or set compiled_sampler=false."
        )


def runs_compiled(chunks: torch.Tensor) -> bool:
    """Whether compiled code takes chunks (N, horizon, dim): on the CPU, at most `COMPILED_MAX_BATCH` of them, in
    float32, without gradients (the compiled functions have none)."""
    return (
        chunks.device.type == "cpu"
        and chunks.shape[0] <= COMPILED_MAX_BATCH
        and chunks.dtype == torch.float32
        and not torch.is_grad_enabled()
    )


def compiled_solve_applies(x0: torch.Tensor, method: str) -> bool:
    """Whether the compiled solve replaces the tensor path for base chunks x0: `runs_compiled` and a fixed-step
    method."""
    return method in COMPILED_METHODS and runs_compiled(x0)


def warm_up_compiled_sampler() -> None:
    """Import numba and load (or, on a machine's first use, compile) the compiled solve and continuation now, so
    that the first chunk of a real-time loop does not wait for them."""
    compiled_kernels = _kernels()

    empty = np.zeros((0, 1), dtype=np.float32)
    vector, matrix = np.zeros(1, dtype=np.float32), np.zeros((1, 1), dtype=np.float32)
    compiled_kernels.solve_fixed_step(
        empty,
        empty,
        matrix,
        vector,
        vector,
        matrix,
        matrix,
        np.zeros((0, 1, 1), dtype=np.float32),
        np.zeros((1, 0, 1), dtype=np.float32),
        matrix,
        vector,
        np.zeros(1, dtype=np.float64),
        0,
        np.zeros(0, dtype=np.int64),
        np.zeros(1, dtype=np.int64),
    )
    chunks = np.zeros((0, 1, 1), dtype=np.float32)
    no_blocks = (np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64))
    compiled_kernels.continue_chunk(
        chunks, chunks, np.zeros(0), chunks, 0, np.zeros((1, 0), dtype=np.float32), False, 0, *no_blocks
    )
    compiled_kernels.point_error(empty, *no_blocks)
    compiled_kernels.base_sample(empty, np.zeros(1), False, 1.0, *no_blocks)
    compiled_kernels.largest_difference(chunks, chunks)
    compiled_kernels.rows_up_to_last_nonzero(chunks)


def solve_compiled(
    field: ConditionedVectorField,
    x0: torch.Tensor,
    geometry: ChunkGeometry,
    method: str,
    step_sizes: tuple[float, ...],
) -> torch.Tensor:
    """The fixed-step solve of `field` (prepared for the solver's grid) from base chunks x0 (N, horizon, dim) on
    `geometry`, as `ode_solvers.sample_flow` computes it: the chunks (N, horizon, dim), float32, on the manifold.

    Args:
        field: The sampler's field for one observation vector, prepared for the solve's time grid
            (`MLPVectorField.condition_on`): the compiled function computes the vector's response itself.
        x0: The base chunks, on the CPU, float32.
        geometry: The action space's chunk geometry (its sphere factors).
        method: "euler", "midpoint" or "rk4".
        step_sizes: The solve's step sizes (`ode_solvers.fixed_step_schedule`).
    """
    compiled_kernels = _kernels()

    columns, starts = _sphere_blocks(geometry, tuple(x0.shape[1:]))
    chunk = compiled_kernels.solve_fixed_step(
        _array(x0.reshape(x0.shape[0], -1)),
        _array(field.observation),
        *_weights_for_kernel(field.folded),
        _float64_array(step_sizes),
        COMPILED_METHODS[method],
        columns,
        starts,
    )
    return torch.from_numpy(chunk).view_as(x0)


def continue_compiled(
    chunk: torch.Tensor,
    left_over: torch.Tensor | None,
    blend_weights: np.ndarray | None,
    fit: np.ndarray | None,
    executed: torch.Tensor,
    num_known: int,
    pinned: int,
    geometry: ChunkGeometry,
) -> torch.Tensor:
    """`ChunkContinuation`'s continuation of a chunk (B, horizon, D) as one compiled function
    (`compiled_kernels.continue_chunk`): the same chunk as the tensor path to float32 rounding.

    Args:
        chunk: The sampled chunk, on the CPU, float32.
        left_over: The previous plan's rows (B, L, D) to blend toward, or None.
        blend_weights: The previous plan's weight per left-over row (L,) (`prefix_weights`), or None.
        fit: The refit's linear map (horizon, num_known + horizon) (`refit_operator`), or None for no refit.
        executed: The actions executed before the left-over (B, n, D), oldest first.
        num_known: The points the refit continues: the last of the executed actions followed by the left-over's
            first `pinned` rows.
        pinned: The first rows that become the left-over's.
        geometry: The action space's chunk geometry (its sphere factors).
    """
    batch, horizon, dim = chunk.shape
    columns, starts = _sphere_blocks(geometry, (1, dim))
    continued = _kernels().continue_chunk(
        _array(chunk),
        np.zeros((batch, 0, dim), dtype=np.float32) if left_over is None else _array(left_over),
        np.zeros(0) if blend_weights is None else blend_weights,
        _array(executed),
        num_known,
        np.zeros((horizon, 0), dtype=np.float32) if fit is None else fit,
        fit is not None,
        pinned,
        columns,
        starts,
    )
    return torch.from_numpy(continued)


def base_points_compiled(distribution: ManifoldBaseDistribution, eps: torch.Tensor, temperature: float) -> torch.Tensor:
    """`ManifoldBaseDistribution.points` of draws eps (N, D) (on the CPU, float32) as one compiled function
    (`compiled_kernels.base_sample`)."""
    scales, columns, starts, uniform = _base_distribution_arrays(distribution, temperature)
    return torch.from_numpy(_kernels().base_sample(_array(eps), scales, uniform, temperature, columns, starts))


@functools.cache  # one per base distribution and temperature
def _base_distribution_arrays(distribution: ManifoldBaseDistribution, temperature: float) -> tuple:
    """The scale of every column, the sphere blocks of one point and whether they are uniform, for the kernel."""
    scales = np.empty(distribution.dim)
    for factor in distribution.factors:
        scales[factor.part] = temperature * (
            distribution.sphere_sigma if factor.is_sphere else distribution.euclidean_sigma
        )
    spheres = tuple(factor.part for factor in distribution.factors if factor.is_sphere)
    columns, starts = _blocks(spheres, 1, distribution.dim)
    return scales, columns, starts, distribution.sphere_distribution == "uniform"


def manifold_error(points: torch.Tensor, geometry: ChunkGeometry) -> float:
    """How far points (..., D) (on the CPU, float32) are from the manifold, as one compiled function
    (`compiled_kernels.point_error`): infinite where an entry is not finite, else the largest distance of a sphere
    factor's norm from 1."""
    dim = points.shape[-1]
    return _kernels().point_error(_array(points.reshape(-1, dim)), *_sphere_blocks(geometry, (1, dim)))


def largest_difference(a: torch.Tensor, b: torch.Tensor) -> float:
    """max |a - b| of two CPU float32 tensors (B, L, D) of one shape, NaN where either holds NaN."""
    return _kernels().largest_difference(_array(a), _array(b))


def rows_up_to_last_nonzero(x: torch.Tensor) -> int:
    """The rows of x (B, L, D) (on the CPU, float32) up to the last one with a nonzero entry in some batch row."""
    return _kernels().rows_up_to_last_nonzero(_array(x))


def _array(tensor: torch.Tensor) -> np.ndarray:
    """A CPU tensor as a C-contiguous NumPy array (a view where it is contiguous already): the compiled functions
    are compiled for that layout once."""
    return tensor.contiguous().numpy()


def _weights_for_kernel(folded: FoldedWeights) -> tuple:
    """(condition weight (C, H), condition bias (H,), first slope (H,), first biases at the grid (G, H), input
    weight (S, H), hidden weights (L, H, H), hidden biases at the grid (G, L, H), output weight (H, S), output bias
    (S,)) as contiguous float32 arrays."""
    if folded not in _kernel_weights:
        hidden_dim = folded.first_beta.shape[0]
        hidden = [weight for weight, _, _ in folded.layers[1:]]
        hidden_biases = [
            torch.stack(biases) if biases else torch.zeros(0, hidden_dim) for biases in folded.hidden_biases_at_times
        ]
        arrays = (
            folded.condition_weight.T,
            folded.condition_bias,
            folded.first_beta,
            folded.first_biases_at_times[:, 0],
            folded.layers[0][0],
            torch.stack(hidden) if hidden else torch.zeros(0, hidden_dim, hidden_dim),
            torch.stack(hidden_biases),
            folded.output[0],
            folded.output[1],
        )
        _kernel_weights[folded] = tuple(np.ascontiguousarray(array.detach().float().numpy()) for array in arrays)
    return _kernel_weights[folded]


@functools.cache  # a handful of solver settings
def _float64_array(values: tuple[float, ...]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


@functools.cache
def _kernels():
    """The compiled functions' module: numba is imported on first use only, and a cached lookup costs less than an
    import statement at every call."""
    from lerobot_rfmp.policy import compiled_kernels

    return compiled_kernels


def _sphere_blocks(geometry: ChunkGeometry, chunk_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The flattened columns of every sphere block (one sphere factor of one chunk row) and where each starts."""
    return _blocks(geometry.sphere_parts, *chunk_shape)


@functools.cache  # one per action space and chunk shape
def _blocks(parts: tuple[slice, ...], horizon: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The flattened columns of the blocks `parts` of every row of a (horizon, dim) chunk and where each starts."""
    blocks = [np.arange(dim)[part] + row * dim for row in range(horizon) for part in parts]
    starts = np.cumsum([0, *(len(block) for block in blocks)])
    columns = np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.int64)
    return columns.astype(np.int64), starts.astype(np.int64)
