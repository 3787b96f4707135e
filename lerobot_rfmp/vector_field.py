"""The MLP vector field v_theta(x_t, t | o) of RFMP."""

import itertools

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

    def embed_condition(self, condition: torch.Tensor) -> torch.Tensor:
        """The first layer's response to the observation vector (N, condition_dim) -> (N, hidden_dim).

        It is constant during one ODE solve, so the sampler computes it once per chunk instead of once per step.
        """
        first = self.layers[0].linear
        return F.linear(condition, first.weight[:, self.state_dim + 1 :], first.bias)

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

    def condition_on(self, condition_embedding: torch.Tensor) -> "ConditionedVectorField":
        """The field for one observation embedding (N, hidden_dim) at times shared by the batch, for the sampler."""
        return ConditionedVectorField(self, condition_embedding)


class ConditionedVectorField:
    """`MLPVectorField.forward` with the condition and the time terms folded into each layer's bias.

    An ODE solve evaluates the field at one time for the whole batch, ten or more times per action chunk; at batch
    size 1 the cost is the number of tensor operations, so each layer here is one `addmm` (with its bias moved by
    t) and the Swish: about half the operations of `forward`, which also serves per-sample times in training.
    """

    def __init__(self, field: MLPVectorField, condition_embedding: torch.Tensor):
        first = field.layers[0]
        state_dim = field.state_dim
        # First layer: W_x x + t (w_t + time weight) + condition embedding (which holds the layer's bias).
        first_time_weight = first.linear.weight[:, state_dim] + first.time_bias.weight[:, 0]
        self.layers = [(first.linear.weight[:, :state_dim].T, condition_embedding, first_time_weight)]
        self.layers += [
            (layer.linear.weight.T, layer.linear.bias, layer.time_bias.weight[:, 0]) for layer in field.layers[1:]
        ]
        self.betas = [activation.beta for activation in field.activations]
        self.output = (field.output.weight.T, field.output.bias)

    def __call__(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """x: (N, state_dim), t: the flow time of every row."""
        h = x
        for (weight, bias, time_weight), beta in zip(self.layers, self.betas, strict=True):
            h = torch.addmm(torch.add(bias, time_weight, alpha=t), h, weight)
            h = h * torch.sigmoid(beta * h)
        return torch.addmm(self.output[1], h, self.output[0])
