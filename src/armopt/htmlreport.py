"""``armopt report``: one self-contained HTML page per problem and per batch.

A page reads the files that ``solve``, ``track`` and ``batch`` wrote and never
solves: the summary, the audit's verdict, the tracking table, every figure
(embedded as data: URIs, so the page can be mailed or archived alone) and, for a
batch, a table that sorts by any column and the batch's maps. The tracking error
is also drawn as an interactive chart: drag across it to zoom in time,
double-click to zoom out.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
from pathlib import Path

import numpy as np

from .results import write_text_atomic

#: Figures in the order a page shows them, with a caption each.
FIGURES = (
    ("workspace.png", "The end-effector path and the arm at several instants; the star is the requested goal."),
    ("joints.png", "Joint angles, velocities and motor torques against time, with the limits."),
    ("alternatives.png", "The best distinct optima the global search found, the chosen plan first."),
    ("tracking_paths.png", "Closed-loop paths: to scale (left) and with the errors magnified (right)."),
    ("tracking_error.png", "End-effector error and each motor's torque in closed loop."),
    ("animation.gif", "The tracked arm (solid) and the plan's arm (dashed), at real speed."),
)
BATCH_FIGURES = (
    ("effort_map.png", "Minimum effort over a grid of goals: grey cells are unreachable, red crosses did not converge."),
    ("effort_duration.png", "Effort against duration."),
)
#: A constraint counts as held between the nodes when its worst excess is below this.
HELD = 1e-6

STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1150px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: .6em 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
table.sortable td, table.sortable th { white-space: nowrap; } table.sortable { font-size: 12px; }
th { background: #f2f2f2; } td.text, th.text { text-align: left; }
table.sortable th { cursor: pointer; user-select: none; } table.sortable th:hover { background: #e4e4e4; }
.ok { color: #176d17; font-weight: 600; } .bad { color: #b00020; font-weight: 600; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 13px; }
.scroll { max-height: 32em; overflow: auto; } .note { color: #555; font-size: 13px; }
#zoom svg { border: 1px solid #ddd; background: #fff; cursor: crosshair; }
"""

SORT_SCRIPT = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th').forEach(function (th, column) {
    th.addEventListener('click', function () {
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      var up = th.dataset.order !== 'up';
      table.querySelectorAll('th').forEach(function (h) { delete h.dataset.order; });
      th.dataset.order = up ? 'up' : 'down';
      rows.sort(function (a, b) {
        var x = a.cells[column].dataset.v, y = b.cells[column].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y), both = !isNaN(nx) && !isNaN(ny);
        var c = both ? nx - ny : (x > y ? 1 : x < y ? -1 : 0);
        if (!both && (x === '' || y === '')) c = x === '' ? 1 : -1;
        return up ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""

ZOOM_SCRIPT = """
(function () {
  var data = JSON.parse(document.getElementById('zoom-data').textContent);
  var box = document.getElementById('zoom'), W = 1000, H = 340, L = 70, R = 20, T = 12, B = 40;
  var ns = 'http://www.w3.org/2000/svg', view = [data.t[0], data.t[data.t.length - 1]];
  var svg = document.createElementNS(ns, 'svg');
  svg.setAttribute('viewBox', '0 0 ' + W + ' ' + H); svg.setAttribute('width', '100%');
  box.appendChild(svg);
  function el(name, attrs, text) {
    var e = document.createElementNS(ns, name);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    svg.appendChild(e); return e;
  }
  function draw() {
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    var lo = Infinity, hi = -Infinity, i, s;
    for (s = 0; s < data.series.length; s++) for (i = 0; i < data.t.length; i++) {
      var t = data.t[i], v = data.series[s].error_mm[i];
      if (t < view[0] || t > view[1] || !(v > 0)) continue;
      lo = Math.min(lo, v); hi = Math.max(hi, v);
    }
    if (!isFinite(lo)) { lo = 1e-3; hi = 1; }
    var y0 = Math.floor(Math.log10(lo)), y1 = Math.ceil(Math.log10(hi)); if (y1 === y0) y1 = y0 + 1;
    function X(t) { return L + (t - view[0]) / (view[1] - view[0]) * (W - L - R); }
    function Y(v) { return T + (y1 - Math.log10(Math.max(v, Math.pow(10, y0)))) / (y1 - y0) * (H - T - B); }
    for (var p = y0; p <= y1; p++) {
      el('line', {x1: L, x2: W - R, y1: Y(Math.pow(10, p)), y2: Y(Math.pow(10, p)), stroke: '#e5e5e5'});
      el('text', {x: L - 6, y: Y(Math.pow(10, p)) + 4, 'text-anchor': 'end', 'font-size': 12}, '1e' + p);
    }
    for (var k = 0; k <= 8; k++) {
      var tk = view[0] + k / 8 * (view[1] - view[0]);
      el('text', {x: X(tk), y: H - B + 16, 'text-anchor': 'middle', 'font-size': 12}, tk.toFixed(3));
    }
    el('text', {x: (L + W - R) / 2, y: H - 6, 'text-anchor': 'middle', 'font-size': 12}, 'time [s]');
    el('text', {x: 14, y: (T + H - B) / 2, 'font-size': 12, transform: 'rotate(-90 14 ' + (T + H - B) / 2 + ')',
                'text-anchor': 'middle'}, 'end-effector error [mm]');
    if (data.end >= view[0] && data.end <= view[1])
      el('line', {x1: X(data.end), x2: X(data.end), y1: T, y2: H - B, stroke: '#888', 'stroke-dasharray': '3 3'});
    for (s = 0; s < data.series.length; s++) {
      var pts = [];
      for (i = 0; i < data.t.length; i++) {
        var tt = data.t[i], vv = data.series[s].error_mm[i];
        if (tt >= view[0] && tt <= view[1] && vv > 0) pts.push(X(tt).toFixed(1) + ',' + Y(vv).toFixed(1));
      }
      el('polyline', {points: pts.join(' '), fill: 'none', stroke: data.series[s].colour, 'stroke-width': 1.5});
    }
    el('rect', {x: L, y: T, width: W - L - R, height: H - T - B, fill: 'none', stroke: '#999'});
  }
  var start = null, band = null;
  function time(event) {
    var r = svg.getBoundingClientRect(), x = (event.clientX - r.left) / r.width * W;
    return view[0] + (Math.min(Math.max(x, L), W - R) - L) / (W - L - R) * (view[1] - view[0]);
  }
  svg.addEventListener('mousedown', function (e) { start = time(e); band = el('rect', {y: T, height: H - T - B, fill: 'rgba(0,90,200,.15)'}); });
  svg.addEventListener('mousemove', function (e) {
    if (start === null) return;
    var a = start, b = time(e), x0 = L + (Math.min(a, b) - view[0]) / (view[1] - view[0]) * (W - L - R);
    band.setAttribute('x', x0); band.setAttribute('width', Math.abs(b - a) / (view[1] - view[0]) * (W - L - R));
  });
  svg.addEventListener('mouseup', function (e) {
    if (start === null) return;
    var a = start, b = time(e); start = null;
    if (Math.abs(b - a) > 1e-6 * (view[1] - view[0])) view = [Math.min(a, b), Math.max(a, b)];
    draw();
  });
  svg.addEventListener('dblclick', function () { view = [data.t[0], data.t[data.t.length - 1]]; draw(); });
  draw();
})();
"""


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _num(value, digits: int = 4) -> str:
    if value is None or value == "":
        return "-"
    try:
        number = float(value)
    except (TypeError, ValueError):
        return _e(value)
    if not math.isfinite(number):
        return "-"
    return f"{number:.{digits}g}"


def _data_uri(path: Path) -> str:
    kind = "image/gif" if path.suffix == ".gif" else "image/png"
    return f"data:{kind};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _figures(folder: Path, figures) -> str:
    parts = []
    for name, caption in figures:
        path = folder / name
        if path.is_file():
            parts.append(
                f'<figure><img src="{_data_uri(path)}" alt="{_e(name)}"><figcaption><b>{_e(name)}</b>: '
                f"{_e(caption)}</figcaption></figure>"
            )
    return "\n".join(parts) or '<p class="note">No figures in this folder (run without --no-figures).</p>'


def _page(title: str, body: str, scripts: str = "") -> str:
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{_e(title)}</title>"
        f"<style>{STYLE}</style></head><body>\n{body}\n"
        + (f"<script>{scripts}</script>" if scripts else "")
        + "</body></html>\n"
    )


def _rows(pairs) -> str:
    return "".join(f'<tr><th class="text">{_e(k)}</th><td class="text">{v}</td></tr>' for k, v in pairs)


def audit_verdict(summary: dict) -> tuple[bool, str]:
    """Whether every limit and obstacle held between the nodes, and a sentence saying so."""
    violations = summary.get("violations") or {}
    # the audit's own threshold of each kind where the summary has it (a dense limit's
    # solver tolerance scales with the limit), else HELD
    thresholds = summary.get("violation_thresholds") or {}
    broken = {k: v for k, v in violations.items() if v is not None and v > max(HELD, thresholds.get(k, HELD))}
    if summary.get("max_defect") is None:
        return False, "no audit (the solve did not produce a trajectory)"
    if broken:
        worst = ", ".join(f"{k} exceeded by {_num(v, 3)}" for k, v in broken.items())
        return False, f"a constraint is violated between the nodes: {worst}"
    checked = ", ".join(violations) if violations else "no limits or obstacles to check"
    return True, f"every constraint held between the nodes ({checked})"


from .audit import UNITS  # noqa: E402  (each violation's unit, one list)


def _tracking_table(entries) -> str:
    head = ("controller", "rms error [mm]", "max error [mm]", "final error [mm]", "settle time [s]", "effort [N^2 m^2 s]",
            "peak torque [N m]", "saturated [s]", "warnings")
    lines = ["<table><thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    for entry in entries:
        mm = [_num(None if entry.get(k) is None else entry[k] * 1e3, 3) for k in ("rms_error_m", "max_error_m", "final_error_m")]
        peak = ", ".join(_num(v, 3) for v in entry.get("peak_torque") or [])
        warnings = "; ".join(entry.get("warnings") or []) or ""
        lines.append(
            f'<tr><td class="text">{_e(entry.get("label") or entry.get("kind"))}</td>'
            + "".join(f"<td>{v}</td>" for v in mm)
            + f"<td>{_num(entry.get('settle_time_s'), 3)}</td><td>{_num(entry.get('effort'))}</td>"
            f"<td>{peak}</td><td>{_num(entry.get('saturated_time_s'), 3)}</td>"
            f'<td class="text">{_e(warnings)}</td></tr>'
        )
    lines.append("</tbody></table>")
    return "\n".join(lines)


def _zoom_chart(folder: Path, entries, duration) -> tuple[str, str]:
    """The interactive error chart's HTML and script, from tracking.npz (or nothing)."""
    from matplotlib.colors import to_hex

    from .plots import COLOURS

    path = folder / "tracking.npz"
    if not path.is_file():
        return "", ""
    arrays = np.load(path)
    t = arrays["t"][1:]
    error = arrays["error_m"]
    step = max(1, len(t) // 1500)  # enough points to zoom into, a small page
    series = []
    for i, row in enumerate(error):
        values = np.where(np.isfinite(row), row * 1e3, -1.0)[::step]
        label = entries[i].get("label") if i < len(entries) else str(arrays["labels"][i])
        series.append({"label": label, "colour": to_hex(COLOURS[i % len(COLOURS)]),
                       "error_mm": [float(f"{v:.4g}") for v in values]})
    data = {"t": [float(f"{v:.6g}") for v in t[::step]], "series": series, "end": float(duration or 0)}
    legend = " ".join(f'<span style="color:{s["colour"]}">&#9632;</span> {_e(s["label"])}' for s in series)
    body = (
        '<h2>Tracking error, interactive</h2><p class="note">Drag across the chart to zoom into a time span; '
        f"double-click to zoom out. Dashed: the end of the plan.</p><div id=\"zoom\"></div><p class=\"note\">{legend}</p>"
        f'<script type="application/json" id="zoom-data">{json.dumps(data)}</script>'
    )
    return body, ZOOM_SCRIPT


def _json_file(path: Path):
    """A JSON file that armopt wrote; one that is not (cut short, edited) is an input
    error naming it."""
    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a file armopt wrote (invalid JSON: {error})") from None


def problem_page(folder: Path) -> Path:
    """Write ``folder/report.html`` for the plan (and tracking) in ``folder``."""
    folder = Path(folder)
    summary = _json_file(folder / "summary.json")
    held, verdict = audit_verdict(summary)
    status = summary.get("status")
    success = bool(summary.get("success"))
    facts = [
        ("status", f'<span class="{"ok" if success else "bad"}">{_e(status)}</span> ({_e(summary.get("message") or "")})'),
        ("cost (the objective)", _num(summary.get("cost"), 8)),
        ("effort: integral of tau^T tau", f"{_num(summary.get('effort'), 8)} N^2 m^2 s"),
        ("duration", f"{_num(summary.get('duration'))} s"),
        ("transcription", f"{_e(summary.get('method'))}, N = {_e(summary.get('intervals'))}"
         + (f", degree {_e(summary['degree'])}" if summary.get("degree") else "")),
        ("solver", f"{_e(summary.get('solver'))}{' (compiled functions)' if summary.get('jit') else ''}: "
         f"{_e(summary.get('iterations'))} iterations, solve {_num((summary.get('solve_time_s') or 0) * 1e3, 3)} ms"
         + (" (summed over every start of the search and its workers)" if (summary.get("search") or {}).get("mode") == "global" else "")
         + f", build {_num((summary.get('build_time_s') or 0) * 1e3, 3)} ms"),
        ("start, goal (end effector)", f"{_e(_pair(summary.get('start_xy')))} m to {_e(_pair(summary.get('goal_xy')))} m"),
        ("peak motor torques", f"{_e(_pair(summary.get('peak_torque')))} N m"),
        ("source", _e(summary.get("source") or "")),
    ]
    local, tolerance = summary.get("local_error"), summary.get("tolerance")
    accurate = local is not None and tolerance is not None and local <= tolerance
    audit = [
        ("verdict", f'<span class="{"ok" if held else "bad"}">{_e(verdict)}</span>'),
        ("local error (the accuracy criterion)",
         f'<span class="{"ok" if accurate else "bad"}">{_num(local, 3)} rad</span>, '
         f"{'within' if accurate else 'above'} the tolerance {_num(tolerance, 3)} rad (each interval integrated from its own "
         "start with the plan's torques, against the plan's polynomial; docs/accuracy.md)"),
        ("max defect", f"{_num(summary.get('max_defect'), 3)} (largest |x'_interpolant - f(x, tau)| between the nodes; "
         "rad/s and rad/s^2; a diagnostic, not judged)"),
        ("replay error at the goal", f"{_num(summary.get('replay_error'), 3)} rad (the plan's torques replayed open "
         "loop through RK4 from the start; reported, not judged: an unstable swing magnifies any error)"),
    ]
    for name, value in (summary.get("violations") or {}).items():
        audit.append((f"worst {name} excess", f"{_num(value, 3)} {UNITS.get(name, '')} (0: held)"))
    parts = [
        f"<h1>armopt: {_e(summary.get('name'))}</h1>",
        "<h2>Summary</h2><table>" + _rows(facts) + "</table>",
        "<h2>Audit</h2><table>" + _rows(audit) + "</table>",
    ]
    search = _search_section(summary.get("search"))
    if search:
        parts.append(search)
    scripts = ""
    tracking_path = folder / "tracking.json"
    if tracking_path.is_file():
        entries = _json_file(tracking_path)
        parts.append("<h2>Tracking</h2><p class=\"note\">End-effector position error against the plan after each "
                     "control tick; settle time: from the plan's end until the error stays below 1 mm.</p>")
        parts.append(_tracking_table(entries))
        chart, scripts = _zoom_chart(folder, entries, summary.get("duration"))
        parts.append(chart)
    parts.append("<h2>Figures</h2>" + _figures(folder, FIGURES))
    files = [p.name for p in sorted(folder.iterdir()) if p.suffix in (".json", ".csv", ".npz")]
    parts.append("<h2>Files</h2><p>" + ", ".join(f'<a href="{_e(f)}">{_e(f)}</a>' for f in files) + "</p>")
    path = folder / "report.html"
    write_text_atomic(path, _page(f"armopt: {summary.get('name')}", "\n".join(parts), scripts))
    return path


def _search_section(search: dict | None) -> str:
    """The search: what ran and the distinct optima it found (class, duration,
    cost on the search's mesh, the start that found each, its audit's verdict there)."""
    if not search:
        return ""
    if search.get("mode") != "global":
        return f"<h2>Search</h2><p>{_e(search.get('mode'))}: {_e(search.get('starts'))} guesses, {_e(search.get('converged'))} converged.</p>"
    if not search.get("optima"):
        return f"<h2>Search</h2><p>global search: {_e(search.get('reason') or 'no optimum found')}</p>"
    head = (f"<h2>Search</h2><p>global search: {_e(search.get('starts'))} starts ran on a {_e(search.get('coarse_intervals'))}-interval mesh, "
            f"{_e(search.get('converged'))} converged, {_e(search.get('distinct'))} distinct optima, each refined on the problem's mesh "
            f"(costs there; the plan's own cost is after its mesh refinement), best first."
            + (" The problem is mirror-symmetric: one class of each mirror pair was screened, and each optimum's mirror image,"
               " in the class named, costs the same." if search.get("mirrored") else "") + "</p>")
    rows = "".join(
        f"<tr><td>{_e(','.join(f'{v:+d}' for v in o.get('class') or []))}"
        f"{_e(' (mirror ' + ','.join(f'{v:+d}' for v in o['mirror_class']) + ')') if o.get('mirror_class') else ''}</td><td>{_num(o.get('duration'))}</td><td>{_num(o.get('cost'), 8)}</td>"
        f"<td>{_e(o.get('status'))}</td><td>{_e(o.get('verdict') or '')}</td><td>{_e(o.get('start'))}</td></tr>"
        for o in search["optima"]
    )
    return (head + "<table><tr><th>class</th><th>duration [s]</th><th>cost</th><th>status</th><th>audit on that mesh</th>"
            "<th>found by</th></tr>" + rows + "</table>")


def _pair(values) -> str:
    if not values:
        return "-"
    return "(" + ", ".join(_num(v, 4) for v in values) + ")"


BATCH_COLUMNS = ("name", "status", "cost", "effort", "duration", "iterations", "solve_time_s", "max_defect", "replay_error")
BATCH_UNITS = {"effort": "N^2 m^2 s", "duration": "s", "solve_time_s": "s", "replay_error": "rad"}
#: Past this many problems a batch page shows the first ones only (the CSV has all).
MAX_ROWS = 2000


def batch_page(folder: Path, pages: set[str] = frozenset()) -> Path:
    """Write ``folder/report.html`` for the batch in ``folder`` (``batch.csv``);
    ``pages``: the problems that have a page of their own, linked from the table."""
    from .plots import is_unreachable

    folder = Path(folder)
    with (folder / "batch.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    for i, row in enumerate(rows, start=2):  # a row longer or shorter than the header: not armopt's
        if None in row or None in row.values():
            raise ValueError(f"{folder / 'batch.csv'}: not a file armopt wrote (line {i} has "
                             f"{'more' if None in row else 'fewer'} columns than the header)")
    try:
        meta = json.loads((folder / "batch.json").read_text())
    except (OSError, ValueError):
        meta = {}
    swept = [k for k in meta.get("swept", []) if rows and k in rows[0]]
    columns = list(BATCH_COLUMNS[:2]) + swept + list(BATCH_COLUMNS[2:])
    solved = sum(r.get("success") == "True" for r in rows)
    unreachable = sum(is_unreachable(r) for r in rows)
    errors = sum(r.get("status") == "input-error" and not is_unreachable(r) for r in rows)
    failed = len(rows) - solved - unreachable - errors
    counts = (f"{len(rows)} problems: <span class=\"ok\">{solved} solved</span>, "
              f"<span class=\"{'bad' if failed else 'ok'}\">{failed} not solved</span>, {unreachable} unreachable "
              f"(skipped), {errors} input errors")
    wall = meta.get("wall_time_s")
    if wall:
        counts += f"; {_num(wall, 3)} s wall time with {_e(meta.get('jobs'))} workers"
    head = "".join(
        f'<th class="{"text" if c in ("name", "status") else ""}">{_e(c)}'
        + (f"<br>[{BATCH_UNITS[c]}]" if c in BATCH_UNITS else "") + "</th>"
        for c in columns
    )
    body = []
    for r in rows[:MAX_ROWS]:
        cells = []
        for c in columns:
            value = r.get(c, "")
            if c == "status" and is_unreachable(r):
                value = "unreachable"
            shown = _e(value) if c in ("name", "status") or c in swept else _num(value)
            if c == "name" and value in pages:
                shown = f'<a href="{_e(value)}/report.html">{_e(value)}</a>'
            kind = "text" if c in ("name", "status") else ""
            cells.append(f'<td class="{kind}" data-v="{_e(value)}">{shown}</td>')
        body.append("<tr>" + "".join(cells) + "</tr>")
    more = f'<p class="note">The first {MAX_ROWS} of {len(rows)} rows; batch.csv has them all.</p>' if len(rows) > MAX_ROWS else ""
    parts = [
        f"<h1>armopt batch: {_e(folder.name)}</h1>",
        f"<p>{counts}.</p>",
        "<h2>Maps</h2>" + _figures(folder, BATCH_FIGURES).replace(
            "No figures in this folder (run without --no-figures).", "No maps: the batch sweeps neither a goal grid nor the duration."),
        '<h2>Problems</h2><p class="note">Click a column to sort by it; click again to reverse.</p>',
        f'<div class="scroll"><table class="sortable" id="problems"><thead><tr>{head}</tr></thead><tbody>'
        + "\n".join(body) + "</tbody></table></div>" + more,
        '<p><a href="batch.csv">batch.csv</a>, <a href="batch.json">batch.json</a></p>',
    ]
    path = folder / "report.html"
    write_text_atomic(path, _page(f"armopt batch: {folder.name}", "\n".join(parts), SORT_SCRIPT))
    return path


#: A batch's problems get pages of their own up to this many (each embeds its figures).
MAX_PAGES = 50


def report(folder: Path) -> list[Path]:
    """Pages for what ``folder`` holds: a plan folder (summary.json), a batch folder
    (batch.csv, with pages for up to MAX_PAGES of its problems), or a folder of plan
    folders. Returns the pages written; raises FileNotFoundError when there is nothing."""
    folder = Path(folder)
    if (folder / "summary.json").is_file():
        return [problem_page(folder)]
    plans = sorted(p.parent for p in folder.glob("*/summary.json"))
    pages = [problem_page(p) for p in plans] if len(plans) <= MAX_PAGES or not (folder / "batch.csv").is_file() else []
    if (folder / "batch.csv").is_file():
        pages.append(batch_page(folder, {p.parent.name for p in pages}))
    else:  # a folder of batch folders too (results/ after several batches)
        for batch in sorted(p.parent for p in folder.glob("*/batch.csv")):
            pages.extend(report(batch))
    if not pages:
        raise FileNotFoundError(f"{folder}: no summary.json or batch.csv here, nor in its folders")
    if not (folder / "batch.csv").is_file():  # a folder of plans and batches: an index of its pages
        pages.append(index_page(folder, pages))
    return pages


def index_page(folder: Path, pages: list[Path]) -> Path:
    """``folder/index.html``: a link to each of ``pages`` (the reports in its folders)."""
    items = "".join(f'<li><a href="{_e(p.relative_to(folder).as_posix())}">{_e(p.parent.relative_to(folder).as_posix())}</a></li>'
                    for p in pages)
    path = folder / "index.html"
    write_text_atomic(path, _page(f"armopt: {folder.name or folder}", f"<h1>armopt: the reports in {_e(folder.name or str(folder))}</h1><ul>{items}</ul>"))
    return path
