"""The run loop's saved state: the run directories it locks, and everything a killed loop needs to go on exactly.

:class:`LoopState` is the part of :class:`~.run_loop.RunLoop` that touches the disk
before and while it runs: :meth:`~LoopState._prepare` locks every directory the loop
writes (one writer, :mod:`dogsheep_marl.runlock`) and refuses to overwrite what it
was not asked to; :meth:`~LoopState.state_dict` and :meth:`~LoopState._restore` are
``population.pt``'s contents (written atomically by the loop every
``budget.checkpoint_every`` episodes of its leading member), so a resumed loop is the
unkilled one (``tests/test_faults.py``).
"""

from __future__ import annotations

import os

from .. import runlock
from ..envs.batched import STATE_ATTRIBUTES
from ..errors import ConfigError
from .checkpoint import read_state
from .run_base import prepare_run_dir, read_results, restore_logger


class LoopState:
    """The saved state of a :class:`~.run_loop.RunLoop` (module docstring); its attributes are the loop's."""

    def _prepare(self) -> dict | None:
        """The saved state to resume, if any, after locking the loop's directories (one
        writer: before anything there is read or removed) and refusing to overwrite anything
        not asked to (:func:`.run_base.prepare_run_dir`); a refused loop holds no lock."""
        held = list(dict.fromkeys([self.state_dir, *self.run_dirs]))
        for d in held:
            runlock.acquire(d)
        try:
            exists = os.path.isfile(self.state_path)
            if exists and any(c.overwrite for c in self.cfgs):
                os.unlink(self.state_path)  # a member trained afresh restarts its population
                exists = False
            for d, cfg in zip(self.run_dirs, self.cfgs):  # a member resumes with its population's state
                prepare_run_dir(d, cfg.overwrite, cfg.resume, marks=self.MARKS, owned=self.OWNED, resumable=exists)
            os.makedirs(self.state_dir, exist_ok=True)
            if not exists:
                return None
            if not self.cfgs[0].resume:
                raise ConfigError(f"invalid config resume=False: {self.state_path!r} holds a {self.name} in training; "
                                  "pass resume=true to continue it or overwrite=true to start again")
            return read_state(self.state_path, self.STATE_FORMAT, self.plain, self.device)
        except BaseException:
            for d in held:
                runlock.release(d)
            raise

    def state_dict(self) -> dict:
        """Everything a killed loop needs to go on exactly."""
        return {
            "format": self.STATE_FORMAT, "configs": self.plain,
            "learners": {side: learner.state_dict() for side, learner in self.learners.items()},
            "progress": [p.state_dict() for p in self.progress],
            "active": list(self.active), "slots": list(self.slots), "roles": self.roles,
            "trained": self.trained, "updates": self.updates,
            "credit": {side: c.credit for side, c in self.credit.items()},
            "losses": {side: lm.state_dict() for side, lm in self.losses.items()},
            "final": {str(m): f for m, f in self.final.items()},
            "graded": sorted(self.graded),
            "frames": self.frames, "wall_seconds": self.wall_seconds,
            "generators": {k: g.get_state() for k, g in self.gen.items()},
            "env": {name: getattr(self.env, name).clone() for name in STATE_ATTRIBUTES},
            "obs": self.obs.clone(),
            "loggers": [None if lg is None else lg.state_dict() for lg in self.loggers],
            **self._extra_state(),
        }

    def _restore(self, saved: dict) -> None:
        for side, learner in self.learners.items():
            learner.load_state_dict(saved["learners"][side])
            self.credit[side].credit = saved["credit"][side]
            self.losses[side].load_state_dict(saved["losses"][side])
        for p, state in zip(self.progress, saved["progress"]):
            p.load_state_dict(state)
        self.active, self.roles = list(saved["active"]), saved["roles"]
        self.trained, self.updates = saved["trained"], saved["updates"]
        self.final = {int(m): {side: _on_cpu(s) for side, s in f.items()} for m, f in saved["final"].items()}
        self.graded = {m: r for m in saved.get("graded", []) if (r := read_results(self.run_dirs[m])) is not None}
        self.frames, self.wall_seconds = saved["frames"], saved["wall_seconds"]
        for k, g in self.gen.items():
            g.set_state(saved["generators"][k].cpu())
        for name, value in saved["env"].items():
            setattr(self.env, name, value.to(self.device))
        self.obs = saved["obs"].to(self.device)
        for lg, state, cfg, d in zip(self.loggers, saved["loggers"], self.cfgs, self.run_dirs):
            restore_logger(lg, state, cfg.logger.backend, d)
        self._restore_extra(saved)


def _on_cpu(state: dict) -> dict:
    return {**state, "state_dict": {k: v.cpu() for k, v in state["state_dict"].items()}}
