"""``bench report DIR``: one self-contained HTML file per campaign, and the same figures as PNG files.

Per test and preset the controllers are overlaid as in the paper's Figs. 7-9 (angle with its
reference; electrical power), beside a zoom on the start (steps: the dead zone) or on the first
reversal (sines: the flat top). Then the metrics with each controller's change against the baseline,
the pass/fail limits, and the runs' metadata. Figures are drawn by pyqtgraph offscreen (the ``gui``
extra) and embedded as base64 PNG: the file needs no network and no other file.
"""
from __future__ import annotations

import base64
import html
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from bench.compare import COLUMNS as METRIC_COLUMNS
from bench.loop import Phase
from bench.recorder import read_signals

FIGURE_SIZE = (1400, 800)
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
REFERENCE_COLOUR = "#555555"


class ReportUnavailable(Exception):
    """The report cannot be drawn here (no Qt) or the folder holds no campaign."""


def write_report(out: Path) -> Path:
    """Write ``out/report.html`` and ``out/figures/*.png`` from ``out/summary.json``; return the HTML's path."""
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise ReportUnavailable(f"{summary_path}: no such file (is {out} a campaign's output folder?)")
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    app = _qt_app()
    figures_dir = out / "figures"
    figures_dir.mkdir(exist_ok=True)
    sections = []
    for (test, preset), runs in _groups(summary["runs"]).items():
        traces = [(run["controller"], _run_signals(out / run["dir"])) for run in runs]
        meta = _meta(out / runs[0]["dir"])
        png = figures_dir / f"{test}-{preset}.png"
        zoom = _zoom_window(meta, traces)
        _draw(app, png, f"{test} on {preset}", traces, zoom)
        sections.append(_section(summary, test, preset, png, meta, zoom[0]))
    page = _page(summary, sections, _meta(out / summary["runs"][0]["dir"]) if summary["runs"] else {})
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


# ---- data ------------------------------------------------------------------------------------------
def _groups(runs: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        if run.get("repeat", 1) == 1:  # repeats overlay nothing new; the table has every run
            groups.setdefault((run["test"], run["preset"]), []).append(run)
    return groups


def _run_signals(run_dir: Path) -> dict[str, np.ndarray]:
    signals = read_signals(run_dir / "signals.csv")
    rows = signals["phase"] == int(Phase.RUN)
    return {name: values[rows] for name, values in signals.items()}


def _meta(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "meta.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}


def _zoom_window(meta: dict[str, Any], traces: list[tuple[str, dict[str, np.ndarray]]]) -> tuple[str, float, float]:
    """Where the friction shows: after a step, or around the sine's first reversal."""
    reference = meta.get("test", {}).get("reference", {})
    kind = reference.get("type", "")
    if kind == "step":
        at = float(reference.get("at_s", 0.0))
        return "start of the step (dead zone)", at - 0.01, at + 0.15
    signals = traces[0][1] if traces else {}
    ref = signals.get("ref_deg")
    t = signals.get("test_t_s")
    if ref is not None and t is not None and len(ref) > 3:
        slope = np.sign(np.diff(ref))
        turns = np.nonzero((slope[1:] != slope[:-1]) & (slope[1:] != 0) & (t[1:-1] > 0.05))[0]
        if len(turns):
            at = float(t[turns[0] + 1])
            half = 0.1 / max(float(reference.get("frequency_hz") or 1.0), 0.05)
            return "first reversal (flat top)", at - half, at + half
    end = float(t[-1]) if t is not None and len(t) else 1.0
    return "start", 0.0, min(end, 0.5)


# ---- figures ---------------------------------------------------------------------------------------
def _qt_app() -> Any:
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    try:
        from PySide6 import QtWidgets
    except ImportError as error:
        raise ReportUnavailable(f"figures need the gui extra ({error}); pip install 'rudder-bench[gui]'") from None
    return QtWidgets.QApplication.instance() or QtWidgets.QApplication([])


def _draw(app: Any, path: Path, title: str, traces: list[tuple[str, dict[str, np.ndarray]]],
          zoom: tuple[str, float, float]) -> None:
    """2×2: angle and reference (whole test | zoom), electrical power (whole test | zoom)."""
    import pyqtgraph as pg

    pg.setConfigOptions(antialias=True, background="w", foreground="k")
    layout = pg.GraphicsLayoutWidget()
    layout.resize(*FIGURE_SIZE)
    zoom_label, z0, z1 = zoom
    layout.addLabel(title, row=0, col=0, colspan=2, size="14pt")
    panels = [
        (1, 0, "rudder angle", "°", "ref_deg", "angle_deg", None),
        (1, 1, f"rudder angle — {zoom_label}", "°", "ref_deg", "angle_deg", (z0, z1)),
        (2, 0, "electrical power", "W", None, "power_w", None),
        (2, 1, f"electrical power — {zoom_label}", "W", None, "power_w", (z0, z1)),
    ]
    for row, col, name, unit, ref_column, column, window in panels:
        plot = layout.addPlot(row=row, col=col, title=name)
        plot.setLabel("left", unit)
        plot.setLabel("bottom", "test time", "s")
        plot.showGrid(x=True, y=True, alpha=0.25)
        legend = plot.addLegend(offset=(-10, 10)) if col == 0 else None
        if ref_column is not None and traces:
            t, ref = traces[0][1]["test_t_s"], traces[0][1][ref_column]
            plot.plot(*_clip(t, ref, window), pen=pg.mkPen(REFERENCE_COLOUR, width=2, style=_dash()), name="reference")
        for index, (controller, signals) in enumerate(traces):
            colour = PALETTE[index % len(PALETTE)]
            plot.plot(*_clip(signals["test_t_s"], signals[column], window), pen=pg.mkPen(colour, width=2), name=controller)
        if window is not None:
            plot.setXRange(*window, padding=0)
        if legend is not None:
            legend.setBrush(pg.mkBrush(255, 255, 255, 200))
    layout.show()
    app.processEvents()
    image = layout.grab()
    layout.close()
    if not image.save(str(path), "PNG"):
        raise OSError(f"could not write {path}")


def _dash() -> Any:
    from PySide6 import QtCore

    return QtCore.Qt.PenStyle.DashLine


def _clip(t: np.ndarray, y: np.ndarray, window: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    if window is None:
        return t, y
    keep = (t >= window[0]) & (t <= window[1])
    return t[keep], y[keep]


# ---- HTML ------------------------------------------------------------------------------------------
def _section(summary: dict[str, Any], test: str, preset: str, png: Path, meta: dict[str, Any], zoom_label: str) -> str:
    every_run = [r for r in summary["runs"] if r["test"] == test and r["preset"] == preset]
    comparison = summary.get("comparison") or {}
    baseline = comparison.get("baseline")
    columns = [c for c in METRIC_COLUMNS if any(r["metrics"].get(c[0]) is not None for r in every_run)]
    head = "".join(f"<th>{html.escape(label)}</th>" for _, label, _ in columns)
    rows = []
    for run in every_run:
        per_test = (comparison.get("controllers", {}).get(run["controller"], {}).get(preset, {}).get("per_test", {}).get(test, {}))
        cells = []
        for key, _, fmt in columns:
            value = run["metrics"].get(key)
            text = fmt(value) if value is not None else "–"
            change = per_test.get(key)
            if change is not None and run["controller"] != baseline:
                text += f' <span class="{"better" if change > 0 else "worse"}">({change:+.0f} %)</span>'
            cells.append(f"<td>{text}</td>")
        outcome = html.escape(run["outcome"]) + (f" ({html.escape(run['trip']['reason'])})" if run.get("trip") else "")
        rep = f" rep{run['repeat']}" if run.get("repeat", 1) > 1 else ""
        rows.append(f'<tr><td>{html.escape(run["controller"])}{rep}</td><td class="{run["outcome"]}">{outcome}</td>{"".join(cells)}</tr>')
    limits = []
    for run in every_run:
        for limit in run.get("limits", []):
            bound = " ".join(f"{k} {limit[k]:g}" for k in ("min", "max") if limit.get(k) is not None)
            value = limit.get("value")
            shown = f"{value:.4g}" if isinstance(value, (int, float)) else "–"
            limits.append(f'<tr><td>{html.escape(run["controller"])}</td><td>{html.escape(limit["metric"])}</td><td>{bound}</td>'
                          f'<td>{shown}</td><td class="{"pass" if limit["passed"] else "fail"}">{"pass" if limit["passed"] else "FAIL"}</td></tr>')
    encoded = base64.b64encode(png.read_bytes()).decode("ascii")
    reference = meta.get("test", {}).get("reference", {})
    described = ", ".join(f"{k} {v}" for k, v in reference.items() if k in ("type", "amplitude_deg", "at_s", "frequency_hz", "rate_deg_s") and v)
    note = f"baseline {html.escape(baseline)}; in brackets each controller's improvement over it (positive is better)" if baseline else ""
    return f"""
<section class="test" id="{html.escape(test)}-{html.escape(preset)}">
  <h2>{html.escape(test)} <small>on {html.escape(preset)} — {html.escape(described)}</small></h2>
  <figure><img alt="{html.escape(test)} on {html.escape(preset)}: angle and power per controller" src="data:image/png;base64,{encoded}">
    <figcaption>figures/{html.escape(png.name)}: whole test on the left, zoom on the {html.escape(zoom_label)} on the right</figcaption></figure>
  <table class="metrics"><thead><tr><th>controller</th><th>outcome</th>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>
  <p class="note">{note}</p>
  {"<h3>Limits</h3><table><thead><tr><th>controller</th><th>metric</th><th>bound</th><th>value</th><th></th></tr></thead><tbody>" + "".join(limits) + "</tbody></table>" if limits else ""}
</section>"""


def _page(summary: dict[str, Any], sections: list[str], meta: dict[str, Any]) -> str:
    station = meta.get("station", {})
    bus = station.get("bus", {})
    versions = ", ".join(f"{k} {v}" for k, v in meta.get("versions", {}).items())
    facts = [
        ("campaign", f"{summary['campaign']} ({summary.get('campaign_file', '')})"),
        ("station", f"{summary.get('station', '')}: {bus.get('interface', '')} {bus.get('channel', '')}, "
                    f"period {station.get('period_s', '')} s, clock {station.get('clock', '')}"),
        ("presets", ", ".join(sorted({r["preset"] for r in summary["runs"]}))),
        ("started / finished", f"{summary.get('started', '')} / {summary.get('finished', '')}"),
        ("runs", f"{len(summary['runs'])}: " + ", ".join(f"{n} {o}" for o, n in _count(r["outcome"] for r in summary["runs"]))),
        ("DBC", f"{meta.get('dbc', {}).get('path', '')} sha256 {meta.get('dbc', {}).get('sha256', '')}"),
        ("git revision", str(meta.get("git_revision"))),
        ("versions", versions),
        ("host", str(meta.get("host", ""))),
    ]
    if summary.get("interrupted"):
        facts.append(("interrupted", str(summary["interrupted"])))
    averages = []
    comparison = summary.get("comparison") or {}
    for name, per_preset in comparison.get("controllers", {}).items():
        for preset, values in per_preset.items():
            dyn, power = values.get("dynamic_improvement_pct"), values.get("power_reduction_pct")
            averages.append(f"<tr><td>{html.escape(name)}</td><td>{html.escape(preset)}</td><td>{_pct(dyn)}</td><td>{_pct(power)}</td></tr>")
    facts_html = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in facts)
    index = "".join(f'<li><a href="#{html.escape(r["test"])}-{html.escape(r["preset"])}">{html.escape(r["test"])} on {html.escape(r["preset"])}</a></li>'
                    for r in {(r["test"], r["preset"]): r for r in summary["runs"]}.values())
    averages_html = ("<h2>Averages against the baseline</h2><table><thead><tr><th>controller</th><th>preset</th>"
                     f"<th>dynamic improvement</th><th>motor power reduction</th></tr></thead><tbody>{''.join(averages)}</tbody></table>"
                     if averages else "")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>rudder-bench report: {html.escape(summary['campaign'])}</title>
<style>{_CSS}</style></head>
<body>
<h1>rudder-bench report: {html.escape(summary['campaign'])}</h1>
<table class="facts">{facts_html}</table>
<ul class="index">{index}</ul>
{averages_html}
{"".join(sections)}
<footer>Written by <code>bench report</code>; figures also in figures/ beside this file.</footer>
</body></html>
"""


def _pct(value: float | None) -> str:
    return f"{value:+.1f} %" if value is not None else "–"


def _count(values: Iterable[str]) -> list[tuple[str, int]]:
    counts: dict[str, int] = {}
    for value in values:
        counts[value] = counts.get(value, 0) + 1
    return sorted(counts.items())


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1450px; color: #222; }
h1 { font-size: 1.6em; } h2 small { color: #666; font-weight: normal; }
table { border-collapse: collapse; margin: 0.6em 0; } th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
table.facts th { background: #f3f3f3; } table.metrics td { text-align: right; } table.metrics td:first-child { text-align: left; }
figure { margin: 0.5em 0; } img { max-width: 100%; border: 1px solid #ddd; } figcaption { color: #777; font-size: 0.85em; }
.pass { color: #1b5e20; } .fail, .trip, .error, .interrupted { color: #b71c1c; font-weight: bold; }
.better { color: #1b5e20; } .worse { color: #b71c1c; } .note { color: #555; font-size: 0.9em; }
section.test { border-top: 2px solid #eee; margin-top: 1.5em; } footer { margin-top: 2em; color: #888; font-size: 0.85em; }
"""
