"""logs.plot.batch_figure, the Figure of a batch's summary.png: what its bars, curve and legends show."""

from __future__ import annotations

import numpy as np

from logs.plot import TaskCoverage, batch_figure


def test_the_batch_figure_shows_runs_triangle_and_coverage() -> None:
    """12 executed makespans 100..133 s against one planned triangle (95, 110, 130): the histogram counts the 12,
    the curve is 1 at 110 and 0 outside [95, 130] with l, m, u marked; coverage bars are executed/runs and
    inside/runs per task; legends sit outside the axes."""
    executed = [100.0 + 3 * i for i in range(12)]
    coverage = [TaskCoverage("t1 classify", 12, 12, 9), TaskCoverage("t1 attack", 12, 6, 3)]
    fig = batch_figure(executed, [(95.0, 110.0, 130.0)] * 12, coverage, completed=12, total=14)
    ax1, ax2, twin = fig.axes
    fig.canvas.draw()
    bars = list(ax1.patches)
    assert sum(p.get_height() for p in bars) == 12
    assert all(p.get_edgecolor()[:3] == (0.0, 0.0, 0.0) and p.get_linewidth() > 0 for p in bars)
    x, y = twin.lines[0].get_data()
    assert abs(np.interp(110.0, x, y) - 1.0) < 0.01
    assert max(y[x < 95.0]) == 0.0 and max(y[x > 130.0]) == 0.0
    assert [t.get_text() for t in twin.texts] == ["l", "m", "u"] and [t.get_position()[0] for t in twin.texts] == [95.0, 110.0, 130.0]
    heights = [p.get_height() for p in ax2.patches]
    assert heights == [1.0, 0.5, 0.75, 0.25]  # executed bars, then inside-[l, u] bars
    assert [t.get_text() for t in ax2.get_xticklabels()] == ["t1 classify", "t1 attack"]
    assert [t.get_text() for t in ax1.get_legend().get_texts()] == ["executed (12 runs)", "planned triangle"]
    for ax in (ax1, ax2):
        assert not ax.get_legend().get_window_extent().overlaps(ax.get_window_extent()), ax.get_title()
    assert fig.get_suptitle() == "12 of 14 runs completed"


def test_runs_that_planned_differently_show_the_mean_membership() -> None:
    """Two triangles: the curve is the mean of the two memberships (0.5 where only one is 1), without l, m, u."""
    fig = batch_figure([10.0, 20.0], [(0.0, 10.0, 20.0), (10.0, 20.0, 30.0)], [], completed=2, total=2)
    twin = fig.axes[2]
    x, y = twin.lines[0].get_data()
    assert abs(np.interp(10.0, x, y) - 0.5) < 0.01 and abs(np.interp(15.0, x, y) - 0.5) < 0.01
    assert len(twin.texts) == 0 and twin.get_legend() is None
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["executed (2 runs)", "planned triangles (mean of 2)"]
