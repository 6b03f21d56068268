"""Training curves of a run directory (the paper's Fig. 4): evaluation success and intervention
steps per episode against env steps, with the step where intervention termination fired; and,
for a run that logged them, where in each episode the interventions acted. Several runs (seeds,
or one setting changed) overlay on shared axes, one colour each."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any


def read_rows(path: str | Path) -> list[dict[str, str]]:
    """The rows of a run's CSV log (``episodes.csv``, ``evaluations.csv``, ...) as written;
    empty while the file does not exist yet."""
    path = Path(path)
    if not path.is_file():
        return []
    try:
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a CSV table (it is not text): pass a run directory "
                         f"or a table `autoserl` wrote") from None


def read_run_config(run_dir: str | Path) -> dict:
    """A run's ``run_config.json`` (every setting it ran with); empty when there is none."""
    path = Path(run_dir) / "run_config.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc.msg}, line {exc.lineno}): the run's "
                         f"settings cannot be read; restore the file (`autoserl train` writes it "
                         f"at the start of a run) or start a new --run-dir") from None


def run_settings(config: dict) -> dict[str, Any]:
    """A run config's settings under dotted keys (:func:`flatten_config`). An intervention
    setting added to the library after the run was written reads as its default, which is
    what that run ran with: runs from before and after the addition still count as one cell.
    So does the ``physics`` of a config written before configs recorded it
    (:func:`autoserl.tasks.run_physics`: what the task ran with then), where the task's
    provider is installed to say."""
    from autoserl import tasks
    from autoserl.intervention.config import InterventionConfig  # the package imports gymnasium

    interventions = config.get("interventions")
    if isinstance(interventions, dict):
        config = {**config, "interventions": {**InterventionConfig().to_dict(), **interventions}}
    if "physics" not in config and config.get("task"):
        try:  # a robot run's cell is the real one: None, as make_run_config writes it
            config = {**config,
                      "physics": None if config.get("robot") else tasks.run_physics(config)}
        except ValueError:  # a task no installed provider knows: its physics stay unknown
            pass
    return flatten_config(config)


def flatten_config(config: dict, prefix: str = "") -> dict[str, Any]:
    """A run config's leaves under dotted keys (``interventions.l_term``); an empty section
    (``env_options: {}``) is a leaf of its own."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flat.update(flatten_config(value, name + "."))
        else:
            flat[name] = value
    return flat


def termination_index(episodes: list[dict[str, str]]) -> int | None:
    """Index in ``episodes`` of the episode that fired intervention termination, or ``None``.

    An episode's row says whether interventions were still on after it, so the first row logged
    with them off is the one that fired it."""
    return next((i for i, r in enumerate(episodes) if r["interventions_active"] == "0"), None)


def evaluation_points(evals: list[dict[str, str]]) -> list[tuple[int, float, str]]:
    """``(step, success %, "k/N")`` per evaluation row. Curve points screened at 20 episodes and
    a final 50 share one axis only as rates: 1/20 is 5 %, not 1 of 50."""
    points = []
    for row in evals:
        k, n = int(row["successes"]), int(row["episodes"])
        points.append((int(row["step"]), 100.0 * k / max(1, n), f"{k}/{n}"))
    return points


def plot_run(run_dir: str | Path, out: str | Path) -> Path:
    """Write ``out`` (PNG) from ``run_dir``'s ``evaluations.csv`` and ``episodes.csv``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    episodes = read_rows(run_dir / "episodes.csv")
    evals = read_rows(run_dir / "evaluations.csv")
    if not episodes:
        raise ValueError(f"{run_dir} has no episodes.csv rows yet: is it a training run directory?")
    config = read_run_config(run_dir)
    title = f"{config.get('task', run_dir.name)} — {config.get('method', '')}".strip(" —")
    segments = read_rows(run_dir / "interventions.csv")
    panels = 3 if segments else 2
    fig, axes = plt.subplots(panels, 1, figsize=(7, 3 * panels),
                             gridspec_kw={"height_ratios": [1, 1, 1.2][:panels]})
    ax1, ax2 = axes[0], axes[1]
    ax2.sharex(ax1)  # both against env steps; the third panel's x is the step in an episode
    ax1.tick_params(labelbottom=False)
    if evals:
        points = evaluation_points(evals)
        ax1.plot([p[0] for p in points], [p[1] for p in points], "o-", c="tab:blue")
        ax1.set_ylim(-3, 108)
        policy = config.get("train", {}).get("eval_policy", "deterministic")
        ax1.set_ylabel(f"evaluation success (%)\n{policy} policy")
    ax1.set_title(title)
    ax1.grid(alpha=0.3)
    steps = [int(r["step"]) for r in episodes]
    ax2.plot(steps, [int(r["intervention_steps"]) for r in episodes], ".-", c="tab:orange",
             label="intervention steps per episode")
    ax2.scatter([s for s, r in zip(steps, episodes) if r["success"] == "1"],
                [0] * sum(r["success"] == "1" for r in episodes), marker="|", c="tab:green",
                label="successful training episode")
    fired = termination_index(episodes)
    if fired is not None and config.get("method") == "autoserl":
        for ax in (ax1, ax2):
            ax.axvline(steps[fired], c="grey", ls="--", lw=1)
        ax2.text(steps[fired], ax2.get_ylim()[1] * 0.9, " termination", color="grey")
    ax2.set_xlabel("env steps")
    ax2.set_ylabel("steps")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    if segments:
        plot_segments(axes[2], episodes, segments, termination=config.get("method") == "autoserl")
    fig.tight_layout()
    if evals:  # after the layout: the labels are placed by their size on the page
        label_evaluations(ax1, points)
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def label_evaluations(ax, points: list[tuple[int, float, str]],
                      marker_size: float | None = None) -> None:
    """Write each point's ``k/N`` above it, or below it, or further below where that would
    cover a label already written or another point's marker, or leave the axes: the last
    evaluation of a run often follows a periodic one by a few hundred steps. ``marker_size``
    (points) is the curve's; matplotlib's default when None."""
    import matplotlib
    from matplotlib.transforms import Bbox

    renderer = ax.figure.canvas.get_renderer()
    top = ax.get_window_extent(renderer).y1
    half = (marker_size or matplotlib.rcParams["lines.markersize"]) / 2 * ax.figure.dpi / 72
    markers = [Bbox.from_bounds(x - half, y - half, 2 * half, 2 * half)
               for x, y in ax.transData.transform([(p[0], p[1]) for p in points])]
    placed = []
    for step, rate, label in points:
        for offset, va in (((0, 6), "bottom"), ((0, -8), "top"), ((0, -18), "top")):
            text = ax.annotate(label, (step, rate), textcoords="offset points", xytext=offset,
                               ha="center", va=va, fontsize=7)
            box = text.get_window_extent(renderer)
            if box.y1 <= top and not any(box.overlaps(other) for other in placed + markers):
                break
            text.remove()
        else:  # no free place: the first one, overlapping, rather than no label
            text = ax.annotate(label, (step, rate), textcoords="offset points", xytext=(0, 6),
                               ha="center", va="bottom", fontsize=7)
            box = text.get_window_extent(renderer)
        placed.append(box)


SEGMENT_COLOURS = {"window": "tab:orange", "recovery": "tab:red", "human": "tab:purple"}


def plot_segments(ax, episodes: list[dict[str, str]], segments: list[dict[str, str]],
                  termination: bool = True) -> None:
    """One row per training episode, its steps along x: a bar wherever an intervention acted
    (``interventions.csv``), a tick where the episode ended in success, and with
    ``termination`` a line below the first episode played after intervention termination."""
    from matplotlib.ticker import MaxNLocator

    seen: set[str] = set()
    for row in segments:
        kind = row["kind"]
        ax.barh(int(row["episode"]), int(row["steps"]), left=int(row["start"]), height=0.8,
                color=SEGMENT_COLOURS.get(kind, "tab:grey"),
                label=None if kind in seen else kind)
        seen.add(kind)
    ends = [(int(r["episode"]), int(r["length"])) for r in episodes if r["success"] == "1"]
    if ends:
        ax.scatter([e[1] for e in ends], [e[0] for e in ends], marker="|", c="tab:green",
                   s=30, label="success")
    fired = termination_index(episodes)
    if fired is not None and termination:
        line = int(episodes[fired]["episode"]) + 0.5
        ax.axhline(line, c="grey", ls="--", lw=1)
        # x in axes fraction: the bars, not the longest episode, set the x-limits
        ax.text(0.99, line, "termination", color="grey", va="bottom", ha="right",
                transform=ax.get_yaxis_transform())
    ax.set_ylim(0.4, max(int(r["episode"]) for r in episodes) + 0.6)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("step in the episode")
    ax.set_ylabel("training episode")
    ax.set_title("where the interventions acted", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)


def plot_runs(run_dirs: list[str | Path], out: str | Path, labels: list[str] | None = None,
              budget: int | None = None) -> Path:
    """Write ``out`` (PNG): several runs' evaluation success and intervention steps per episode
    on shared axes, one colour per run, each run's termination a dashed line in its colour, and
    ``budget`` (env steps) a grey line. For runs that differ in one setting or one seed, where
    side-by-side single-run figures make the eye do the subtraction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = overlay_figure(run_dirs, labels, budget)
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def check_budget(budget: int | None) -> None:
    """Raise a ``ValueError`` for a ``--budget`` that is not a positive number of env steps."""
    if budget is not None and budget <= 0:
        raise ValueError(f"budget must be a positive number of env steps, got {budget}")


def overlay_figure(run_dirs: list[str | Path], labels: list[str] | None = None,
                   budget: int | None = None):
    """The figure :func:`plot_runs` writes (a matplotlib ``Figure``, two axes)."""
    import matplotlib.pyplot as plt

    check_budget(budget)
    run_dirs = [Path(d) for d in run_dirs]
    labels = list(labels) if labels else [d.name for d in run_dirs]
    if len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} run directories: give one "
                         "--label per run directory, in the same order, or none")
    runs = [read_rows(d / "episodes.csv") for d in run_dirs]
    for run_dir, episodes in zip(run_dirs, runs):
        if not episodes:
            raise ValueError(f"{run_dir} has no episodes.csv rows yet: is it a training run "
                             "directory?")
    configs = [read_run_config(d) for d in run_dirs]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, (run_dir, label, episodes, config) in enumerate(zip(run_dirs, labels, runs, configs)):
        colour = f"C{i % 10}"
        steps = [int(r["step"]) for r in episodes]
        fired = termination_index(episodes)
        if config.get("method") == "autoserl" and fired is None:
            label = f"{label} (no termination)"
        elif config.get("method") == "autoserl":
            label = f"{label} (termination at step {steps[fired]:,})"
            for ax in (ax1, ax2):
                ax.axvline(steps[fired], c=colour, ls="--", lw=1)
        points = evaluation_points(read_rows(run_dir / "evaluations.csv"))
        ax1.plot([p[0] for p in points], [p[1] for p in points], "o-", c=colour, ms=4,
                 label=label)
        ax2.plot(steps, [int(r["intervention_steps"]) for r in episodes], ".-", c=colour,
                 ms=3, lw=1)
    if budget is not None:
        for ax in (ax1, ax2):
            ax.axvline(budget, c="grey", lw=1.5, alpha=0.6)
        ax1.text(budget, 2, f" budget {budget:,}", color="grey", fontsize=8)
    ax1.set_ylim(-3, 108)
    ax1.set_ylabel("evaluation success (%)")
    ax1.legend(fontsize=8, loc="upper left")
    ax1.grid(alpha=0.3)
    ax2.set_xlabel("env steps")
    ax2.set_ylabel("intervention steps\nper training episode")
    ax2.grid(alpha=0.3)
    tasks = sorted({config.get("task", "?") for config in configs})
    ax1.set_title(", ".join(tasks))
    fig.tight_layout()
    return fig
