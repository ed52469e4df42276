"""report.html: one self-contained page (figures embedded as PNG data), plus the figures in plots/."""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path

from . import plots


def _figures(run, folder: Path) -> list[tuple[str, Path]]:
    folder.mkdir(parents=True, exist_ok=True)
    metrics = run.metrics
    figures = [("Task sequence (Fig. 4)", plots.timeline(run, folder / "timeline.png"))]
    oscillations = metrics["analysis"]["oscillations"]
    joint = next((e["oscillation_of"] for e in run.edits if e.get("oscillation_of")), None)
    if joint is None and oscillations:
        joint = max(oscillations, key=lambda j: max(o["amplitude"] for o in oscillations[j]))
    if joint is not None:
        figures.append((f"Scalogram of {joint} (Fig. 5)",
                        plots.scalogram_figure(run.reference.reference, run.robot, joint, oscillations.get(joint, []),
                                               folder / "scalogram.png")))
    for k, edit in enumerate(run.edits):
        if edit["task"] == "operational":
            figures.append((f"Edit “{edit['name']}” with and without (Fig. 6, 7)",
                            plots.operational_figure(run, edit, folder / f"edit_{k}.png")))
    figures.append(("ZMP and support polygon (Fig. 8)",
                    plots.zmp_figure(run, metrics["analysis"]["single_foot_zmp"], folder / "zmp.png")))
    if run.replays:
        figures.append(("MuJoCo check: reshaped motion and kinematic reference (Fig. 3b)",
                        plots.validation_figure(run, folder / "validation.png")))
    figures.append(("Fidelity: the motion's mapped bodies against the demonstration",
                    plots.fidelity_figure(run, folder / "fidelity.png")))
    if run.plan is not None:
        figures.append(("Footsteps: the plan's against the human's",
                        plots.footsteps_figure(run, folder / "footsteps.png")))
    return figures


def _table(rows: list[tuple], header: tuple | None = None) -> str:
    head = "<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>" if header else ""
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table>{head}{body}</table>"


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return "—" if value is None else str(value)


def _sections(run) -> str:
    m = run.metrics
    dyn, base = m["dynamics"], m.get("dynamics_baseline")
    keys = [k for k, v in dyn.items() if not isinstance(v, dict)]
    out = ["<h2>Dynamics</h2>", _table([(k, dyn[k]) + ((base[k],) if base else ()) for k in keys],
                                      ("metric", "edited" if base else "motion") + (("posture only",) if base else ()))]
    val = m["validation"]
    names = list(val)
    out += ["<h2>MuJoCo validation</h2>",
            "<p>The motion replayed in MuJoCo (feed-forward torques and joint servos), and the kinematic "
            "reference q* played by the servos alone (the paper's Fig. 3b).</p>",
            _table([(k,) + tuple(val[n][k] for n in names) for k in val[names[0]]], ("metric",) + tuple(names))]
    if run.edits:
        out.append("<h2>Edits and what they changed</h2>")
        for edit in m["edits"]:
            out.append(f"<h3>{html.escape(edit['name'])}</h3>")
            spec = {k: v for k, v in edit.items() if k != "effect"}
            out.append(f"<pre>{html.escape(json.dumps(spec, indent=1))}</pre>")
            effect = edit["effect"]
            rows = effect if isinstance(effect, list) else [effect]
            if rows:
                out.append(_table([tuple(r.values()) for r in rows], tuple(rows[0].keys())))
    filtering = m["analysis"]["pd_filtering"]
    out.append("<h2>Where the PD filtered the reference</h2>")
    if filtering:
        out.append(_table([(r["joint"], r["window"], r["frequency_hz"], r["reference_amplitude_rad"],
                            r["result_amplitude_rad"], r["ratio"], json.dumps(r["suggestion"])) for r in filtering],
                          ("joint", "window (s)", "f (Hz)", "q* amplitude", "result amplitude", "kept",
                           "suggested edit")))
    else:
        out.append("<p>No joint lost more than 20 % of an oscillation of q*.</p>")
    out.append("<h2>Intervals with the ZMP in one foot alone</h2>")
    zmp = m["analysis"]["single_foot_zmp"]
    out.append(_table([(i["foot"], i["start"], i["end"], i["min_margin_m"]) for i in zmp],
                      ("foot", "start (s)", "end (s)", "min margin (m)")) if zmp else "<p>None.</p>")
    r = m["retarget"]
    out += ["<h2>Retargeting</h2>", _table([("mocap", r.get("mocap")), ("frames", r["frames"]), ("fs", r["fs"]),
                                            ("position error mean (m)", r["position_error_m"]["mean"]),
                                            ("rotation error mean (deg)", r["rotation_error_deg"]["mean"]),
                                            ("from the cache", r.get("cached"))])]
    return "\n".join(out)


_STYLE = ("body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
          "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;"
          "font-size:13px;text-align:left}img{max-width:100%}pre{background:#f6f6f6;padding:6px;font-size:12px}")


def write_report(run, out: Path) -> list[Path]:
    figures = _figures(run, out / "plots")
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>dynamimic report</title>"
             f"<style>{_STYLE}</style></head><body>",
             f"<h1>dynamimic: {html.escape(run.loaded.spec.mocap)} on {html.escape(run.robot.name)}</h1>"]
    for title, path in figures:
        data = base64.b64encode(path.read_bytes()).decode()
        parts.append(f"<h2>{html.escape(title)}</h2><img alt='{html.escape(title)}' src='data:image/png;base64,{data}'>")
    parts.append(_sections(run))
    parts.append("</body></html>")
    tmp = out / "report.html.partial"
    tmp.write_text("\n".join(parts))
    os.replace(tmp, out / "report.html")
    return [p for _, p in figures] + [out / "report.html"]
