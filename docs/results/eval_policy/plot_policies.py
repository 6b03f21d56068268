"""Draw ``policies.png``: the same training runs evaluated with the policy's mean action and
with actions drawn from it (``python docs/results/eval_policy/plot_policies.py``)."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
RUNS = {  # task: (the deterministic evaluations' run, the sampled evaluations' run)
    "plug_insertion": ("../updates8_lterm50/plug_seed40_11200", "plug_seed40_sampled"),
    "usb_insertion": ("../updates8_lterm50/usb_seed40_11200", "usb_seed40_sampled"),
}


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def main() -> None:
    replays = rows(HERE / "replays.csv")
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    for ax, (task, (det_run, sampled_run)) in zip(axes, RUNS.items()):
        for run, policy, style in ((det_run, "deterministic", "o-"),
                                   (sampled_run, "sampled", "s-")):
            evals = rows(HERE / run / "evaluations.csv")
            ax.plot([int(e["step"]) for e in evals],
                    [int(e["successes"]) for e in evals], style, label=f"{policy} (in the run)",
                    c="tab:blue" if policy == "deterministic" else "tab:orange")
        for policy, marker in (("deterministic", "o"), ("sampled", "s")):
            mine = [r for r in replays if r["task"] == task and r["method"] == "autoserl"
                    and r["seed"] == "40" and r["policy"] == policy]
            ax.plot([int(r["step"]) for r in mine], [int(r["successes"]) for r in mine], marker,
                    mfc="none", ms=11, mew=1.5,
                    c="tab:blue" if policy == "deterministic" else "tab:orange",
                    label=f"{policy} (checkpoint replayed)")
        ax.axvline(5000, c="grey", ls=":", lw=1)
        ax.set_title(f"{task}, AutoSERL seed 40 (one training run)")
        ax.set_xlabel("env steps")
        ax.set_ylim(-2, 52)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("evaluation successes of 50")
    axes[1].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "policies.png", dpi=110)


if __name__ == "__main__":
    main()
