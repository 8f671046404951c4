"""Figures: one look per controller name, legends outside the data, log axes for wide spans,
labelled events and titles that follow the run."""

import numpy as np
import pytest

import armsim.experiments  # noqa: F401 - gives plots the shipped names
from armsim import plots
from armsim.config import ExperimentConfig
from armsim.experiments.experiment import fault_windows, payload_words
from armsim.faults import SupplySag
from armsim.trajectory import Trajectory
from controllers import codegen, registry


def _key(s):
    return s.color, str(s.ls)


def test_every_name_a_user_can_type_has_its_own_style():
    names = registry.choices() + [f"c:{n}" for n in codegen.EXPORTABLE]
    look = plots.styles(names)
    assert len(names) >= 15
    assert len({_key(s) for s in look.values()}) == len(names)
    shipped = plots.styles(registry.shipped())  # and every shipped one a colour of its own
    assert len({s.color for s in shipped.values()}) == len(shipped) <= len(plots.COLOURS)


def test_a_controller_looks_the_same_in_every_figure():
    a = plots.styles(["ann", "pid", "rl"])
    b = plots.styles(["rl", "ctff-adaptive-tuned", "ann"])
    assert a["ann"] == b["ann"] and a["rl"] == b["rl"]
    assert plots.styles(["c:ann"])["c:ann"].color == a["ann"].color


def test_a_plug_in_gets_a_stable_style_of_its_own():
    shipped = plots.styles(registry.shipped())
    mine = plots.styles(["my-pdg", *registry.shipped()])["my-pdg"]
    assert _key(mine) not in {_key(s) for s in shipped.values()}
    assert plots.styles(["my-pdg"])["my-pdg"] == mine
    two = plots.styles(["a.py:X", "b.py:Y", "a.py:X (2)"])
    assert len({_key(s) for s in two.values()}) == 3


def test_log_axis_only_when_the_values_span_more_than_two_decades():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    assert plots.log_if_wide(ax, [1e-8, 3e-6, 1e-4]) and ax.get_yscale() == "log"
    fig2, ax2 = plt.subplots()
    assert not plots.log_if_wide(ax2, [1.0, 20.0, 90.0, np.nan, 0.0])
    assert ax2.get_yscale() == "linear"
    fig3, ax3 = plt.subplots()  # zeros kept in sight: linear below the smallest value
    assert plots.log_if_wide(ax3, [0.0, 1e-2, 15.0]) and ax3.get_yscale() == "symlog"
    for f in (fig, fig2, fig3):
        plt.close(f)


def _trajectory(err: float, n: int = 400, payload_change: bool = False) -> Trajectory:
    t = np.arange(n) * 1e-2
    r = np.where(t > 0.5, 0.5, 0.0)
    payload = np.where(t > 2.0, 1.5, 0.5) if payload_change else np.full(n, 0.5)
    cols = {"reference_rad": r, "angle_rad": r + err, "velocity_rad_s": 0 * t,
            "voltage_v": 0 * t, "current_a": 0 * t, "torque_nm": 0 * t, "payload_kg": payload}
    return Trajectory(t, {k: np.asarray(v, float)[:, None] for k, v in cols.items()})


@pytest.fixture
def saved(monkeypatch):
    """The figures the plots module saves, kept open long enough to be measured."""
    figs = []
    real = plots.atomic_savefig

    def keep(fig, path, **kw):
        fig.canvas.draw()
        figs.append((fig, fig.get_tightbbox(fig.canvas.get_renderer()).transformed(
            fig.dpi_scale_trans)))
        real(fig, path, **kw)

    monkeypatch.setattr(plots, "atomic_savefig", keep)
    return figs


def _legends_outside(fig, saved_box):
    legends = list(fig.legends) + [a.get_legend() for a in fig.axes if a.get_legend()]
    assert legends
    for leg in legends:
        box = leg.get_window_extent()
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent()), "legend over the data"
        inside = saved_box.padded(1.0)  # one pixel for rounding
        assert inside.contains(box.x0, box.y0) and inside.contains(box.x1, box.y1), \
            "legend cut"


def test_overlay_legend_outside_and_log_errors_for_wide_spans(saved, tmp_path):
    runs = {name: (_trajectory(e, payload_change=True), _trajectory(0.0).angle_rad)
            for name, e in (("pid", 1e-2), ("ann", 1e-6), ("ctff-adaptive-tuned", 1e-7))}
    plots.overlay(tmp_path / "compare.png", runs, "runs")
    fig, box = saved[0]
    _legends_outside(fig, box)
    assert fig.axes[1].get_yscale() == "log"
    assert any("payload 1.5 kg" in t.get_text() for t in fig.axes[0].texts)
    assert (tmp_path / "compare.png").stat().st_size > 0


def test_board_legend_of_sixteen_controllers_lies_outside_and_whole(saved, tmp_path):
    labels = registry.shipped()
    variants = ["nominal", "heavy"]
    panels = (("ReferenceModelMSE", True), ("HoldOffset", True), ("WrongWayFraction", False),
              ("VoltageTotalVariation", True), ("TimeAtCurrentLimit", False),
              ("LimitCycleFraction", False))
    summary = {lab: {v: {m: {"mean": 0.1 * (k + 1), "worst": 0.2 * (k + 1)}
                         for m, _ in panels} for v in variants}
               for k, lab in enumerate(labels)}
    plots.bars(tmp_path / "board.png", summary, variants, panels, "board")
    fig, box = saved[0]
    _legends_outside(fig, box)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == labels


def test_payload_grid_panels_go_log_where_wide(saved, tmp_path):
    rows = [{"controller": c, "payload_kg": kg, "RiseTime": 0.3, "SettlingTime": 0.6,
             "Overshoot": 2.0, "SteadyStateError": 1e-3, "ReferenceModelMSE": mse * (1 + kg),
             "PeakCurrent": 3.0} for c, mse in (("pid", 1e-2), ("ann", 1e-8))
            for kg in (0.0, 0.5, 1.0)]
    plots.against_payload(tmp_path / "grid.png", rows)
    fig, box = saved[0]
    scales = {a.get_title().split(" ")[0]: a.get_yscale() for a in fig.axes}
    assert scales["ReferenceModelMSE"] == "log" and scales["RiseTime"] == "linear"
    _legends_outside(fig, box)


def test_the_title_and_the_event_labels_follow_the_run():
    cfg = ExperimentConfig().with_(payload_events=((4.0, 1.5),),
                                   faults=(SupplySag(2.0, 0.3, 12.0),))
    assert payload_words(cfg) == "0.5 kg, 1.5 kg from 4 s"
    assert fault_windows(cfg) == [(2.0, 2.3, "supply sag")]
