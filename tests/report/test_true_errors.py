"""The true errors beside the estimate in the paper panels (Fig. 2 and Fig. 6 (a), (b)), the sentence a
replayed log gets instead of a missing curve, and the Fig. 5 of a carried object (uamtool/report)."""

from __future__ import annotations

import re

import matplotlib.colors as mcolors
import numpy as np
import pytest

from uamtool.io.rundir.reader import load_run
from uamtool.report import figures as F
from uamtool.report.html import build_report

from . import runs_factory


@pytest.fixture
def drawn(monkeypatch):
    """name -> the figure as it is saved (its axes, lines and texts can be read)."""
    seen: dict = {}
    original = F.save_figure

    def keep(fig, stem, dpi=110):
        fig.canvas.draw()
        seen[str(stem).rsplit("/", 1)[-1]] = [
            {"lines": [(ln.get_label(), mcolors.to_hex(ln.get_color()), ln.get_linestyle(), np.asarray(ln.get_ydata()))
                       for ln in ax.get_lines() if len(ln.get_ydata()) > 2],  # the curves, not the vertical lines
             "texts": [t.get_text() for t in ax.texts], "title": ax.get_title(loc="left")}
            for ax in fig.axes]
        return original(fig, stem, dpi)

    monkeypatch.setattr(F, "save_figure", keep)
    return seen


def test_panels_a_and_b_draw_each_run_s_true_error_dashed_in_its_colour(tmp_path, drawn):
    runs = [load_run(runs_factory.make_run(tmp_path / f"stack-{k}", stack=str(k), seed=k, duration=4.0,
                                           true_offset=(0.01 * k, 0.5 * k)), f"stack-{k}") for k in (1, 4)]
    F.plot_section6_panel(runs, tmp_path / "fig2", styles=F.run_styles([(r.label, r.stack) for r in runs]))
    axes = drawn["fig2"]
    labels = [label for label, *_ in axes[0]["lines"]]
    assert labels == ["stack-1", "stack-1 true", "stack-4", "stack-4 true"]  # the legend names them
    for row in (0, 1):
        column = "e_p_norm" if row == 0 else "e_o_deg"
        for k, run in zip((1, 4), runs, strict=True):
            ts = run.timeseries
            drawn_as = {(color, ls) for _, color, ls, y in axes[row]["lines"]
                        if len(y) == len(ts) and np.allclose(y, ts[f"true_{column}"].to_numpy())}
            assert drawn_as == {(F.STACK_COLORS[str(k)], "--")}, (row, k, drawn_as)
            estimate = {color for _, color, ls, y in axes[row]["lines"]
                        if len(y) == len(ts) and np.allclose(y, ts[column].to_numpy())}
            assert estimate == {F.STACK_COLORS[str(k)]}  # (the factory's e_o is one curve for both: drawn apart)
    for row in (2, 3, 4):  # the other panels have no true counterpart: one curve per run
        assert len(axes[row]["lines"]) == 2
    assert "true error" in axes[0]["title"]
    assert not any("no ground truth" in t for ax in axes for t in ax["texts"])


def test_a_second_run_of_a_stack_draws_its_truth_dash_dotted_so_it_is_not_taken_for_the_first(tmp_path, drawn):
    runs = [load_run(runs_factory.make_run(tmp_path / name, stack="2", seed=s, duration=d, true_offset=(0.02, 1.0)),
                     name) for name, s, d in (("a", 1, 3.0), ("b", 2, 4.0))]  # not one curve: drawn as themselves
    F.plot_section7_panel(runs, tmp_path / "fig6", styles=F.run_styles([(r.label, r.stack) for r in runs]))
    styles = {label: ls for label, _, ls, _ in drawn["fig6"][0]["lines"]}
    assert styles == {"a": "-", "a true": "--", "b": "--", "b true": "-."}


@pytest.mark.slow  # two reports
def test_a_replayed_log_says_it_has_no_ground_truth_instead_of_drawing_nothing(tmp_path, drawn):
    sim = runs_factory.make_run(tmp_path / "sim", stack="1", duration=4.0, true_offset=(0.01, 0.5))
    replay = runs_factory.make_run(tmp_path / "replayed", stack="1", seed=3, duration=4.0, kind="replay")
    rep = build_report([sim, replay], tmp_path / "out")
    page = rep.html.read_text(encoding="utf-8")
    axes = drawn["section6_task_errors"]
    for row in (0, 1):
        assert any("no ground truth in a replayed log: replayed" in t for t in axes[row]["texts"]), axes[row]["texts"]
        assert len(axes[row]["lines"]) == 3  # sim, sim true, replayed
    assert sorted(label for label, *_ in axes[0]["lines"]) == ["replayed", "sim", "sim true"]
    assert "no ground truth in a replayed log: replayed" in page
    tasks = re.search(r'<table class="tasks">.*?</table>', page).group(0)
    assert "final true ‖e_p‖ [m]" in tasks and "final true e_o [deg]" in tasks
    replay_row = re.search(r"replayed</td>(.*?)</tr>", tasks).group(1)
    cells = re.findall(r"<td>(.*?)</td>", replay_row)
    assert cells[5:7] == ["–", "–"]  # stack, kind, duration, final e_p, final e_o, then the true ones
    final = load_run(sim).timeseries.iloc[-1]
    assert rep.summary["runs"]["sim"]["final_true"]["e_p_norm"] == pytest.approx(final.true_e_p_norm)
    assert rep.summary["runs"]["replayed"]["final_true"] == {"e_p_norm": None, "e_o_deg": None}
    # a report of the replay alone still says it rather than showing a panel without the curve
    build_report([replay], tmp_path / "alone")
    assert any("no ground truth in a replayed log" in t for t in drawn["section6_task_errors"][0]["texts"])


@pytest.mark.slow  # a report
def test_a_plugging_run_gets_fig5_for_the_base_and_for_the_carried_bar(tmp_path, drawn):
    run = runs_factory.make_run(tmp_path / "plug", stack="4", duration=4.0, plugging=True, carried=("bar", 0.02),
                                true_offset=(0.0, 0.0))
    rep = build_report([run], tmp_path / "out")
    names = {p.stem for p in rep.figures}
    assert {"object_pose_error", "object_pose_error_bar", "section7_task_errors"} <= names
    bar = rep.summary["runs"]["plug"]["carried_pose_error"]["bar"]
    assert bar["translation_m"]["stats"]["rmse"] == pytest.approx(0.02, abs=1e-5)  # the factory's 2 cm offset
    assert bar["angle_deg"]["stats"]["max"] == pytest.approx(0.0, abs=1e-4)
    [(label, color, _, y)] = drawn["object_pose_error_bar"][0]["lines"]  # (a): the position error, one run
    assert label == "plug" and color == F.STACK_COLORS["4"]
    np.testing.assert_allclose(y, 2.0, atol=1e-3)  # cm
    page = rep.html.read_text(encoding="utf-8")
    assert "plug (bar)</td>" in page and "The carried bar" in page


def test_the_batch_summary_carries_each_job_s_final_true_error(tmp_path):
    from uamtool.batch.spec import Job
    from uamtool.batch.summary import summarize_run
    from uamtool.report.batch import METRICS

    sim = runs_factory.make_run(tmp_path / "jobs" / "a", stack="4", duration=2.0, true_offset=(0.03, 1.5))
    rep = runs_factory.make_run(tmp_path / "jobs" / "b", stack="4", duration=2.0, kind="replay")
    row = summarize_run(sim, Job(id="a", kind="simulate", params={"stack": "4"}), 1.0)
    last = load_run(sim).timeseries.iloc[-1]
    assert row["final_true_e_p_norm"] == pytest.approx(last.true_e_p_norm)
    assert row["final_true_e_o_deg"] == pytest.approx(last.true_e_o_deg)
    row = summarize_run(rep, Job(id="b", kind="replay", params={"stack": "4"}), 1.0)
    assert np.isnan(row["final_true_e_p_norm"]) and np.isnan(row["final_true_e_o_deg"])  # a replay has no truth
    assert METRICS["final_true_e_p_norm"].endswith("[m]") and METRICS["final_true_e_o_deg"].endswith("[deg]")
