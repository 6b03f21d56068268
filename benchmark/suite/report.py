"""``autoserl-bench report``: the suite's results as Markdown and as one self-contained HTML page,
each measured table beside the paper's real-robot numbers, every figure a PNG (embedded in the
HTML, linked from the Markdown). Runs without a record yet are shown as "not run".
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.suite.experiments import STEPS_PER_MINUTE, Experiment, Suite
from benchmark.suite.runner import load_record

__all__ = ["PAPER", "write_report"]

# The paper's real-robot numbers (../shared/notes/platform.md), successes of 50 and minutes.
PAPER = {
    "table1": {  # task: (minutes, SERL 20 demos, AutoSERL)
        "usb_insertion": (8, 20, 50), "plug_insertion": (8, 0, 50),
        "hanger_hanging": (33, 0, 50), "tape_hanging": (25, 6, 50),
        "spoon_hanging": (35, 0, 50), "drawer_opening": (45, 0, 50)},
    "table2": {  # task: (AutoSERL minutes to 50/50, HIL-SERL minutes)
        "usb_insertion": (8, 6), "plug_insertion": (8, 8), "hanger_hanging": (33, 48),
        "tape_hanging": (25, 60), "spoon_hanging": (35, 70), "drawer_opening": (45, 45)},
    "table3": {  # task: (AutoSERL, BC, MILES)
        "usb_insertion": (50, 5, 0), "plug_insertion": (50, 2, 33),
        "tape_hanging": (50, 38, 1), "hanger_hanging": (50, 37, 42),
        "spoon_hanging": (50, 0, 2), "drawer_opening": (50, 35, 0)},
}


@dataclass
class Cell:
    records: list[dict]
    expected: int

    def success(self) -> str:
        done = [r for r in self.records if r.get("final_successes") is not None]
        if not done:
            return "not run"
        text = " · ".join(f"{r['final_successes']}/{r['final_episodes']}" for r in done)
        missing = self.expected - len(done)
        return text + (f" (+{missing} not run)" if missing else "")

    def minutes_to_all(self, budget: int) -> str:
        if not self.records:
            return "not run"
        out = []
        for r in self.records:
            steps = r.get("steps_to_all_successes")
            out.append(f"{steps / STEPS_PER_MINUTE:.1f}" if steps is not None
                       else f"> {budget / STEPS_PER_MINUTE:.1f}")
        return " · ".join(out)


def _cells(exp: Experiment, results: Path) -> dict[tuple[str, str], Cell]:
    cells: dict[tuple[str, str], Cell] = {}
    for task, method, _seed, spec in exp.runs:
        cell = cells.setdefault((task, method), Cell([], 0))
        cell.expected += 1
        record = load_record(results, spec)
        if record is not None:
            cell.records.append(record)
    return cells


def _table(header: list[str], rows: list[list[str]]) -> dict:
    return {"header": header, "rows": rows}


# Each paper table: (title suffix, what a measured cell shows, the paper's column names, how
# the paper's numbers print).
_TABLES = {
    "table1": ("", "success", ["paper SERL", "paper AutoSERL"],
               lambda p: [f"{n}/50" for n in p[1:]]),
    "table2": (" (10 Hz-equivalent minutes)", "minutes", ["paper AutoSERL", "paper HIL-SERL"],
               lambda p: [str(n) for n in p]),
    "table3": ("", "success", ["paper AutoSERL", "paper BC", "paper MILES"],
               lambda p: [f"{n}/50" for n in p]),
}


def _tables(suite: Suite, results: Path) -> list[tuple[str, str, dict]]:
    out = []
    for name, (suffix, shows, paper_columns, paper_cells) in _TABLES.items():
        e = suite.experiments.get(name)
        if e is None:
            continue
        cells = _cells(e, results)
        budget_column = ["budget: env steps"] if name == "table1" else []
        rows = []
        for task in e.tasks:
            budget = e.budgets[task]
            measured = [cells[(task, m)].success() if shows == "success"
                        else cells[(task, m)].minutes_to_all(budget) for m in e.methods]
            paper = PAPER[name].get(task)
            rows.append([task]
                        + ([f"{budget} ({budget / STEPS_PER_MINUTE:.1f} min)"] if budget_column
                           else [])
                        + measured
                        + (paper_cells(paper) if paper else ["–"] * len(paper_columns)))
        out.append((name, e.title + suffix, _table(
            ["task"] + budget_column + list(e.methods) + paper_columns, rows)))
    return out


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def _critic_table(suite: Suite, results: Path) -> tuple[str, str, dict] | None:
    """Every RL run's final critic against the returns it got: a critic far above them has
    extrapolated, and its actor climbs that instead of the data (:mod:`autoserl.diagnostics`)."""
    rows = []
    for spec in suite.runs(list(suite.experiments.values())):
        record = load_record(results, spec)
        critic = (record or {}).get("critic")
        if not critic:
            continue
        final = (f"{record['final_successes']}/{record['final_episodes']}"
                 if record.get("final_successes") is not None else "–")
        rows.append([spec.task, spec.method, str(spec.seed), final,
                     f"{_number(critic['q_mean'])} / {_number(critic['return_mean'])}",
                     f"{_number(critic['start_q_mean'])} / "
                     f"{_number(critic['start_return_mean'])}",
                     _number(critic["policy_margin"])])
    if not rows:
        return None
    return ("critic", "The critic against the returns each run got (final checkpoint)", _table(
        ["task", "method", "seed", "final success", "replay: mean Q / discounted return",
         "episode starts: Q(s0, pi) / return", "actor's margin Q(s, pi) - Q(s, a)"], rows))


def _figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _curves_figure(exp: Experiment, results: Path, what: str) -> bytes | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = _cells(exp, results)
    tasks = [t for t in exp.tasks if any(cells[(t, m)].records for m in exp.methods)]
    if not tasks:
        return None
    cols = min(3, len(tasks))
    rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat[len(tasks):]:
        ax.set_visible(False)
    for ax, task in zip(axes.flat, tasks):
        for i, method in enumerate(exp.methods):
            for j, r in enumerate(cells[(task, method)].records):
                if what == "success":
                    pts = [(e["step"], e["successes"] / e["episodes"]) for e in r["evaluations"]]
                else:
                    pts = [(e["step"], e["intervention_steps"]) for e in r["episode_curve"]]
                if not pts:
                    continue
                x, y = np.array(pts).T
                ax.plot(x / STEPS_PER_MINUTE, y, color=f"C{i}", alpha=0.9 if j == 0 else 0.5,
                        marker="o" if len(x) < 3 else None, label=method if j == 0 else None)
        ax.set_title(task)
        ax.set_xlim(left=0)
        if what == "success":
            ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("10 Hz-equivalent minutes (600 env steps)")
        ax.set_ylabel("evaluation success" if what == "success" else "intervention steps / ep")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    what_title = ("evaluation success" if what == "success"
                  else "intervention steps per training episode")
    fig.suptitle(f"{exp.title}: {what_title}" + (f" ({exp.paper})" if exp.paper else ""),
                 fontsize=10)
    fig.tight_layout()
    return _figure_png(fig)


def _trajectory_figure(suite: Suite, results: Path) -> bytes | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for exp in suite.experiments.values():
        for task, method, _seed, spec in exp.runs:
            if method != "autoserl":
                continue
            record = load_record(results, spec)
            if record and record.get("trajectory"):
                demo = np.asarray(record["demo_positions"])
                policy = np.asarray(record["trajectory"])
                fig = plt.figure(figsize=(5, 4.2))
                ax = fig.add_subplot(projection="3d")
                ax.plot(*demo.T, color="C1", marker=".", label="demonstration")
                ax.plot(*policy.T, color="C0", label="learned policy (evaluation)")
                ax.set_xlabel("x (m)")
                ax.set_ylabel("y (m)")
                ax.set_zlabel("z (m)")
                ax.legend(fontsize=7)
                ax.set_title(f"{task}: demonstration vs policy (paper Fig. 5d)", fontsize=9)
                return _figure_png(fig)
    return None


def _figures(suite: Suite, results: Path) -> list[tuple[str, str, bytes]]:
    figs = []
    for name, exp in suite.experiments.items():
        png = _curves_figure(exp, results, "success")
        if png is not None:
            figs.append((f"{name}_success", f"{exp.title}: evaluation success", png))
    if "table1" in suite.experiments:
        png = _curves_figure(suite.experiments["table1"], results, "interventions")
        if png is not None:
            figs.append(("interventions", "Intervention steps per training episode (paper "
                                          "Fig. 4)", png))
    png = _trajectory_figure(suite, results)
    if png is not None:
        figs.append(("trajectory", "Demonstration vs learned policy, 3-D", png))
    return figs


def _run_summary(suite: Suite, results: Path) -> tuple[int, int, float, set[str]]:
    runs = suite.runs(list(suite.experiments.values()))
    records = [r for r in (load_record(results, s) for s in runs) if r is not None]
    return (len(runs), len(records), sum(r["wall_clock_s"] for r in records),
            {r["code_version"] for r in records})


def _markdown(suite, results, tables, figures) -> str:
    total, done, wall, versions = _run_summary(suite, results)
    lines = ["# AutoSERL benchmark report", "",
             f"{done} of {total} runs have results ({wall / 3600:.2f} h of runs); code "
             f"{', '.join(sorted(versions)) or '–'}{' · quick mode' if suite.quick else ''}.",
             "Simulated results in env steps (10 Hz-equivalent minutes = steps / 600), next to "
             "the paper's real-robot numbers. Several values in a cell are seeds.", ""]
    for _name, title, t in tables:
        lines += [f"## {title}", "", "| " + " | ".join(t["header"]) + " |",
                  "|" + "---|" * len(t["header"])]
        lines += ["| " + " | ".join(row) + " |" for row in t["rows"]]
        lines.append("")
    for name, title, _ in figures:
        lines += [f"## {title}", "", f"![{title}]({name}.png)", ""]
    return "\n".join(lines)


def _html(suite, results, tables, figures) -> str:
    total, done, wall, versions = _run_summary(suite, results)
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>AutoSERL benchmark "
             "report</title><style>body{font-family:sans-serif;max-width:1200px;margin:2em auto}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
             "padding:4px 8px;text-align:center}th{background:#eee}img{max-width:100%}"
             "</style></head><body><h1>AutoSERL benchmark report</h1>",
             f"<p id='summary'>{done} of {total} runs have results ({wall / 3600:.2f} h of "
             f"runs); code {html.escape(', '.join(sorted(versions)) or '–')}"
             f"{' · quick mode' if suite.quick else ''}. Simulated results in env steps "
             f"(10 Hz-equivalent minutes = steps / 600), next to the paper's real-robot "
             f"numbers.</p>"]
    for name, title, t in tables:
        parts.append(f"<h2>{html.escape(title)}</h2><table id='{name}'><tr>"
                     + "".join(f"<th>{html.escape(h)}</th>" for h in t["header"]) + "</tr>")
        parts += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                  for row in t["rows"]]
        parts.append("</table>")
    for name, title, png in figures:
        data = base64.b64encode(png).decode()
        parts.append(f"<h2>{html.escape(title)}</h2><img id='fig-{name}' alt='{html.escape(title)}'"
                     f" src='data:image/png;base64,{data}'>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(suite: Suite, results: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Write ``report.md`` (+ PNGs) and a self-contained ``report.html`` into ``out_dir``."""
    from autoserl.atomic import atomic_write_text

    results, out = Path(results), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = _tables(suite, results)
    critic = _critic_table(suite, results)
    if critic is not None:
        tables.append(critic)
    figures = _figures(suite, results)
    for name, _, png in figures:
        (out / f"{name}.png").write_bytes(png)
    atomic_write_text(out / "report.md", _markdown(suite, results, tables, figures))
    atomic_write_text(out / "report.html", _html(suite, results, tables, figures))
    return {"markdown": out / "report.md", "html": out / "report.html",
            "tables": [n for n, _, _ in tables], "figures": [n for n, _, _ in figures]}
