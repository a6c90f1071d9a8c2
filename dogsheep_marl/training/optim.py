"""One gradient step of stacked members: the clip, Adam and the soft target update, all PyTorch's.

* :class:`MemberAdam`: PyTorch's fused Adam with each member's row of a
  :class:`~.networks.StackedMLP` as its own parameter, so each member has its own
  moments *and its own step count* (the bias correction): a member that does not
  learn now (a finished member, a self-play side that is frozen) is left out of the
  step, exactly as its standalone run would not have stepped. The moments live stacked (``[M, P]``, each member's state a view
  of its row), so checkpoints and compaction act on one tensor each.
* :func:`clip_per_member`: ``torch.nn.utils.clip_grad_norm_`` for each member on its own.
* :func:`soft_update`: ``target ← (1 − τ)·target + τ·online`` (TorchRL's
  ``SoftUpdate``), with ``Tensor.lerp_``.
"""

from __future__ import annotations

import torch
from torch.optim.adam import adam

from .networks import StackedMLP, flatten, unflatten


def clip_per_member(grads: list[torch.Tensor], max_norm: float | None) -> None:
    """Scale each member's gradient (row ``m`` of every tensor of ``grads``, ``[M, ...]``) so
    its norm is at most ``max_norm``, as ``clip_grad_norm_`` does for one network (its ``1e-6``)."""
    if max_norm is None:
        return
    M = grads[0].shape[0]
    if M == 1:  # one member: its gradient is the tensors' whole (clip_grad_norm_'s foreach arithmetic)
        norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
        torch._foreach_mul_(grads, (max_norm / (norm + 1e-6)).clamp_(max=1.0))
        return
    norms = torch.stack([g.reshape(M, -1).square().sum(1) for g in grads]).sum(0).sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp_(max=1.0)
    for g in grads:
        g.mul_(scale.reshape(M, *([1] * (g.dim() - 1))))


def soft_update(target: StackedMLP, online: StackedMLP, tau: float, rows: torch.Tensor | None = None) -> None:
    """``target ← (1 − τ)·target + τ·online``; with ``rows`` (``[M]`` booleans) only those members' targets move."""
    if rows is None:
        torch._foreach_lerp_(target.params, online.params, tau)
        return
    for t, o in zip(target.params, online.params):
        t.copy_(torch.where(rows.reshape(-1, *([1] * (t.dim() - 1))), t.lerp(o, tau), t))


class MemberAdam:
    """Adam (β = (0.9, 0.999), ε = 1e-8, PyTorch's defaults) over the members of ``net``,
    each member its own parameter with its own step count (module docstring), by PyTorch's
    fused Adam kernel (``torch.optim.adam.adam``, the function ``torch.optim.Adam.step``
    calls; ``tests/test_learning_core.py`` holds it equal to ``torch.optim.Adam`` member by
    member). The moments are stacked as the network's tensors are.

    Where every member steps and all share their step count (a population whose members
    all learn: the common case) the kernel acts on the stacked tensors whole: the same
    arithmetic, element-wise, without a per-member parameter's overhead."""

    def __init__(self, net: StackedMLP, lr: float):
        self.net, self.lr = net, lr
        self._exp_avg = [torch.zeros_like(p) for p in net.params]
        self._exp_avg_sq = [torch.zeros_like(p) for p in net.params]
        # one count per member and tensor (the kernel counts each tensor's steps); all columns alike
        self._steps = torch.zeros(net.members, len(net.params), dtype=torch.float32, device=net.params[0].device)
        self._uniform = True  # whether every member's step count is the same
        self._first = None  # views of the first member's counts (step's uniform case), made once

    @property
    def steps(self) -> torch.Tensor:
        """Each member's step count, ``[M]``."""
        return self._steps[:, 0]

    @property
    def exp_avg(self) -> torch.Tensor:
        """The first moments, one row per member ``[M, P]`` (a copy)."""
        return flatten(self._exp_avg)

    @property
    def exp_avg_sq(self) -> torch.Tensor:
        """The second moments, one row per member ``[M, P]`` (a copy)."""
        return flatten(self._exp_avg_sq)

    def _adam(self, params, grads, exp_avgs, exp_avg_sqs, steps) -> None:
        if not params:
            return
        adam(params, grads, exp_avgs, exp_avg_sqs, [], steps, fused=params[0].device.type in ("cpu", "cuda"),
             amsgrad=False, beta1=0.9, beta2=0.999, lr=self.lr, weight_decay=0.0, eps=1e-8, maximize=False)

    def step(self, grads: list[torch.Tensor], rows: torch.Tensor | None = None) -> None:
        """One Adam step of every member with the gradients ``grads`` (one per tensor of the
        network), or, with ``rows`` (``[M]`` booleans), of those members only: the others'
        weights, moments and step counts stay exactly as they were."""
        params = self.net.params
        if (rows is None or bool(rows.all())) and self._uniform:
            if self._first is None:  # the counts every member shares, one per tensor (views of row 0)
                self._first = list(self._steps[0].unbind())
            self._adam(params, grads, self._exp_avg, self._exp_avg_sq, self._first)
            if self._steps.shape[0] > 1:
                self._steps[1:] = self._steps[0]
            return
        on = range(self._steps.shape[0]) if rows is None else rows.nonzero().squeeze(-1).tolist()
        pick = lambda tensors: [t[m] for m in on for t in tensors]  # noqa: E731
        self._adam(pick(params), pick(grads), pick(self._exp_avg), pick(self._exp_avg_sq),
                   [self._steps[m, i] for m in on for i in range(len(params))])
        self._uniform = bool((self.steps == self.steps[0]).all())

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the members ``idx`` (the network keeps them itself)."""
        self._exp_avg = [t[idx].contiguous() for t in self._exp_avg]
        self._exp_avg_sq = [t[idx].contiguous() for t in self._exp_avg_sq]
        self._steps = self._steps[idx].contiguous()
        self._first = None
        self._uniform = bool((self.steps == self.steps[0]).all())

    def state_dict(self) -> dict:
        return {"exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq, "steps": self.steps.clone()}

    def load_state_dict(self, state: dict) -> None:
        shapes = self.net.param_shapes()
        for mine, saved in ((self._exp_avg, state["exp_avg"]), (self._exp_avg_sq, state["exp_avg_sq"])):
            for t, s in zip(mine, unflatten(saved, shapes), strict=True):
                t.copy_(s)
        steps = torch.as_tensor(state["steps"], dtype=torch.float32)
        self._steps.copy_(steps.reshape(-1, 1).expand_as(self._steps) if steps.dim() else steps.expand_as(self._steps))
        self._uniform = bool((self.steps == self.steps[0]).all())
