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


def write_run(run_dir, method, episodes, evaluations):
    """A run directory with the three files the overlay reads, rows as ``autoserl train``
    writes them (only the columns it reads)."""
    import csv
    import json

    run_dir.mkdir()
    (run_dir / "run_config.json").write_text(json.dumps({"task": "usb_insertion",
                                                          "method": method}))
    for name, rows in (("episodes.csv", episodes), ("evaluations.csv", evaluations)):
        with open(run_dir / name, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


def episode(step, intervention_steps, active):
    return {"step": str(step), "intervention_steps": str(intervention_steps),
            "interventions_active": str(active), "success": "1"}


def test_overlay_draws_each_run_in_its_colour_with_its_termination(tmp_path):
    from autoserl.plots import overlay_figure, plot_runs

    write_run(tmp_path / "a", "autoserl",
              [episode(300, 120, 1), episode(480, 30, 0), episode(780, 0, 0)],
              [{"step": "500", "successes": "10", "episodes": "50"},
               {"step": "800", "successes": "50", "episodes": "50"}])
    write_run(tmp_path / "b", "autoserl", [episode(300, 90, 1), episode(600, 12, 1)],
              [{"step": "600", "successes": "5", "episodes": "20"}])
    write_run(tmp_path / "c", "serl", [episode(300, 0, 0)],
              [{"step": "300", "successes": "0", "episodes": "50"}])
    fig = overlay_figure([tmp_path / "a", tmp_path / "b", tmp_path / "c"],
                         labels=["l_term 50", "l_term 10", "SERL"], budget=700)
    success, interventions = fig.axes
    curves = [line for line in success.lines if len(line.get_xdata()) and
              not line.get_linestyle() == "--" and line.get_color() != "grey"]
    assert [list(c.get_xdata()) for c in curves] == [[500, 800], [600], [300]]
    assert [list(c.get_ydata()) for c in curves] == [[20.0, 100.0], [25.0], [0.0]]
    assert [t.get_text() for t in success.get_legend().get_texts()] == [
        "l_term 50 (termination at step 480)", "l_term 10 (no termination)", "SERL"]
    dashed = [line for line in success.lines if line.get_linestyle() == "--"]
    # only run a terminated, its line in its curve's colour; the budget line is solid grey
    assert [(line.get_xdata()[0], line.get_color()) for line in dashed] == [(480, "C0")]
    assert [line.get_xdata()[0] for line in success.lines if line.get_color() == "grey"] == [700]
    assert [list(line.get_ydata()) for line in interventions.lines
            if line.get_linestyle() != "--" and line.get_color() != "grey"] == [
        [120, 30, 0], [90, 12], [0]]
    plt.close(fig)
    out = plot_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "overlay.png")
    assert out.read_bytes().startswith(b"\x89PNG")


def test_overlay_names_a_mismatched_label_count_and_an_empty_run(tmp_path):
    import pytest

    from autoserl.plots import overlay_figure

    write_run(tmp_path / "a", "autoserl", [episode(300, 120, 1)],
              [{"step": "300", "successes": "0", "episodes": "50"}])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="2 labels for 1 run directories"):
        overlay_figure([tmp_path / "a"], labels=["x", "y"])
    with pytest.raises(ValueError, match="empty has no episodes.csv rows"):
        overlay_figure([tmp_path / "a", tmp_path / "empty"])
