"""One gradient step of stacked members: the clip, Adam and the soft target update, all PyTorch's.

* :class:`MemberAdam`: ``torch.optim.Adam`` (fused) with each member's row of a
  :class:`~.networks.StackedMLP` as its own parameter, so each member has its own
  moments *and its own step count* (the bias correction): a member that does not
  learn now (a finished member, a self-play side that is frozen) is given no
  gradient and PyTorch's Adam skips it, exactly as its standalone run would not
  have stepped. The moments live stacked (``[M, P]``, each member's state a view
  of its row), so checkpoints and compaction act on one tensor each.
* :func:`clip_per_member`: ``torch.nn.utils.clip_grad_norm_`` for each member on its own.
* :func:`soft_update`: ``target ← (1 − τ)·target + τ·online`` (TorchRL's
  ``SoftUpdate``), with ``Tensor.lerp_``.
"""

from __future__ import annotations

import torch

from .networks import StackedMLP


def clip_per_member(grad: torch.Tensor, max_norm: float | None) -> None:
    """Scale each member's gradient (row ``m`` of ``grad`` ``[M, P]``) so its norm is at
    most ``max_norm``, as ``clip_grad_norm_`` does for one network (its ``1e-6``)."""
    if max_norm is not None:
        norms = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
        grad.mul_((max_norm / (norms + 1e-6)).clamp_(max=1.0))


def soft_update(target: StackedMLP, online: StackedMLP, tau: float, rows: torch.Tensor | None = None) -> None:
    """``target ← (1 − τ)·target + τ·online``; with ``rows`` (``[M]`` booleans) only those members' targets move."""
    if rows is None:
        target.flat.lerp_(online.flat, tau)
    else:
        target.flat.copy_(torch.where(rows[:, None], target.flat.lerp(online.flat, tau), target.flat))


class MemberAdam:
    """``torch.optim.Adam(lr, fused=True)`` (β = (0.9, 0.999), ε = 1e-8, PyTorch's
    defaults) over the members of ``net``, one parameter per member (module docstring).

    Where every member steps and all share their step count (a population whose members
    all learn: the common case) the same Adam acts on the stacked tensor as one
    parameter, its step count theirs: the same arithmetic, element-wise, without a
    per-member parameter's overhead (about 50 µs a member and step at 1,000 members)."""

    def __init__(self, net: StackedMLP, lr: float):
        self.net, self.lr = net, lr
        M, P = net.flat.shape
        self.exp_avg = torch.zeros_like(net.flat)
        self.exp_avg_sq = torch.zeros_like(net.flat)
        self.steps = torch.zeros(M, dtype=torch.float32, device=net.flat.device)
        self.grad = torch.zeros_like(net.flat)
        self._bind()

    def _bind(self) -> None:
        """(Re)make the optimiser over views of the current stacked tensors."""
        flat, M = self.net.flat, self.net.flat.shape[0]
        self.params = [flat[m] for m in range(M)]
        fused = flat.device.type in ("cpu", "cuda")
        self.optimiser = torch.optim.Adam(self.params, lr=self.lr, fused=fused)
        for m, p in enumerate(self.params):
            self.optimiser.state[p] = {"step": self.steps[m], "exp_avg": self.exp_avg[m],
                                       "exp_avg_sq": self.exp_avg_sq[m]}
        self._all_bound = False
        self.whole = torch.optim.Adam([flat], lr=self.lr, fused=fused)
        self._whole_step = torch.zeros((), dtype=torch.float32, device=flat.device)
        self.whole.state[flat] = {"step": self._whole_step, "exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq}

    def step(self, grad: torch.Tensor, rows: torch.Tensor | None = None) -> None:
        """One Adam step of every member with the gradient ``grad`` ``[M, P]``, or, with
        ``rows`` (``[M]`` booleans), of those members only: the others' weights,
        moments and step counts stay exactly as they were."""
        if grad is not self.grad:
            self.grad.copy_(grad)
        if (rows is None or bool(rows.all())) and bool((self.steps == self.steps[0]).all()):
            self._whole_step.fill_(self.steps[0])
            self.net.flat.grad = self.grad
            self.whole.step()
            self.steps += 1
            return
        if rows is None:
            if not self._all_bound:
                for m, p in enumerate(self.params):
                    p.grad = self.grad[m]
                self._all_bound = True
        else:
            for m, (p, on) in enumerate(zip(self.params, rows.tolist())):
                p.grad = self.grad[m] if on else None
            self._all_bound = False
        self.optimiser.step()

    def keep(self, idx: torch.Tensor) -> None:
        """Keep only the members ``idx`` (after the network itself kept them)."""
        self.exp_avg, self.exp_avg_sq = self.exp_avg[idx].contiguous(), self.exp_avg_sq[idx].contiguous()
        self.steps, self.grad = self.steps[idx].contiguous(), self.grad[idx].contiguous()
        self._bind()

    def state_dict(self) -> dict:
        return {"exp_avg": self.exp_avg.clone(), "exp_avg_sq": self.exp_avg_sq.clone(), "steps": self.steps.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
        self.steps.copy_(torch.as_tensor(state["steps"], dtype=torch.float32).expand_as(self.steps))
        self._bind()
