"""Figures a reviewer accepts: one colour per stack in every figure, no hidden series, units on every axis,
only the panels that mean something, a vector file beside each PNG, titles naming scenario, stack and seed."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.colors as mcolors
import numpy as np
import pytest

from uamtool.report import figures as F
from uamtool.report.html import build_report

from . import runs_factory

SLOW = pytest.mark.slow
#: The paper's Fig. 2 colours, written out here (not read from the package): magenta, red, green, blue.
PAPER = {"1": "magenta", "2": "red", "3": "green", "4": "blue"}
UNIT = re.compile(r"\[[^\]]+\]")


def _hue_name(hex_color: str) -> str:
    """Which of magenta / red / green / blue a colour is, from its hue (an oracle independent of STACK_COLORS)."""
    h, s, v = mcolors.rgb_to_hsv(mcolors.to_rgb(hex_color))
    assert s > 0.5 and v > 0.5, hex_color
    deg = 360 * h
    return min(("red", 0), ("red", 360), ("green", 120), ("blue", 220), ("magenta", 300),
               key=lambda c: abs(c[1] - deg))[0]


def _numeric(labels) -> bool:
    texts = [t.get_text().replace("\u2212", "-") for t in labels if t.get_text()]
    for t in texts:
        try:
            float(t.replace("$", "").replace("{", "").replace("}", "").replace("^", "e").replace("\\mathdefault", ""))
            return True
        except ValueError:
            continue
    return False


@pytest.fixture(scope="module")
def drawn(stack_all, tmp_path_factory):
    """The four-stack report, with each figure's axes labels recorded as it is saved."""
    mp = pytest.MonkeyPatch()
    seen: dict[str, list[dict]] = {}
    original = F.save_figure

    def recording(fig, stem, dpi=110):
        fig.canvas.draw()
        axes = []
        for ax in fig.axes:
            if not ax.get_visible() or not ax.axison:
                continue
            shared_y = [a.get_ylabel() for a in ax.get_shared_y_axes().get_siblings(ax)]
            shared_x = [a.get_xlabel() for a in ax.get_shared_x_axes().get_siblings(ax)]
            axes.append({"x": ax.get_xlabel(), "y": ax.get_ylabel(), "shared_x": shared_x, "shared_y": shared_y,
                         "numeric_x": _numeric(ax.get_xticklabels()), "numeric_y": _numeric(ax.get_yticklabels()),
                         "box": ax.get_position().bounds, "xlim": ax.get_xlim()})
        seen[Path(stem).name] = {"axes": axes, "title": fig.get_suptitle()}
        return original(fig, stem, dpi)

    mp.setattr(F, "save_figure", recording)
    try:
        rep = build_report([stack_all], tmp_path_factory.mktemp("read-right"))
    finally:
        mp.undo()
    return rep, seen


def _svg(rep, name: str) -> str:
    return (rep.html.parent / "figures" / f"{name}.svg").read_text(encoding="utf-8")


def _colours(svg: str) -> set[str]:
    return {c.lower() for c in re.findall(r"(?:stroke|fill):\s*(#[0-9a-fA-F]{6})", svg)}


@SLOW
def test_each_stack_has_the_papers_colour_in_every_figure(drawn):
    rep, _ = drawn
    for name in sorted({p.stem for p in rep.figures}):
        used = _colours(_svg(rep, name))
        stacks = {}
        for c in used:
            try:
                h, s, v = mcolors.rgb_to_hsv(mcolors.to_rgb(c))
            except ValueError:
                continue
            if s > 0.6 and v > 0.6:
                stacks.setdefault(_hue_name(c), set()).add(c)
        for stack, hue in PAPER.items():
            assert hue in stacks, (name, stack, sorted(used))
            assert F.STACK_COLORS[stack].lower() in stacks[hue], (name, stack)
    # and the four are the same in every figure: one colour per stack across the report
    assert len({F.STACK_COLORS[s] for s in PAPER}) == 4


@SLOW
def test_no_stack_is_hidden_in_any_panel_of_fig2(drawn, stack_all):
    """In the PNG, every one of the five panels shows each stack's colour along its curve, even where stacks
    give the same curve (the factory's stacks 1-3 have the same joint-limit distance, 1-2 the same CoG error,
    2-4 the same FoV error). The vertical approach-end lines (one per stack, in its colour) are masked out."""
    import matplotlib.image as mpimg

    from uamtool.io.rundir.reader import load_run

    rep, seen = drawn
    png = mpimg.imread(rep.html.parent / "figures" / "section6_task_errors.png")[..., :3] * 255.0
    H, W = png.shape[:2]
    ends = [F.approach_end(load_run(stack_all / f"stack-{k}").timeseries) for k in range(1, 5)]
    axes = seen["section6_task_errors"]["axes"]
    assert len(axes) == 5
    for k, ax in enumerate(axes):
        x0, y0, w, h = ax["box"]
        rows = slice(int((1 - y0 - h) * H) + 3, int((1 - y0) * H) - 3)
        cols = np.arange(int(x0 * W) + 3, int((x0 + w) * W) - 3)
        lo, hi = ax["xlim"]
        for t_end in ends:
            xe = (x0 + (t_end - lo) / (hi - lo) * w) * W
            cols = cols[np.abs(cols - xe) > 4]
        patch = png[rows][:, cols]
        for stack in PAPER:
            rgb = np.array(mcolors.to_rgb(F.STACK_COLORS[stack])) * 255.0
            n = int((np.abs(patch - rgb).max(axis=-1) < 40).sum())
            assert n > 60, ("panel", "abcde"[k], "stack", stack, n)


def test_coinciding_curves_are_drawn_apart_and_named():
    import matplotlib.pyplot as plt

    t = np.linspace(0, 10, 200)
    y = np.exp(-t)
    styles = F.run_styles([(f"stack-{k}", str(k)) for k in range(1, 5)])
    fig, ax = plt.subplots()
    notes = F.draw_curves(ax, [("stack-1", t, y, styles["stack-1"]), ("stack-2", t, y.copy(), styles["stack-2"]),
                               ("stack-3", t, y + 0.002, styles["stack-3"]), ("stack-4", t, 2 * y, styles["stack-4"])])
    lines = ax.get_lines()
    assert [mcolors.to_hex(line.get_color()) for line in lines] == [F.STACK_COLORS[s] for s in "1234"]
    # the later copies are above the first, not solid: each leaves gaps through which the others show
    assert lines[1].get_zorder() > lines[0].get_zorder() and lines[1].get_linestyle() != "-"
    assert lines[1].get_marker() not in ("None", None, "")
    assert lines[3].get_linestyle() == "-" and lines[3].get_marker() == "None"
    assert notes == ["overlap within 1 % of the range: stack-1 \u2248 stack-2 \u2248 stack-3"]
    fig2, ax2 = plt.subplots()
    assert F.draw_curves(ax2, [("a", t, y, styles["stack-1"]), ("b", t, y, styles["stack-2"])]) == ["identical: a = b"]
    plt.close(fig)
    plt.close(fig2)


def test_a_stack_keeps_its_colour_and_a_second_run_of_it_gets_its_own_line_style():
    s = F.run_styles([("a", "2"), ("b", "1"), ("c", "2"), ("replay", "ours")])
    assert s["a"].color == s["c"].color == F.STACK_COLORS["2"] and s["b"].color == F.STACK_COLORS["1"]
    assert s["a"].ls != s["c"].ls
    assert s["replay"].color not in F.STACK_COLORS.values()


@SLOW
def test_every_axis_has_its_unit(drawn):
    _, seen = drawn
    assert seen
    for name, fig in seen.items():
        for ax in fig["axes"]:
            for which in ("x", "y"):
                label = ax[which]
                if label:
                    assert UNIT.search(label), (name, which, label)
                elif ax[f"numeric_{which}"]:  # a numeric axis: its label is on an axes it shares
                    assert any(UNIT.search(lab) for lab in ax[f"shared_{which}"] if lab), (name, which, ax)


@SLOW
def test_tables_and_figures_use_the_same_units(drawn):
    rep, seen = drawn
    page = rep.html.read_text(encoding="utf-8")
    pose = re.search(r'<table class="pose">.*?</thead>', page).group(0)
    assert "rmse [cm]" in pose and "[m]" not in pose
    assert seen["object_pose_error"]["axes"][0]["y"] == "position error [cm]"
    assert seen["pose_error_over_time"]["axes"][0]["y"].endswith("[cm]")
    tasks = re.search(r'<table class="tasks">.*?</thead>', page).group(0)
    for head in ("final ‖e_p‖ [m]", "final e_o [deg]", "final ‖e_s‖ [-]", "final ‖e_g‖ [m]"):
        assert head in tasks, head
    ylabels = [ax["y"] for ax in seen["section6_task_errors"]["axes"]]
    assert ylabels[0].endswith("[m]") and ylabels[1].endswith("[deg]") and "[-]" in ylabels[2]
    s1 = rep.summary["runs"]["stack-1"]["object_pose_error"]["translation_m"]["stats"]["rmse"]
    assert f"<td>{100 * s1:.4g}</td>" in page  # the table shows the summary's metres as centimetres
    for cls in ("tasks", "pose"):  # each row is marked with its run's figure colour
        table = re.search(rf'<table class="{cls}">.*?</table>', page).group(0)
        for stack in PAPER:
            assert f"solid {F.STACK_COLORS[stack]}'>stack-{stack}</td>" in table, (cls, stack)


@SLOW
def test_a_static_object_gets_no_trajectory_coloured_by_error(drawn):
    rep, _ = drawn
    names = {p.stem for p in rep.figures}
    assert "trajectory_colored_by_error" not in names
    assert "the object is static" in rep.html.read_text(encoding="utf-8")


@SLOW
def test_a_moving_object_gets_the_trajectory_coloured_by_error(tmp_path):
    run = runs_factory.make_run(tmp_path / "moving", stack="3", duration=4.0)
    gt = run / "poses" / "groundtruth.tum"
    rows = [line.split() for line in gt.read_text().splitlines() if not line.startswith("#")]
    t = np.array([float(r[0]) for r in rows])
    p = np.column_stack([0.05 * t, np.zeros_like(t), np.full_like(t, 0.05)])  # carried 20 cm in 4 s
    gt.write_text("# t x y z qx qy qz qw\n" + "".join(
        f"{ti:.6f} {x:.6f} {y:.6f} {z:.6f} {' '.join(r[4:])}\n" for ti, (x, y, z), r in zip(t, p, rows)))
    rep = build_report([run], tmp_path / "out")
    assert "trajectory_colored_by_error" in {q.stem for q in rep.figures}


@SLOW
def test_plug_runs_get_the_fig6_panel_and_grasp_runs_only_fig2(stack_all, plug_run, tmp_path):
    rep = build_report([stack_all, plug_run], tmp_path / "both")
    names = {p.stem for p in rep.figures}
    assert {"section6_task_errors", "section7_task_errors"} <= names
    rep = build_report([stack_all], tmp_path / "grasp")
    assert "section7_task_errors" not in {p.stem for p in rep.figures}


@SLOW
def test_every_figure_has_a_vector_file_and_a_title_naming_scenario_stack_and_seed(drawn):
    rep, seen = drawn
    for name in {p.stem for p in rep.figures}:
        svg = rep.html.parent / "figures" / f"{name}.svg"
        assert svg.read_text(encoding="utf-8").lstrip().startswith(("<?xml", "<svg"))
        title = seen[name]["title"]
        assert "section6-grasp" in title and "stacks 1, 2, 3, 4" in title and "seed 7" in title, (name, title)
    page = rep.html.read_text(encoding="utf-8")
    for cap in re.findall(r"<figcaption>(.*?)</figcaption>", page):
        assert "section6-grasp" in cap and "seed 7" in cap, cap
