"""The HTML report: built from real command output, opened in headless Chromium.

The browser test needs Debian's chromium and chromium-driver, which ``make test``
installs; run on its own without them, it is skipped with the reason (``make test``
sets ARMOPT_REQUIRE_BROWSER, so there it fails instead)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def armopt(*args):
    result = subprocess.run([sys.executable, "-m", "armopt", *map(str, args)], capture_output=True, text=True, timeout=600)
    return result


SMALL = """
name: small
arm: {lengths: [1.0, 1.0], masses: [1.0, 1.0]}
start: {xy: [1.2, -0.6]}
goal: {xy: [-0.4, 1.3]}
duration: 1.0
limits: {torque: [20, 20]}
# A uniform mesh (its nodes fall on the 50 Hz samples) with the tolerance it meets (6.9e-5 rad):
transcription: {intervals: 20, refine: false, tolerance: 1.0e-4}
search: {mode: local}      # one local solve: the global search is tested elsewhere
tracking:
  settle: 0.2
  controllers:
    - {kind: virtual-spring, stiffness: 400, damping: 40, feedforward: true, gravity_compensation: true}
    - {kind: joint-pd, kp: [200, 200], kd: [20, 20], feedforward: true}
"""

SWEEP = """
sweep:
  base: small.yaml
  name: grid
  grid:
    goal.xy[0]: [-2.2, -0.4, 0.4]
    goal.xy[1]: [1.0, 1.3]
"""


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """One tracked problem and one small batch with an unreachable goal, with reports."""
    root = tmp_path_factory.mktemp("report")
    (root / "small.yaml").write_text(SMALL)
    (root / "grid.yaml").write_text(SWEEP)
    track = armopt("track", root / "small.yaml", "--out", root / "out", "--report", "--sample-rate", 50)
    batch = armopt("batch", root / "grid.yaml", "--out", root / "batch", "-j", "1", "--no-progress", "--report")
    return root, track, batch


def test_track_writes_a_report_and_the_exports(outputs):
    root, track, _ = outputs
    assert track.returncode == 0, track.stderr
    folder = root / "out" / "small"
    assert (folder / "report.html").is_file()
    sampled = np.load(folder / "sampled.npz")
    assert sampled["t"][1] == pytest.approx(0.02) and sampled["t"][-1] == pytest.approx(1.0)
    plan = np.loadtxt(folder / "trajectory.csv", delimiter=",", skiprows=1)
    # on the mesh nodes the resampled plan is the plan itself
    on_nodes = np.isin(np.round(sampled["t"], 9), np.round(plan[:, 0], 9))
    node_rows = np.isin(np.round(plan[:, 0], 9), np.round(sampled["t"], 9))
    assert on_nodes.sum() >= 5
    assert np.allclose(sampled["q"][on_nodes], plan[node_rows, 1:3], atol=1e-9)
    assert np.abs(sampled["tau"]).max() <= 20 + 1e-6
    series = np.load(folder / "tracking.npz")
    entries = json.loads((folder / "tracking.json").read_text())
    assert series["x"].shape[0] == len(entries) == 2
    rms = np.sqrt(np.mean(series["error_m"] ** 2, axis=1))
    assert rms == pytest.approx([e["rms_error_m"] for e in entries], rel=1e-9)


def test_plot_redraws_a_single_plan_folder(outputs):
    root, _, _ = outputs
    folder = root / "out" / "small"
    (folder / "workspace.png").unlink()
    result = armopt("plot", folder)
    assert result.returncode == 0, result.stderr
    assert (folder / "workspace.png").stat().st_size > 10_000


def test_unreachable_sweep_points_are_one_line_not_an_error(outputs):
    root, _, batch = outputs
    assert batch.returncode == 0, batch.stderr
    assert "2 goals unreachable, skipped" in batch.stdout + batch.stderr
    assert "outside the reachable annulus" not in batch.stderr
    assert (root / "batch" / "report.html").is_file() and (root / "batch" / "effort_map.png").is_file()


def _browser():
    missing = None
    try:
        from selenium import webdriver
    except ImportError:
        missing = "needs selenium (pip install -e '.[test]')"
    if missing is None and not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
        missing = "needs Debian's chromium and chromium-driver (make test installs them)"
    if missing:
        if os.environ.get("ARMOPT_REQUIRE_BROWSER"):
            pytest.fail(missing)
        pytest.skip(missing)
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1280,1000"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)


def _not_blank(png: bytes) -> bool:
    from io import BytesIO

    from PIL import Image

    pixels = np.asarray(Image.open(BytesIO(png)).convert("L"), dtype=float)
    return pixels.std() > 10 and (pixels < 128).mean() > 0.005


def test_the_pages_load_without_errors_and_show_every_image(outputs, tmp_path):
    root, _, _ = outputs
    pages = [root / "out" / "small" / "report.html", root / "batch" / "report.html"]
    driver = _browser()
    try:
        for page in pages:
            driver.get(page.as_uri())
            errors = [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
            assert errors == [], (page, errors)
            images = driver.find_elements("tag name", "img")
            assert len(images) >= 1, page
            for image in images:
                shown = driver.execute_script("return arguments[0].complete && arguments[0].naturalWidth", image)
                assert shown and shown > 100, (page, image.get_attribute("alt"))
            shot = driver.get_screenshot_as_png()
            (tmp_path / f"{page.parent.name}.png").write_bytes(shot)
            assert _not_blank(shot), page
        # the single-problem page: the zoomable error chart answers a drag
        driver.get(pages[0].as_uri())
        svg = driver.find_element("css selector", "#zoom svg")
        before = driver.execute_script("return document.querySelector('#zoom svg text:nth-of-type(1)') && "
                                       "Array.from(document.querySelectorAll('#zoom svg text')).map(t => t.textContent).join('|')")
        from selenium.webdriver.common.action_chains import ActionChains

        ActionChains(driver).move_to_element_with_offset(svg, -100, 0).click_and_hold().move_by_offset(150, 0).release().perform()
        after = driver.execute_script("return Array.from(document.querySelectorAll('#zoom svg text')).map(t => t.textContent).join('|')")
        assert after != before
        # the batch page: a click on a header sorts the table
        driver.get(pages[1].as_uri())
        header = [h for h in driver.find_elements("css selector", "#problems th") if h.text.startswith("cost")][0]
        header.click()
        costs = driver.execute_script(
            "var t = document.getElementById('problems'); var c = Array.from(t.tHead.rows[0].cells).findIndex(h => h.textContent.startsWith('cost'));"
            "return Array.from(t.tBodies[0].rows).map(r => parseFloat(r.cells[c].dataset.v)).filter(v => !isNaN(v));"
        )
        assert len(costs) >= 3 and costs == sorted(costs)
        assert driver.get_log("browser") == [] or all(e["level"] not in ("SEVERE", "ERROR") for e in driver.get_log("browser"))
    finally:
        driver.quit()


# ---------------------------------------------------------------------- the figures' fixes
def _plan_and_tracking(outputs):
    from armopt.results import read_plan, read_tracking

    root, _, _ = outputs
    folder = root / "out" / "small"  # its source is the absolute path the fixture gave
    return read_plan(folder), read_tracking(folder)


def test_the_goal_star_is_the_requested_goal_not_the_plans_end(outputs):
    import dataclasses

    from armopt.plots import plot_workspace
    from armopt.problem import Endpoint

    plan, _ = _plan_and_tracking(outputs)
    asked = (0.3, 1.5)
    elsewhere = dataclasses.replace(plan, problem=plan.problem.with_changes(goal=Endpoint(q=(1.0, 1.5), xy=asked)))
    lines = {line.get_label(): line for line in plot_workspace(elsewhere).axes[0].get_lines()}
    assert np.allclose(np.ravel(lines["goal (requested)"].get_xydata()), asked)
    miss = [k for k in lines if k.startswith("plan's end")]
    assert miss and np.allclose(np.ravel(lines[miss[0]].get_xydata()), plan.problem.arm.fk(plan.q[-1]))
    on_goal = {line.get_label() for line in plot_workspace(plan).axes[0].get_lines()}
    assert not any(k.startswith("plan's end") for k in on_goal)


def test_the_animation_runs_at_real_speed(outputs, tmp_path):
    from PIL import Image

    from armopt.plots import animate

    plan, results = _plan_and_tracking(outputs)
    path = animate(plan, tmp_path / "a.gif", results, fps=10)
    with Image.open(path) as gif:
        frames, per_frame = gif.n_frames, gif.info["duration"]
    shown = (frames - 1) * per_frame / 1e3
    assert shown == pytest.approx(results[0].run.t[-1], abs=1.0 / 10)


def test_the_magnified_view_shows_each_controllers_error_scaled(outputs):
    from armopt.plots import plot_tracking_paths

    plan, results = _plan_and_tracking(outputs)
    fig = plot_tracking_paths(plan, results)
    title = fig.axes[1].get_title()
    scale = float(title.split("x")[1].split(":")[0])
    assert scale > 10  # millimetre errors on a 2 m workspace
    for i, r in enumerate(results):
        line = [l for l in fig.axes[1].get_lines() if l.get_label().startswith(f"{r.label}: max ")][0]
        deviation = np.hypot(*(line.get_xydata() - r.desired_xy[np.isfinite(r.actual_xy).all(axis=1)]).T)
        assert deviation.max() == pytest.approx(scale * r.max_error_m, rel=1e-9)


def test_the_paths_legends_sit_below_the_panels_and_one_panel_when_nothing_is_magnified(outputs, monkeypatch):
    """The legends cover no path (below each panel); where the magnification is x1
    the right panel would repeat the left, so there is one (given two axes, the
    second is switched off with a note)."""
    from matplotlib.figure import Figure

    from armopt import plots

    plan, results = _plan_and_tracking(outputs)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plots.plot_tracking_paths(plan, results)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # the constrained layout places the legends
    renderer = canvas.get_renderer()
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert ax.get_legend().get_window_extent(renderer).y1 <= ax.get_window_extent(renderer).y0
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert all(any(label.startswith(r.label + ": ") for label in labels) for r in results)  # each named
    monkeypatch.setattr(plots, "_magnification", lambda results, reach: 1.0)
    assert len(plots.plot_tracking_paths(plan, results).axes) == 1
    given = Figure().subplots(1, 2)
    plots.plot_tracking_paths(plan, results, axes=given)
    assert given[0].get_lines() and not given[1].axison and "see the paths on the left" in given[1].texts[0].get_text()


def test_the_alternatives_shown_are_the_best_of_each_class_before_a_second_of_one():
    from types import SimpleNamespace as O

    from armopt.plots import alternatives_shown

    optima = [O(winding=w, cost=c) for w, c in [((-1, -1), 40.9), ((-1, -1), 41.3), ((-1, -1), 41.9), ((0, 0), 45.0), ((0, 1), 60.0)]]
    assert alternatives_shown(optima, 4) == [optima[0], optima[1], optima[3], optima[4]]
    assert alternatives_shown(optima, 2) == [optima[0], optima[3]]
    assert alternatives_shown(optima[:3], 4) == optima[:3]


def test_figures_keep_their_trailing_zeros_and_never_an_exponent_for_large_values():
    from armopt.plots import _figures

    assert [_figures(v) for v in (110.99, 105.07, 6.2956, 1234.4, 20.0)] == ["111.0", "105.1", "6.296", "1234", "20.00"]
    assert [_figures(v, 3) for v in (1040.2, 999.6, 0.18, 59.14)] == ["1040", "1000", "0.180", "59.1"]


def _rows(points):
    return [{"duration": d, "effort": e, "success": "True", **extra} for d, e, extra in points]


def test_effort_duration_draws_one_line_per_combination_of_the_other_keys():
    from armopt.plots import plot_effort_duration

    rows = _rows([(d, 10 / d * m, {"arm.masses[1]": str(m)}) for m in (0.5, 1.0, 2.0) for d in (0.5, 1.0, 2.0)])
    ax = plot_effort_duration(rows, ["arm.masses[1]"]).axes[0]
    lines = ax.get_lines()
    assert len(lines) == 3
    for line in lines:
        d, e = line.get_xydata().T
        assert list(d) == sorted(d) and len(set(e * d)) == 1  # one mass each, in duration order


def test_effort_map_marks_clipped_values_and_tells_unreachable_from_failed():
    from armopt.plots import plot_effort_map

    rows = []
    for i, x in enumerate((-1.0, 0.0, 1.0)):
        for j, y in enumerate((-1.0, 0.0, 1.0)):
            row = {"goal.xy[0]": str(x), "goal.xy[1]": str(y), "name": f"p{i}{j}", "success": "True",
                   "effort": str(10.0 + i + 3 * j), "status": "optimal"}
            rows.append(row)
    rows[0].update(effort="1000")  # an outlier above the 98th percentile
    rows[1].update(success="False", status="unreachable", effort="")
    rows[2].update(success="False", status="infeasible", effort="")
    fig = plot_effort_map(rows)
    colourbar = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert colourbar and fig.axes[0].images[1].colorbar.extend in ("max", "both")
    ax = fig.axes[0]
    unreachable = ax.images[0].get_array()
    assert np.isfinite(unreachable).sum() == 1  # the grey layer: the unreachable cell only
    crosses = [l for l in ax.get_lines() if l.get_marker() == "x" and len(l.get_xdata())]
    assert len(crosses) == 1 and np.allclose(crosses[0].get_xydata(), [[-1.0, 1.0]])
    assert fig._suptitle.get_text().startswith("Minimum effort to reach each goal")
    # A --local batch's map does not claim the minimum: each goal's local optimum.
    local = plot_effort_map(rows, local=True)
    assert local._suptitle.get_text().startswith("Effort of each goal's local solve")
    # Input errors are not failures: their own marker and count; no scale without a solved cell.
    rows[3].update(success="False", status="input-error", effort="")
    refused = plot_effort_map(rows)
    assert "6 solved, 1 unreachable, 1 failed, 1 input errors" in refused._suptitle.get_text()
    squares = [l for l in refused.axes[0].get_lines() if l.get_marker() == "s" and len(l.get_xdata())]
    assert len(squares) == 1 and np.allclose(squares[0].get_xydata(), [[0.0, -1.0]])
    nothing = plot_effort_map([dict(r, success="False", status="input-error", effort="") for r in rows])
    assert not [a for a in nothing.axes if a.get_label() == "<colorbar>"]
    assert "0 failed, 9 input errors" in nothing._suptitle.get_text()


def test_a_plan_page_lists_the_searchs_optima_and_a_folder_of_plans_gets_an_index(tmp_path):
    """The global search's distinct optima (each cost on the search's mesh) and the
    local error against its tolerance are on the plan's page; ``armopt report`` on a
    folder of plan folders links each page from ``index.html``."""
    problem = SMALL.replace("search: {mode: local}", "search: {starts: 24}").replace("limits: {torque: [20, 20]}\n", "")
    (tmp_path / "small.yaml").write_text(problem)
    (tmp_path / "other.yaml").write_text(SMALL.replace("name: small", "name: other"))
    for name in ("small", "other"):
        assert armopt("solve", tmp_path / f"{name}.yaml", "--out", tmp_path / "out", "--no-figures").returncode in (0, 1)
    done = armopt("report", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "out" / "small" / "summary.json").read_text())
    assert summary["search"]["mode"] == "global" and len(summary["search"]["optima"]) >= 2
    page = (tmp_path / "out" / "small" / "report.html").read_text()
    assert "<h2>Search</h2>" in page
    for optimum in summary["search"]["optima"]:
        assert f"{optimum['cost']:.8g}" in page and optimum["start"].replace("'", "&#x27;") in page
    assert "local error (the accuracy criterion)" in page and f"{summary['tolerance']:.3g} rad" in page
    index = (tmp_path / "out" / "index.html").read_text()
    assert 'href="small/report.html"' in index and 'href="other/report.html"' in index


def test_a_goal_label_that_would_leave_the_axes_goes_above_or_below():
    from matplotlib.figure import Figure

    from armopt.plots import _runs_out

    ax = Figure(figsize=(6.4, 6.4)).subplots()
    ax.set_xlim(-2.2, 2.2)
    long = "goal 2 at 2.77 s, rests 0.3 s"
    assert _runs_out(ax, -1.0, long, 7.5, "right")  # to the left of x = -1: past -2.2
    assert not _runs_out(ax, -1.0, long, 7.5, "left")
    assert not _runs_out(ax, 1.3, "via 1 at 0.40 s", 7.5, "left")
    assert _runs_out(ax, 1.9, "via 1 at 0.40 s", 7.5, "left")


def test_the_summary_line_prints_an_infinite_error_as_inf_and_a_missing_one_as_a_dash():
    """A local error that diverged printed as '-' ('local error - rad MISSES the tolerance')."""
    from armopt.report import _g

    assert (_g(float("inf")), _g(float("-inf")), _g(float("nan")), _g(None), _g(1.23456e-6, 3)) == ("inf", "-inf", "-", "-", "1.23e-06")


def test_a_batch_csv_whose_rows_do_not_fit_its_header_is_one_line_naming_it(tmp_path):
    (tmp_path / "batch.csv").write_text("name,cost\na,1,2\n")
    result = armopt("report", tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip() == f"armopt: error: {tmp_path / 'batch.csv'}: not a file armopt wrote (line 2 has more columns than the header)"
    assert not (tmp_path / "report.html").exists()
