"""The MLP vector field v_theta(x_t, t | o) of RFMP."""

import functools
import itertools
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


class LearnableSwish(nn.Module):
    """Swish x * sigmoid(beta * x) with a learnable slope beta per unit (Ramachandran et al., 2017)."""

    def __init__(self, num_features: int):
        super().__init__()
        self.beta = nn.Parameter(torch.ones(num_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(self.beta * x)


class TimeConditionedLinear(nn.Module):
    """A linear layer whose bias moves linearly with the flow time t, so every layer sees t."""

    def __init__(self, in_features: int, out_features: int):
        super().__init__()
        self.linear = nn.Linear(in_features, out_features)
        self.time_bias = nn.Linear(1, out_features, bias=False)

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.linear(x) + self.time_bias(t)


class MLPVectorField(nn.Module):
    """An MLP from (x_t, t, o) to an ambient velocity of the same shape as x_t.

    The caller projects the output onto the tangent space at x_t.

    Args:
        state_dim: Flattened size of x_t (horizon * action_dim).
        condition_dim: Size of the observation vector o.
        hidden_dim: Width of the hidden layers.
        num_layers: Number of linear layers (at least 2).
    """

    def __init__(self, state_dim: int, condition_dim: int, hidden_dim: int, num_layers: int):
        super().__init__()
        self.state_dim = state_dim
        widths = [state_dim + condition_dim + 1] + [hidden_dim] * (num_layers - 1)
        self.layers = nn.ModuleList(TimeConditionedLinear(i, o) for i, o in itertools.pairwise(widths))
        self.activations = nn.ModuleList(LearnableSwish(hidden_dim) for _ in range(num_layers - 1))
        self.output = nn.Linear(hidden_dim, state_dim)
        # The sampler's folded weights and the parameter versions they were folded from, see `_folded_weights`.
        # The modules holding parameters are listed once: walking the module tree costs more than a whole step.
        self._folded_cache: tuple[tuple, FoldedWeights] | None = None
        self._parameter_holders = [module for module in self.modules() if module._parameters]

    def embed_condition(self, condition: torch.Tensor) -> torch.Tensor:
        """The first layer's response to the observation vector (N, condition_dim) -> (N, hidden_dim).

        It is constant during one ODE solve, so the sampler computes it once per chunk instead of once per step.
        """
        first = self.layers[0].linear
        return F.linear(condition, *condition_weights(first, self.state_dim))

    def forward(self, x: torch.Tensor, t: torch.Tensor, condition_embedding: torch.Tensor) -> torch.Tensor:
        """x: (N, state_dim), t: (N, 1), condition_embedding: (N, hidden_dim) from `embed_condition`."""
        first = self.layers[0]
        weight = first.linear.weight
        # The first layer applied to [x, t, condition], with the condition's part precomputed.
        h = F.linear(x, weight[:, : self.state_dim]) + t * weight[:, self.state_dim] + condition_embedding
        h = self.activations[0](h + first.time_bias(t))
        for layer, activation in zip(self.layers[1:], self.activations[1:], strict=True):
            h = activation(layer(h, t))
        return self.output(h)

    def condition_on(self, condition: torch.Tensor, times: Sequence[float] = ()) -> "ConditionedVectorField":
        """The field for one observation vector (N, condition_dim) at times shared by the batch, for the sampler;
        the biases at `times` (the solver's time grid, `ode_solvers.time_grid`) are computed in advance, all at once,
        and found by their index in `times` (`ConditionedVectorField.at_grid`)."""
        return ConditionedVectorField(self._folded_weights(tuple(times)), condition)

    def _folded_weights(self, times: tuple[float, ...]) -> "FoldedWeights":
        # Inference folds once and reuses it until a parameter changes: an optimizer step, an EMA update or
        # load_state_dict bumps the parameter's version (writes through `.data` do not). With gradients on, fold
        # anew so that they flow; parameters made under torch.inference_mode keep no version, fold them anew too.
        if torch.is_grad_enabled():
            return FoldedWeights(self, times)
        parameters = [p for module in self._parameter_holders for p in module._parameters.values() if p is not None]
        try:
            key = (times, *((parameter.data_ptr(), parameter._version) for parameter in parameters))
        except RuntimeError:  # an inference tensor: it has no version
            return FoldedWeights(self, times)
        if self._folded_cache is None or self._folded_cache[0] != key:
            self._folded_cache = (key, FoldedWeights(self, times))
        return self._folded_cache[1]


def condition_weights(first: nn.Linear, state_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The weight (hidden_dim, condition_dim) and bias of the first layer's response to the observation vector,
    whose inputs come after the state's `state_dim` and the time's."""
    return first.weight[:, state_dim + 1 :], first.bias


class FoldedWeights:
    """The weights of an `MLPVectorField` rewritten for the sampler's many calls at batch size 1.

    An ODE solve evaluates the field at one time for the whole batch, ten or more times per action chunk; at batch
    size 1 the cost is the number of tensor operations, so the constant parts are folded in once: the time weights
    into each layer's bias (for all the solver's times at once), and each Swish slope beta into the weights, since
    a * sigmoid(beta a) = silu(beta a) / beta. A layer is then one `addmm` and one `silu` instead of 6 operations
    in `forward`, which serves the per-sample times of training. Only the first layer's bias depends on the
    observation: `ConditionedVectorField` adds it per chunk.
    """

    def __init__(self, field: MLPVectorField, times: tuple[float, ...]):
        first = field.layers[0]
        state_dim = field.state_dim
        # First layer: W_x x + t (w_t + time weight) + the condition embedding, which holds the layer's bias.
        weights = [first.linear.weight[:, :state_dim].T] + [layer.linear.weight.T for layer in field.layers[1:]]
        biases = [torch.zeros_like(first.linear.bias)] + [layer.linear.bias for layer in field.layers[1:]]
        time_weights = [first.linear.weight[:, state_dim] + first.time_bias.weight[:, 0]]
        time_weights += [layer.time_bias.weight[:, 0] for layer in field.layers[1:]]
        # beta = 0 is the linear unit a / 2, the limit of silu(beta a) / beta; keep the division finite.
        betas = [torch.where(a.beta.abs() < 1e-6, 1e-6, a.beta) for a in field.activations]
        self.layers = []
        for i, (weight, bias, time_weight, beta) in enumerate(zip(weights, biases, time_weights, betas, strict=True)):
            if i > 0:
                weight = weight / betas[i - 1].unsqueeze(-1)  # undo the previous layer's beta on its output
            self.layers.append((weight * beta, bias * beta, time_weight * beta))
        self.first_beta = betas[0]
        # The condition's part of the first layer, with the layer's bias (`embed_condition`), not folded.
        self.condition_weight, self.condition_bias = condition_weights(first.linear, state_dim)
        self.output = (field.output.weight.T / betas[-1].unsqueeze(-1), field.output.bias)
        self.times = times
        grid = torch.tensor(times, dtype=self.first_beta.dtype, device=self.first_beta.device).view(-1, 1)
        # The time-dependent biases of every layer at every prepared time: (times, hidden) per layer.
        per_layer = [bias + grid * time_weight for _, bias, time_weight in self.layers]
        self.first_biases_at_times = per_layer[0].unsqueeze(1)  # (times, 1, hidden), broadcast over the batch
        # The biases of the layers after the first at each prepared time, by the time's index.
        self.hidden_biases_at_times = [[biases[i] for biases in per_layer[1:]] for i in range(len(times))]

    def first_bias(self, t: float) -> torch.Tensor:
        """The first layer's time-dependent bias at any time t, without the condition."""
        _, bias, time_weight = self.layers[0]
        return torch.add(bias, time_weight, alpha=t)

    def hidden_biases(self, t: float) -> list[torch.Tensor]:
        """The time-dependent biases of the layers after the first at any time t."""
        return [torch.add(bias, time_weight, alpha=t) for _, bias, time_weight in self.layers[1:]]


class ConditionedVectorField:
    """The sampler's field for one observation vector (N, condition_dim): `FoldedWeights` plus the condition's
    response, added to the first layer's bias at every prepared time in one operation per chunk. The compiled
    sampler reads the observation vector itself and computes the response in its own code."""

    def __init__(self, folded: FoldedWeights, observation: torch.Tensor):
        self.folded = folded
        self.observation = observation

    @functools.cached_property
    def condition(self) -> torch.Tensor:
        """The first layer's response to the observation (N, hidden_dim), its bias in it, times the first slope."""
        folded = self.folded
        return F.linear(self.observation, folded.condition_weight, folded.condition_bias) * folded.first_beta

    @functools.cached_property  # on the first call at a prepared time: dopri5 calls at other times only
    def first_biases_at_grid(self) -> torch.Tensor:
        """The first layer's biases with the condition at every prepared time: (times, N, hidden)."""
        return torch.add(self.folded.first_biases_at_times, self.condition)

    @functools.cached_property
    def _first_biases_at_times(self) -> tuple[torch.Tensor, ...]:
        return self.first_biases_at_grid.unbind(0)

    def __call__(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """x: (N, state_dim), t: the flow time of every row, any time (the adaptive solver's)."""
        hidden = self._hidden(x, self.folded.first_bias(t) + self.condition, self.folded.hidden_biases(t))
        return torch.addmm(self.folded.output[1], hidden, self.folded.output[0])

    def at_grid(self, x: torch.Tensor, index: int) -> torch.Tensor:
        """x: (N, state_dim), at the prepared time `times[index]` of every row (`MLPVectorField.condition_on`)."""
        hidden = self._hidden(x, self._first_biases_at_times[index], self.folded.hidden_biases_at_times[index])
        return torch.addmm(self.folded.output[1], hidden, self.folded.output[0])

    def _hidden(self, x: torch.Tensor, first_bias: torch.Tensor, hidden_biases: list[torch.Tensor]) -> torch.Tensor:
        h = x
        for (weight, _, _), bias in zip(self.folded.layers, [first_bias, *hidden_biases], strict=True):
            h = F.silu(torch.addmm(bias, h, weight), inplace=True)  # on addmm's fresh output: one allocation less
        return h
