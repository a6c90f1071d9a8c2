"""The progress of a reproduction's training: a line per run as it finishes, and the time left.

The runs are trained by ``train/population.py`` jobs that Hydra's launcher
starts: joblib's loky worker processes (``local``) or submitit's jobs (``slurm``,
``submitit_local``). Their output is not the reproduction's to shape (on a
cluster it goes to one log file per job), and a population prints its members'
grades only once all of them are graded. What every launcher leaves, as each
member is graded, is that member's ``results.json``, written atomically (a
rename) in its run directory. So the process that launched the multirun
*watches the run directories* of the spec files (:class:`Watch`): a
``results.json`` that is new, or other than it was when the sweep began (a stale
run is trained again and rewrites it), is a run just finished. Nothing in the
workers changes, and the same watch works for every launcher.

The time left is the sweep's cost model (:attr:`.sweep.PopulationPlan.cost`, in
seconds at the paper's 1,500 episodes, scaled to the runs' episodes): the jobs
run side by side, each its populations one after another, so what is left is the
largest job's cost of its unfinished populations, less the time its current one
has run. Once populations have finished, the estimate is scaled by what they
took against what the model said.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..provenance import code_hash
from ..runfiles import RESULTS
from .sweep import PopulationPlan


@dataclass(frozen=True)
class Member:
    """One run of a population, as its spec file lists it."""

    model: str
    speed_ratio: float
    seed: int
    run_dir: Path

    @property
    def results(self) -> Path:
        return self.run_dir / RESULTS


@dataclass
class Job:
    """One process of the multirun: its populations, trained one after another."""

    populations: list[tuple[str, float, list[Member]]]  # (name, estimated seconds, members)
    done: int = 0  # populations finished
    since: float = 0.0  # when the current population began (the watch's clock)


def read_jobs(specs) -> list[Job]:
    """The jobs of the spec files (:func:`.sweep.write_specs`), each population with its cost estimate."""
    jobs = []
    for spec in specs:
        pops = []
        for pop in json.loads(Path(spec).read_text())["populations"]:
            cfgs = pop["members"]
            if pop.get("kind") in ("imitation", "selfplay"):  # a run named by its folder: <runs>/<row>/eta<η>/seed<s>
                members = [Member(Path(c["run_dir"]).parts[-3], float(c["env"]["speed_ratio"]), int(c["seed"]),
                                  Path(c["run_dir"])) for c in cfgs]
            if pop.get("kind") == "selfplay":
                from .selfplay_preset import SelfPlayPlan

                plan = SelfPlayPlan.of(pop["name"], [(m.model, m.speed_ratio, m.seed) for m in members], cfgs)
            elif pop.get("kind") == "imitation":
                plan = PopulationPlan(pop["name"], cfgs[0]["imitation"]["method"],
                                      [(m.model, m.speed_ratio, m.seed) for m in members], kind="imitation",
                                      recipe=pop.get("recipe", "imitation"))
            else:
                members = [Member(c["model"]["name"], float(c["env"]["speed_ratio"]), int(c["seed"]),
                                  Path(c["run_dir"])) for c in cfgs]
                plan = PopulationPlan(pop["name"], cfgs[0]["model"]["algorithm"],
                                      [(m.model, m.speed_ratio, m.seed) for m in members],
                                      max(c["budget"]["train_episodes"] for c in cfgs))
            pops.append((pop["name"], plan.cost, members))
        jobs.append(Job(pops))
    return jobs


def duration(seconds: float) -> str:
    """``45 s``, ``3 min 05 s``, ``2 h 07 min``."""
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def run_line(member: Member, results: dict) -> str:
    """One finished run: its model, η, seed, escape rate, fraction of the oracle and wall time
    (a self-play run's: both sides' exploitability and NashConv, in escape points)."""
    if results.get("kind") == "selfplay":
        e = results["exploitability"]
        points = lambda x: "—" if x is None else f"{x:+.2f}"  # noqa: E731
        return (f"finished {member.model} η={member.speed_ratio:g} seed {member.seed}: NashConv {points(e['nash_conv'])} "
                f"= dog {points(e['dog'])} + sheep {points(e['sheep'])} escape points, "
                f"{duration(results.get('wall_seconds', 0.0))}")
    g = results.get("grade") or results  # an imitation run's results hold its grade's keys, and its times
    seconds = results.get("train_wall_seconds", 0.0) + results.get("grade_wall_seconds", 0.0)
    escape = "—" if g.get("escape_rate") is None else f"{g['escape_rate']:.4f}"
    fraction = "—" if g.get("fraction_of_oracle") is None else f"{g['fraction_of_oracle']:.1%}"
    return (f"finished {member.model} η={member.speed_ratio:g} seed {member.seed}: escape {escape}, "
            f"{fraction} of the oracle, {duration(results.get('wall_seconds', seconds))}")


def _signature(path: Path):
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return st.st_mtime_ns, st.st_size, st.st_ino


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # not there, or (on a filesystem without atomic renames) not whole yet


@dataclass
class Watch:
    """The runs of a multirun's spec files, watched for their ``results.json``.

    A run already finished by the current training code when the watch begins
    counts as done (the trainer skips it); any other is done when its
    ``results.json`` appears or changes. :meth:`poll` returns the lines to print."""

    jobs: list[Job]
    clock: object = time.monotonic
    start: float = field(init=False)
    done: set = field(init=False, default_factory=set)
    scale: list = field(init=False, default_factory=lambda: [0.0, 0.0])  # seconds taken, seconds estimated

    def __post_init__(self):
        self.start = self.clock()
        self.members = [m for job in self.jobs for _, _, ms in job.populations for m in ms]
        self.seen = {m: _signature(m.results) for m in self.members}
        training = code_hash("training")
        for m in self.members:
            saved = _read(m.results) if self.seen[m] else None
            if saved and saved.get("provenance", {}).get("code_hash", {}).get("training") == training:
                self.done.add(m)
        for job in self.jobs:
            job.since = self.start
            self._advance(job, self.start, timed=False)

    @property
    def total(self) -> int:
        return len(self.members)

    @property
    def populations(self) -> tuple[int, int]:
        """Populations finished, and in all."""
        return sum(j.done for j in self.jobs), sum(len(j.populations) for j in self.jobs)

    def _advance(self, job: Job, now: float, timed: bool = True) -> list[str]:
        """Move a job past its populations whose members are all done (timing those it trained);
        returns a line for each population it trained to its end."""
        lines = []
        while job.done < len(job.populations) and all(m in self.done for m in job.populations[job.done][2]):
            if timed:
                self.scale[0] += now - job.since
                self.scale[1] += job.populations[job.done][1]
                name, _, members = job.populations[job.done]
                lines.append(f"population {name} finished: {len(members)} run(s) in {duration(now - job.since)}")
            job.done, job.since = job.done + 1, now
        return lines

    def poll(self) -> list[str]:
        """A line per run finished since the last poll, then the overall line if any did."""
        now, lines = self.clock(), []
        for m in self.members:
            sig = _signature(m.results)
            if sig is None or sig == self.seen[m]:
                continue
            results = _read(m.results)
            if results is None:
                continue
            self.seen[m] = sig
            self.done.add(m)
            lines.append(run_line(m, results))
        if lines:
            for job in self.jobs:
                lines += self._advance(job, now)
            lines.append(self.overall(now))
        return lines

    def left(self, now: float) -> float:
        """Seconds left, estimated: the slowest job's unfinished populations (see the module's docstring)."""
        factor = self.scale[0] / self.scale[1] if self.scale[1] > 0 else 1.0
        jobs = []
        for job in self.jobs:
            rest = [factor * cost for _, cost, _ in job.populations[job.done:]]
            if rest:
                rest[0] = max(rest[0] - (now - job.since), 0.0)
            jobs.append(sum(rest))
        return max(jobs, default=0.0)

    def overall(self, now: float | None = None) -> str:
        now = self.clock() if now is None else now
        left = self.left(now)
        tail = "" if len(self.done) == self.total else f", about {duration(left)} left (the sweep's cost model)"
        return f"{len(self.done)}/{self.total} runs done, {duration(now - self.start)} elapsed{tail}"


class Printer:
    """Where the lines go: a tqdm bar across populations on a terminal (the lines written
    above it), else plain lines on stdout."""

    def __init__(self, watch: Watch, bar: bool | None = None):
        self.watch = watch
        self.bar = None
        if sys.stderr.isatty() if bar is None else bar:
            from tqdm import tqdm

            done, total = watch.populations
            self.bar = tqdm(total=total, initial=done, unit="population", desc="populations", dynamic_ncols=True)

    def write(self, line: str) -> None:
        if self.bar is None:
            print(line, flush=True)
        else:
            self.bar.write(line)

    def update(self) -> None:
        """Poll the watch and print what it found."""
        for line in self.watch.poll():
            self.write(line)
        if self.bar is not None:
            self.bar.n = self.watch.populations[0]
            self.bar.set_postfix_str(f"{len(self.watch.done)}/{self.watch.total} runs", refresh=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
