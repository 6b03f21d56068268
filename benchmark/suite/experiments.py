"""The experiment suite as data (``benchmark/experiments.toml``) → the runs it needs.

An :class:`Experiment` is tasks × methods × seeds at a budget; each cell is a :class:`RunSpec`,
identified by the settings that determine its result (:attr:`RunSpec.key`), so a run several
experiments share — AutoSERL on plug insertion at seed 40 and 8 minutes is in Tables 1–3, the
ablation and the robustness study — is run once.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["EXPERIMENTS_FILE", "Experiment", "RunSpec", "Suite", "load_suite", "task_family"]

EXPERIMENTS_FILE = Path(__file__).resolve().parent.parent / "experiments.toml"
STEPS_PER_MINUTE = 600  # 10 Hz
KINDS = ("rl", "bc", "miles")
FAMILIES = {"plug_insertion": "insertion", "usb_insertion": "insertion",
            "kinematic_insertion": "insertion", "tape_hanging": "hanging",
            "hanger_hanging": "hanging", "spoon_hanging": "hanging",
            "drawer_opening": "drawer"}


def task_family(task: str) -> str:
    if task not in FAMILIES:
        raise ValueError(f"task {task!r} has no family (insertion, hanging, drawer) in "
                         f"benchmark.suite.experiments.FAMILIES; add it there")
    return FAMILIES[task]


@dataclass(frozen=True)
class RunSpec:
    """One training run: what it trains, how, and for how long.

    ``settings`` holds everything else that changes the result (train / SAC / intervention
    overrides, env options, the simulated human); ``method`` is the name in the experiments
    file, which two identical runs may not share (``th1-0.005`` is ``autoserl``)."""

    task: str
    kind: str
    trainer_method: str
    num_demos: int
    seed: int
    steps: int
    settings: dict = field(default_factory=dict)
    method: str = ""

    @property
    def key(self) -> str:
        identity = {"task": self.task, "kind": self.kind, "method": self.trainer_method,
                    "num_demos": self.num_demos, "seed": self.seed, "steps": self.steps,
                    "settings": self.settings}
        blob = json.dumps(identity, sort_keys=True, separators=(",", ":"))
        return hashlib.sha1(blob.encode()).hexdigest()[:12]

    @property
    def name(self) -> str:
        return f"{self.task}/{self.method or self.trainer_method}/seed{self.seed}"

    def to_dict(self) -> dict:
        return {"task": self.task, "kind": self.kind, "trainer_method": self.trainer_method,
                "num_demos": self.num_demos, "seed": self.seed, "steps": self.steps,
                "settings": self.settings, "method": self.method}

    @classmethod
    def from_dict(cls, d: dict) -> "RunSpec":
        return cls(**d)


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    paper: str
    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    budgets: dict[str, int]  # env steps per task
    runs: tuple[tuple[str, str, int, RunSpec], ...]  # (task, method, seed, spec)


@dataclass(frozen=True)
class Suite:
    experiments: dict[str, Experiment]
    quick: bool

    def select(self, names: list[str]) -> list[Experiment]:
        if names == ["all"]:
            return list(self.experiments.values())
        unknown = [n for n in names if n not in self.experiments]
        if unknown:
            raise ValueError(f"unknown experiment(s) {unknown}; the suite has "
                             f"{', '.join(self.experiments)} (or 'all')")
        return [self.experiments[n] for n in names]

    def runs(self, experiments: list[Experiment]) -> list[RunSpec]:
        """The distinct runs the experiments need, in a stable order."""
        seen: dict[str, RunSpec] = {}
        for exp in experiments:
            for _, _, _, spec in exp.runs:
                seen.setdefault(spec.key, spec)
        return list(seen.values())


def _fail(where: str, message: str):
    raise ValueError(f"{EXPERIMENTS_FILE.name}: {where}: {message}")


def _method_spec(name: str, m: dict, task: str, seed: int, steps: int, defaults: dict,
                 quick: dict | None) -> RunSpec:
    kind = m.get("kind", "rl")
    if kind not in KINDS:
        _fail(f"methods.{name}", f"kind must be one of {KINDS}, got {kind!r}")
    demos = m.get("num_demos", 1)
    if isinstance(demos, dict):
        family = task_family(task)
        if family not in demos:
            _fail(f"methods.{name}.num_demos", f"no count for the {family} family of {task}")
        demos = demos[family]
    train = {"eval_every": defaults.get("eval_every", 1000),
             "eval_episodes": defaults.get("eval_episodes", 50),
             "eval_screen": defaults.get("eval_screen", 0),
             "updates_per_step": defaults.get("updates_per_step", 1),
             "learner_threads": defaults.get("learner_threads", 1),
             **({"eval_policy": defaults["eval_policy"]} if "eval_policy" in defaults else {}),
             **m.get("train", {})}
    sac: dict[str, Any] = dict(m.get("sac", {}))
    if quick is not None:
        train.update({k: quick[k] for k in ("learning_starts", "eval_every", "eval_episodes",
                                             "eval_screen") if k in quick})
        if "batch_size" in quick:
            sac["batch_size"] = quick["batch_size"]
    env_options = {**(quick or {}).get("env_options", {}), **m.get("env_options", {})}
    interventions = dict(m.get("interventions", {}))
    if m.get("method") == "autoserl":  # resolved, so `th1-0.005` is the same run as `autoserl`
        from dataclasses import asdict

        from autoserl.intervention import InterventionConfig

        try:
            interventions = asdict(InterventionConfig(**interventions))
        except TypeError as exc:
            _fail(f"methods.{name}.interventions", str(exc))
    settings = {"train": train, "sac": sac, "interventions": interventions,
                "env_options": env_options, "human": bool(m.get("human"))}
    return RunSpec(task=task, kind=kind, trainer_method=m.get("method", "serl"),
                   num_demos=int(demos), seed=int(seed), steps=int(steps), settings=settings,
                   method=name)


def load_suite(path: str | Path = EXPERIMENTS_FILE, quick: bool = False) -> Suite:
    """Read and check the experiments file; ``quick`` applies its ``[quick]`` table."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"cannot read the experiments file {path}: {exc}") from exc
    defaults = data.get("defaults", {})
    quick_table = data.get("quick", {}) if quick else None
    methods = data.get("methods", {})
    experiments: dict[str, Experiment] = {}
    for name, e in data.get("experiments", {}).items():
        missing = [m for m in e.get("methods", []) if m not in methods]
        if missing:
            _fail(f"experiments.{name}", f"methods {missing} are not defined under [methods]")
        tasks = tuple(e["tasks"])
        seeds = tuple(quick_table.get("seeds", defaults.get("seeds", [40])) if quick_table
                      else e.get("seeds", defaults.get("seeds", [40])))
        budgets = {}
        for task in tasks:
            if quick_table and "budget_steps" in quick_table:
                budgets[task] = int(quick_table["budget_steps"])
            elif task in e.get("budget_steps", {}):
                budgets[task] = int(e["budget_steps"][task])
            elif task in e.get("budget_minutes", {}):
                budgets[task] = int(round(e["budget_minutes"][task] * STEPS_PER_MINUTE))
            else:
                _fail(f"experiments.{name}", f"no budget for task {task}")
        runs = tuple((task, method, seed,
                      _method_spec(method, methods[method], task, seed, budgets[task], defaults,
                                   quick_table))
                     for task in tasks for method in e["methods"] for seed in seeds)
        experiments[name] = Experiment(name, e.get("title", name), e.get("paper", ""), tasks,
                                       tuple(e["methods"]), seeds, budgets, runs)
    if not experiments:
        _fail("experiments", "the file defines no experiment")
    return Suite(experiments, quick)
