"""DQN (paper §5.2, Algorithm 1) as a loss over stacked Q-networks; autograd does the rest.

The TD(0) target of a transition ``(s, a, r, s', terminated)`` is

    y = r + γ·(1 − terminated)·max_a' Q_target(s', a')

(double DQN, ``model.double_dqn``: ``Q_target(s', argmax_a' Q(s', a'))``, van Hasselt
et al. 2016), and the loss is the ``model.loss`` distance between ``Q(s, a)`` and
``y``, averaged over the member's batch: TorchRL's ``DQNLoss`` with a TD(0)
estimator (``tests/test_losses.py`` holds the two equal). A truncated game (the
time-out) bootstraps; an escape or a capture does not. An n-step transition
(``model.n_step``, :class:`~.replay.NStepWindow`) brings its return as ``r`` and
``γ^k`` in place of ``γ``. With ``model.dueling`` every Q-value is the dueling
aggregation of the network's value and advantages (:func:`.models.dueling_q`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from . import models
from .networks import StackedMLP

# model.loss → PyTorch's element-wise distance (TorchRL's ``distance_loss``: l2 is
# ``mse_loss``, smooth_l1 is ``smooth_l1_loss`` with β = 1).
DISTANCES = {"l2": F.mse_loss, "smooth_l1": F.smooth_l1_loss, "l1": F.l1_loss}


def discount(batch: dict, cfg):
    """The discount of each sampled transition's bootstrap: ``γ``, or ``γ^k`` of an
    n-step transition of ``k`` steps (its ``discount`` field)."""
    return cfg.gamma if "discount" not in batch else batch["discount"].squeeze(-1)


def q_values(out: torch.Tensor, cfg) -> torch.Tensor:
    """A Q-network's Q-values from its last layer: ``out`` itself, or with ``model.dueling``
    the aggregation of its value and advantages."""
    return models.dueling_q(out) if cfg.dueling else out


def dqn_loss(q: StackedMLP, q_target: StackedMLP, weights: torch.Tensor, batch: dict, cfg) -> dict:
    """Each member's DQN loss ``[M]`` (``"loss"``) and TD errors ``q − y`` ``[M, B]``
    (``"td_error"``, detached), the Q-network read through ``weights`` (its
    :meth:`~.networks.StackedMLP.leaf`). ``batch``: ``[M, B, ·]`` fields, the policy
    network's input columns as ``features`` and ``next_features``."""
    with torch.no_grad():
        next_q = q_values(q_target(batch["next_features"]), cfg)
        if cfg.double_dqn:
            chosen = q_values(q(batch["next_features"]), cfg).argmax(-1, keepdim=True)
            next_value = next_q.gather(-1, chosen).squeeze(-1)
        else:
            next_value = next_q.max(-1).values
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_value
    taken = q_values(q(batch["features"], weights), cfg).gather(-1, batch["action"].long()).squeeze(-1)
    loss = DISTANCES[cfg.loss](taken, y, reduction="none").mean(-1)
    return {"loss": loss, "td_error": (taken - y).detach()}


# -- the same gradient without autograd's engine -------------------------------------------------
# For the Q-network of the paper (ReLU layers, no dueling head) and the smooth-L1 or L2
# distance, :func:`dqn_loss_and_grads` computes the loss and its gradient by the very
# kernels autograd runs for ``dqn_loss(...)["loss"].sum().backward()``, in its order
# (derivatives.yaml's formulas: ``baddbmm``'s, ``threshold_backward`` for the ReLU,
# ``scatter_add_`` for the gather, ``sum_to`` for a broadcast bias): the same numbers to
# the bit, without the graph's bookkeeping, and with the large intermediates written
# into buffers kept from one update to the next (a population's are megabytes).
# model.loss → (the distance's kernel, its backward), as F.smooth_l1_loss (β = 1) and
# F.mse_loss call them for two tensors of one shape with reduction="none" (0)
_smooth_l1_backward = torch.ops.aten.smooth_l1_loss_backward.default
_mse_backward = torch.ops.aten.mse_loss_backward.default
_threshold_backward = torch.ops.aten.threshold_backward.grad_input
LOSS_BACKWARDS = {
    "smooth_l1": (lambda x, y: torch._C._nn.smooth_l1_loss(x, y, 0, 1.0),
                  lambda grad, x, y: _smooth_l1_backward(grad, x, y, 0, 1.0)),
    "l2": (lambda x, y: torch._C._nn.mse_loss(x, y, 0), lambda grad, x, y: _mse_backward(grad, x, y, 0)),
}


def direct_gradient(net: StackedMLP, cfg) -> bool:
    """Whether :func:`dqn_loss_and_grads` computes this Q-network's loss and gradient."""
    return net.activation == "relu" and not cfg.dueling and cfg.loss in LOSS_BACKWARDS


def _buffer(buffers: dict, key, shape, like: torch.Tensor) -> torch.Tensor:
    buf = buffers.get(key)
    if buf is None or buf.shape != shape or buf.device != like.device:
        buf = buffers[key] = torch.empty(shape, dtype=like.dtype, device=like.device)
    return buf


def _forward(net: StackedMLP, x: torch.Tensor) -> list[torch.Tensor]:
    """``net``'s layers' outputs for ``x`` (each hidden one after its in-place ReLU), as
    :meth:`~.networks.StackedMLP.preactivation` computes them."""
    layers, outs = net.layers(), []
    for i, (w, b) in enumerate(layers):
        x = torch.baddbmm(b, x, w)  # (into a buffer, out=, it is no faster: 5-10% slower at 1,000 members)
        if i < len(layers) - 1:
            x = torch.relu_(x)
        outs.append(x)
    return outs


def dqn_loss_and_grads(q: StackedMLP, q_target: StackedMLP, batch: dict, cfg, buffers: dict):
    """:func:`dqn_loss`'s dict and the gradient of the sum of the members' losses, one
    tensor per tensor of ``q.params`` (where :func:`direct_gradient`); ``buffers``: a dict
    the caller keeps for the intermediates."""
    with torch.no_grad():
        next_q = _forward(q_target, batch["next_features"])[-1]
        if cfg.double_dqn:
            chosen = _forward(q, batch["next_features"])[-1].argmax(-1, keepdim=True)
            next_value = next_q.gather(-1, chosen).squeeze(-1)
        else:
            next_value = next_q.max(-1).values
        y = batch["reward"].squeeze(-1) + discount(batch, cfg) * (1.0 - batch["terminated"].squeeze(-1)) * next_value
        x = batch["features"]
        outs = _forward(q, x)
        index = batch["action"].long()
        taken = outs[-1].gather(-1, index).squeeze(-1)
        distance, distance_backward = LOSS_BACKWARDS[cfg.loss]
        loss = distance(taken, y).mean(-1)
        # backward: sum → mean(-1) → the distance → squeeze → gather → the layers
        M, B = taken.shape
        grad = buffers.get(("mean", M, B, loss.device))  # the mean's gradient: a constant, made once
        if grad is None:
            grad = torch.ones((), dtype=loss.dtype, device=loss.device).expand(M).unsqueeze(-1).expand(M, B) / B
            buffers[("mean", M, B, loss.device)] = grad
        grad = distance_backward(grad, taken, y).unsqueeze(-1)
        grad = _buffer(buffers, "gather", outs[-1].shape, outs[-1]).zero_().scatter_add_(-1, index, grad)
        layers = q.layers()
        grads = [None] * (2 * len(layers))  # the gradient's tensors live in buffers too: the step consumes them
        for i in range(len(layers) - 1, -1, -1):
            w, b = layers[i]
            inp = outs[i - 1] if i else x
            grads[2 * i + 1] = (torch.sum(grad, [1], keepdim=True, out=_buffer(buffers, ("d_b", i), b.shape, b))
                                if grad.shape[1] != 1 else grad)
            grads[2 * i] = torch.bmm(inp.transpose(1, 2), grad, out=_buffer(buffers, ("d_w", i), w.shape, w))
            if i:
                back = torch.bmm(grad, w.transpose(1, 2), out=_buffer(buffers, ("back", i), inp.shape, inp))
                grad = _threshold_backward(
                    back, inp, 0, grad_input=_buffer(buffers, ("grad", i), back.shape, back))
    return {"loss": loss, "td_error": taken - y}, grads
