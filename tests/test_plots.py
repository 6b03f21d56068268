"""The run curves of :mod:`autoserl.plots` drawn from hand-written CSV rows."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from autoserl.plots import label_evaluations, plot_segments  # noqa: E402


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


def test_evaluation_labels_of_close_points_do_not_overlap():
    # a run's last evaluation (step 11,200) a few hundred steps after a periodic one (11,011);
    # and a drop just after a 50/50 (11,027 → 11,200), whose label above would sit on the
    # 50/50's marker
    for points in ([(4800, 96.0, "48/50"), (5027, 92.0, "46/50"), (9000, 100.0, "50/50"),
                    (10097, 100.0, "50/50"), (11011, 100.0, "50/50"), (11200, 100.0, "50/50")],
                   [(9067, 100.0, "50/50"), (10026, 100.0, "50/50"), (11027, 100.0, "50/50"),
                    (11200, 92.0, "46/50")]):
        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot([p[0] for p in points], [p[1] for p in points], "o-", markersize=6)
        ax.set_xlim(0, 11500)
        ax.set_ylim(-3, 108)
        label_evaluations(ax, points, marker_size=6)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        boxes = [t.get_window_extent(renderer) for t in ax.texts]
        assert [t.get_text() for t in ax.texts] == [p[2] for p in points]
        assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
        markers = ax.transData.transform([(p[0], p[1]) for p in points])
        half = 3 * fig.dpi / 72
        assert not any(box.x0 <= x + half and x - half <= box.x1
                       and box.y0 <= y + half and y - half <= box.y1
                       for box in boxes for x, y in markers), "a label covers a marker"
        axes_box = ax.get_window_extent(renderer)
        assert all(axes_box.y0 <= box.y0 and box.y1 <= axes_box.y1 for box in boxes)
        plt.close(fig)
