"""Figures compose: each ``fig_*`` draws into a caller's axes, and no legend covers plotted data
(``dampc_drake/plotting.py``). Synthetic logs (``tests/fake_sim.py``); rendered with the Agg canvas
object, so no backend is chosen."""
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dampc_drake import plotting
from dampc_drake.builtin_scenarios import SCENARIO2, SCENARIO3
from fake_sim import fake_simulate

CONTROLLERS = ("vanilla-mpc", "l1-nmpc", "da-mpc")


def _logs(scenario):
    return {c: fake_simulate(scenario, c, lambda t: None) for c in CONTROLLERS}


@pytest.fixture(scope="module")
def s3():
    sc = SCENARIO3.with_duration(6.0)
    return sc, _logs(sc)


def test_figure_draws_into_the_callers_ax(s3):
    sc, logs = s3
    fig = Figure(figsize=(8, 3))
    left, right = fig.subplots(1, 2)
    out = plotting.fig_total_thrust(sc, logs, ax=right)
    assert out is fig, "drawing into a given ax returns that ax's figure, not a new one"
    assert len(right.get_lines()) == len(CONTROLLERS) and not left.get_lines()
    assert right.get_legend() is not None and fig._suptitle is None
    ys = np.concatenate([ln.get_ydata() for ln in right.get_lines()])
    np.testing.assert_allclose(ys, np.sum(logs["da-mpc"]["u"], axis=1)[0], rtol=1e-12)  # hover thrust


def test_multi_panel_figure_draws_into_the_callers_axes(s3):
    sc, logs = s3
    fig = Figure(figsize=(10, 8))
    axes = fig.subplots(2, 2).ravel()
    assert plotting.fig_tracking(sc, logs, axes=axes) is fig
    assert len(fig.axes) == 4, "no axes added to the caller's figure"
    # x, y, z panels: desired + one line per controller; top view likewise
    assert [len(a.get_lines()) for a in axes] == [1 + len(CONTROLLERS)] * 4
    np.testing.assert_array_equal(axes[2].get_lines()[0].get_ydata(), logs["da-mpc"]["p_ref"][:, 2])
    with pytest.raises(ValueError, match="axes: this figure draws 4 panels, got 3"):
        plotting.fig_tracking(sc, logs, axes=axes[:3])
    with pytest.raises(ValueError, match="ax: a 3-D axes"):
        plotting.fig_scene_3d(sc, logs, ax=axes[0])


def test_own_figure_unchanged_by_composition(s3):
    """Without ax/axes the functions still make their own figure, with its title."""
    sc, logs = s3
    fig = plotting.fig_position_xz(sc, logs)
    assert isinstance(fig, Figure) and len(fig.axes) == len(CONTROLLERS) and fig._suptitle is not None


def _inside(box, xy):
    return (xy[:, 0] >= box.x0) & (xy[:, 0] <= box.x1) & (xy[:, 1] >= box.y0) & (xy[:, 1] <= box.y1)


def _points_under_legends(fig) -> list:
    """(legend owner, line label, n) for every plotted point drawn inside a legend's box."""
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    legends = [(a, a.get_legend()) for a in fig.axes if a.get_legend() is not None]
    hits = []
    for owner, leg in legends:
        box = leg.get_window_extent(r)
        for a in fig.axes:
            if a.name == "3d":
                continue
            for ln in a.get_lines():
                xy = ln.get_transform().transform(np.column_stack([ln.get_xdata(), ln.get_ydata()]).astype(float))
                xy = xy[np.all(np.isfinite(xy), axis=1)]
                shown = _inside(a.bbox, xy) if ln.get_clip_on() else np.ones(len(xy), bool)
                n = int(np.sum(_inside(box, xy) & shown))
                if n:
                    hits.append((owner.get_title() or owner.get_ylabel(), ln.get_label(), n))
    return hits


@pytest.mark.parametrize("scenario", [SCENARIO2, SCENARIO3], ids=["scenario2", "scenario3"])
def test_no_legend_covers_plotted_data(scenario):
    sc = scenario.with_duration(min(scenario.duration, 12.0))
    logs = _logs(sc)
    checked = 0
    for fn in plotting.STEMS:
        if fn in (plotting.fig_xz_tube, plotting.fig_scene_3d) and not sc.obstacles:
            continue
        fig = fn(sc, logs)
        if fig is None:
            continue
        checked += 1
        assert _points_under_legends(fig) == [], f"{fn.__name__}: a legend covers data"
    assert checked >= 5


def test_the_check_sees_a_legend_on_the_data():
    """The check above can fail: a legend placed over a line is caught."""
    fig = Figure()
    ax = fig.subplots()
    ax.plot(np.linspace(0, 1, 50), np.full(50, 0.95), label="trace at the top")
    ax.set_ylim(0, 1)
    ax.legend(loc="upper center")
    assert _points_under_legends(fig), "a legend on top of the trace must be reported"
