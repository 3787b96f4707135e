"""The compiled sampler's numba functions (the `compiled` extra; imported by `compiled_sampler` on first use).

They compute, row by row and in float64, what the sampler's tensor path computes at one stage after another
(`ode_solvers.sample_flow` on `action_space.ChunkGeometry` with `vector_field.ConditionedVectorField`): the folded
field (one affine map and a SiLU per layer, then the output layer), projected onto the tangent space of every
sphere block, and the fixed-step methods with the sphere's exponential map and parallel transport
(`manifolds.Sphere`). A sphere block is one sphere factor of one chunk row: the flattened columns
``sphere_columns[sphere_starts[b] : sphere_starts[b + 1]]``.
"""

import math

import numba
import numpy as np

EULER, MIDPOINT, RK4 = 0, 1, 2
_TINY = np.finfo(np.float32).tiny  # the tensor path's clamp of a norm before it divides by it (float32)


@numba.njit(cache=True, nogil=True)
def _affine(bias, inputs, weight):
    """bias + inputs @ weight in float64: bias (O,), inputs (I,), weight (I, O)."""
    out = bias.astype(np.float64)
    for i in range(inputs.shape[0]):
        value = inputs[i]
        for j in range(out.shape[0]):
            out[j] += value * weight[i, j]
    return out


@numba.njit(cache=True, nogil=True)
def _silu(a):
    """a * sigmoid(a), in place (elementwise array expressions allocate an array per operation)."""
    for i in range(a.shape[0]):
        a[i] = a[i] / (1.0 + math.exp(-a[i]))
    return a


@numba.njit(cache=True, nogil=True)
def _field(x, first_bias, hidden_biases, weights, columns, starts):
    """The folded field at x (S,), given its first layer's bias (H,) (the condition and the time in it) and the
    biases of the later layers (L, H); `weights`: (input (S, H), hidden (L, H, H), output (H, S), output bias (S,))."""
    input_weight, hidden_weights, output_weight, output_bias = weights
    hidden = _silu(_affine(first_bias, x, input_weight))
    for layer in range(hidden_weights.shape[0]):
        hidden = _silu(_affine(hidden_biases[layer], hidden, hidden_weights[layer]))
    return _proju(x, _affine(output_bias, hidden, output_weight), columns, starts)


@numba.njit(cache=True, nogil=True)
def _proju(x, u, columns, starts):
    """u projected onto the tangent space at x: u itself on the Euclidean columns, u - <x, u> x on each sphere block."""
    for block in range(starts.shape[0] - 1):
        inner = 0.0
        for c in columns[starts[block] : starts[block + 1]]:
            inner += x[c] * u[c]
        for c in columns[starts[block] : starts[block + 1]]:
            u[c] -= inner * x[c]
    return u


@numba.njit(cache=True, nogil=True)
def _projx(x, columns, starts):
    """x projected onto the manifold: each sphere block scaled to unit norm."""
    for block in range(starts.shape[0] - 1):
        norm = 0.0
        for c in columns[starts[block] : starts[block + 1]]:
            norm += x[c] ** 2
        norm = math.sqrt(norm)
        for c in columns[starts[block] : starts[block + 1]]:
            x[c] /= norm
    return x


@numba.njit(cache=True, nogil=True)
def _expmap(x, u, columns, starts):
    """exp_x(u): x + u on the Euclidean columns, cos(|u|) x + sin(|u|) / |u| u on each sphere block."""
    moved = x + u
    for block in range(starts.shape[0] - 1):
        norm = 0.0
        for c in columns[starts[block] : starts[block + 1]]:
            norm += u[c] ** 2
        norm = math.sqrt(norm)
        sinc = 1.0 if norm == 0.0 else math.sin(norm) / norm
        for c in columns[starts[block] : starts[block + 1]]:
            moved[c] = math.cos(norm) * x[c] + sinc * u[c]
    return moved


@numba.njit(cache=True, nogil=True)
def _logmap(x, y, columns, starts):
    """log_x(y): y - x on the Euclidean columns; on each sphere block the tangent part of y at x scaled to the angle
    between them (the angle by atan2, accurate at small angles, as `manifolds.Sphere`)."""
    log = y - x
    for block in range(starts.shape[0] - 1):
        block_columns = columns[starts[block] : starts[block + 1]]
        cos = 0.0
        for c in block_columns:
            cos += x[c] * y[c]
        sin = 0.0
        for c in block_columns:
            log[c] = y[c] - cos * x[c]
            sin += log[c] ** 2
        sin = math.sqrt(sin)
        scale = math.atan2(sin, cos) / max(sin, _TINY)
        for c in block_columns:
            log[c] *= scale
    return log


@numba.njit(cache=True, nogil=True)
def _step(x, u, h, columns, starts):
    """exp_x(h u), the solvers' step."""
    return _expmap(x, h * u, columns, starts)


@numba.njit(cache=True, nogil=True)
def _transport(x, y, v, columns, starts):
    """v, tangent at x, transported to y: the identity on the Euclidean columns, the sphere's parallel transport
    along the geodesic from x to y on every sphere block."""
    moved = v.copy()
    log = _logmap(x, y, columns, starts)
    for block in range(starts.shape[0] - 1):
        block_columns = columns[starts[block] : starts[block + 1]]
        angle = 0.0
        for c in block_columns:
            angle += log[c] ** 2
        angle = math.sqrt(angle)
        along = 0.0
        for c in block_columns:
            along += log[c] / max(angle, _TINY) * v[c]
        for c in block_columns:
            unit = log[c] / max(angle, _TINY)
            moved[c] = v[c] + along * ((math.cos(angle) - 1.0) * unit - math.sin(angle) * x[c])
    return moved


@numba.njit(cache=True, nogil=True)
def _stage(x, direction, h, first_bias, hidden_biases, weights, columns, starts):
    """A Runge-Kutta stage: the field at exp_x(h direction), transported back to x."""
    moved = _step(x, direction, h, columns, starts)
    return _transport(moved, x, _field(moved, first_bias, hidden_biases, weights, columns, starts), columns, starts)


@numba.njit(cache=True, nogil=True)
def solve_fixed_step(
    x0,
    observation,
    condition_weight,
    condition_bias,
    first_beta,
    first_biases,
    input_weight,
    hidden_weights,
    hidden_biases,
    output_weight,
    output_bias,
    step_sizes,
    method,
    columns,
    starts,
):
    """The solve of every row of x0 (N, S), conditioned on its row of `observation` (N, C), through the steps
    `step_sizes` (K,) of `method` (`EULER`, `MIDPOINT`, `RK4`), projected onto the sphere blocks at the end, computed
    in float64; returns (N, S) in float32.

    The field at the solver's grid time g: the first layer's response to the observation, `condition_bias` +
    observation @ `condition_weight` (C, H), times `first_beta` (H,), added to its biases `first_biases` (G, H) at
    the grid's times; `input_weight` (S, H), `hidden_weights` (L, H, H) with `hidden_biases` (G, L, H),
    `output_weight` (H, S) and `output_bias` (S,); step k's stage times are the grid times k * M to k * M + M - 1
    (M = 1, 2, 3 by method).
    """
    stages = method + 1
    result = np.empty(x0.shape, dtype=np.float32)
    weights = (input_weight, hidden_weights, output_weight, output_bias)
    for row in range(x0.shape[0]):
        condition = _affine(condition_bias, observation[row], condition_weight) * first_beta
        x = x0[row].astype(np.float64)
        for k in range(step_sizes.shape[0]):
            h = step_sizes[k]
            g = k * stages
            k1 = _field(x, first_biases[g] + condition, hidden_biases[g], weights, columns, starts)
            if method == EULER:
                x = _step(x, k1, h, columns, starts)
                continue
            middle = first_biases[g + 1] + condition
            k2 = _stage(x, k1, 0.5 * h, middle, hidden_biases[g + 1], weights, columns, starts)
            if method == MIDPOINT:
                x = _step(x, k2, h, columns, starts)
                continue
            k3 = _stage(x, k2, 0.5 * h, middle, hidden_biases[g + 1], weights, columns, starts)
            k4 = _stage(x, k3, h, first_biases[g + 2] + condition, hidden_biases[g + 2], weights, columns, starts)
            x = _step(x, k1 + 2.0 * k2 + 2.0 * k3 + k4, h / 6.0, columns, starts)
        _projx(x, columns, starts)
        result[row] = x
    return result


@numba.njit(cache=True, nogil=True)
def continue_chunk(chunk, left_over, blend_weights, executed, num_known, fit, refit, pinned, columns, starts):
    """The chunk continuation of `policy.chunk_continuation.ChunkContinuation` for chunks (B, H, D), computed in
    float64, returned in float32: each of the first L rows moved along its geodesic toward the left-over's
    (B, L, D) row by its weight `blend_weights` (L,) (1: the left-over's row, 0: unchanged); where `refit`, the
    rows refitted by the linear map `fit` (H, K + H) of the log maps of the K = `num_known` known points and of the
    rows at the anchor (the last known point, else the first row), unless a log map is not finite; the first
    `pinned` rows the left-over's. The known points are the last K of the executed actions (B, n, D) followed by
    the left-over's first `pinned` rows. The sphere blocks are those of one action (D,)."""
    batch, horizon, dim = chunk.shape
    rows, num_executed = left_over.shape[1], executed.shape[1]
    out = chunk.astype(np.float64)
    for b in range(batch):
        for i in range(rows):
            w = blend_weights[i]
            if w == 1.0:
                out[b, i] = left_over[b, i]
            elif w != 0.0:
                x = out[b, i].copy()
                out[b, i] = _expmap(
                    x, w * _logmap(x, left_over[b, i].astype(np.float64), columns, starts), columns, starts
                )
    if refit:
        first_known = num_executed + pinned - num_known
        known = np.empty((batch, num_known, dim))
        for b in range(batch):
            for j in range(num_known):
                index = first_known + j
                known[b, j] = executed[b, index] if index < num_executed else left_over[b, index - num_executed]
        anchors = np.empty((batch, dim))
        tangents = np.empty((batch, num_known + horizon, dim))
        for b in range(batch):
            if num_known:
                anchors[b] = known[b, num_known - 1]
            else:
                anchors[b] = out[b, 0]
            for j in range(num_known):
                tangents[b, j] = _logmap(anchors[b], known[b, j], columns, starts)
            for j in range(horizon):
                tangents[b, num_known + j] = _logmap(anchors[b], out[b, j], columns, starts)
        if np.all(np.isfinite(tangents)):  # else nothing to fit, as on the tensor path
            for b in range(batch):
                for r in range(horizon):
                    fitted = np.zeros(dim)
                    for j in range(num_known + horizon):
                        weight = fit[r, j]
                        for d in range(dim):
                            fitted[d] += weight * tangents[b, j, d]
                    fitted = _proju(anchors[b], fitted, columns, starts)
                    out[b, r] = _projx(_expmap(anchors[b], fitted, columns, starts), columns, starts)
    for b in range(batch):
        for i in range(pinned):
            out[b, i] = left_over[b, i]
    return out.astype(np.float32)


@numba.njit(cache=True, nogil=True)
def point_error(points, columns, starts):
    """How far points (N, D) are from the manifold: infinite where an entry is not finite, else the largest
    | |block| - 1 | of a sphere block (0 without one). The sphere blocks are those of one point (D,)."""
    error = 0.0
    for n in range(points.shape[0]):
        for d in range(points.shape[1]):
            if not math.isfinite(points[n, d]):
                return math.inf
        for block in range(starts.shape[0] - 1):
            norm = 0.0
            for c in columns[starts[block] : starts[block + 1]]:
                norm += np.float64(points[n, c]) ** 2
            error = max(error, abs(math.sqrt(norm) - 1.0))
    return error


@numba.njit(cache=True, nogil=True)
def largest_difference(a, b):
    """max |a - b| over arrays (B, L, D) of one shape, NaN where an entry of either is NaN (never close)."""
    largest = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            for k in range(a.shape[2]):
                difference = abs(np.float64(a[i, j, k]) - np.float64(b[i, j, k]))
                if math.isnan(difference):
                    return math.nan
                largest = max(largest, difference)
    return largest


@numba.njit(cache=True, nogil=True)
def rows_up_to_last_nonzero(x):
    """The number of rows of x (B, L, D) up to the last one that holds a nonzero entry in some batch row."""
    for row in range(x.shape[1] - 1, -1, -1):
        for b in range(x.shape[0]):
            for d in range(x.shape[2]):
                if x[b, row, d] != 0:
                    return row + 1
    return 0


@numba.njit(cache=True, nogil=True)
def base_sample(eps, scales, uniform, temperature, columns, starts):
    """The base distribution's points (N, D) in float32 from standard normal draws `eps` (N, D), as
    `geometry.base_distributions.ManifoldBaseDistribution` makes them: `scales` (D,) times eps on the Euclidean
    columns; on each sphere block the wrapped Gaussian at the pole e (its last column), Exp_e of the scaled draw
    without its last entry, or where `uniform` the draw's direction, moved toward e to the fraction `temperature`
    of its geodesic unless that is 1. The sphere blocks are those of one point (D,)."""
    out = np.empty(eps.shape, dtype=np.float32)
    for n in range(eps.shape[0]):
        point = eps[n].astype(np.float64) * scales
        for block in range(starts.shape[0] - 1):
            block_columns = columns[starts[block] : starts[block + 1]]
            last = block_columns[block_columns.shape[0] - 1]
            pole = np.zeros(eps.shape[1])
            pole[last] = 1.0
            if uniform:
                norm = 0.0
                for c in block_columns:
                    norm += np.float64(eps[n, c]) ** 2
                norm = math.sqrt(norm)
                for c in block_columns:
                    point[c] = eps[n, c] / norm
                if temperature != 1.0:
                    one_block = np.array([0, block_columns.shape[0]])
                    toward = temperature * _logmap(pole, point, block_columns, one_block)
                    moved = _expmap(pole, toward, block_columns, one_block)
                    for c in block_columns:
                        point[c] = moved[c]
                continue
            point[last] = 0.0  # the tangent space at e
            norm = 0.0
            for c in block_columns:
                norm += point[c] ** 2
            norm = math.sqrt(norm)
            sinc = 1.0 if norm == 0.0 else math.sin(norm) / norm
            for c in block_columns:
                point[c] = math.cos(norm) * pole[c] + sinc * point[c]
        out[n] = point
    return out
