"""The run curves of :mod:`autoserl.plots` drawn from hand-written CSV rows."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from autoserl.plots import plot_segments  # noqa: E402


def test_termination_label_stays_inside_the_segment_panel():
    # Episodes after termination run to 300 steps with no intervention bars, so the panel's
    # x-limits come from the early episodes' bars and successes (up to step 211 here).
    episodes = [
        {"episode": "1", "length": "211", "success": "1", "interventions_active": "1"},
        {"episode": "2", "length": "122", "success": "1", "interventions_active": "0"},
        {"episode": "3", "length": "300", "success": "0", "interventions_active": "0"},
    ]
    segments = [
        {"episode": "1", "kind": "window", "start": "0", "steps": "40"},
        {"episode": "1", "kind": "recovery", "start": "97", "steps": "35"},
        {"episode": "2", "kind": "window", "start": "100", "steps": "20"},
    ]
    fig, ax = plt.subplots()
    plot_segments(ax, episodes, segments)
    fig.canvas.draw()
    label = next(t for t in ax.texts if t.get_text().strip() == "termination")
    box = label.get_window_extent(fig.canvas.get_renderer())
    axes_box = ax.get_window_extent(fig.canvas.get_renderer())
    assert axes_box.x0 <= box.x0 and box.x1 <= axes_box.x1
    # the line sits between the episode that fired termination and the next one
    assert [line.get_ydata()[0] for line in ax.lines] == [2.5]
    plt.close(fig)
