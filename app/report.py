"""The HTML report of a stored calibration (``GET /v1/calibrations/{id}/report``).

One self-contained page: inline CSS, figures as ``data:image/png;base64`` URIs (app.plots), no
script or style from the network, so it reads the same in a browser on an offline cell PC or
saved to a file. It shows what the stored calibration holds and skips what it does not:
the headline (the inliers' RMS after calibration, the outliers named by id and file line), the
summary (RMS and max before/after, reduced χ², convergence), the verdict with its checks and
any misconfiguration found, the held-out validation figures, the parameter sets tried, the
residual of every measurement before and after with the outliers marked, the x/y/z breakdown of
the residuals, the calibrated model as a download, the parameter table with standard errors,
the estimated errors with ±2σ bars, the correlation of the estimates, the observability indices
of the measured set, and the unidentifiable parameters with their dependencies.

The input is the stored calibration as ``GET /v1/calibrations/{id}`` returns it (a dict); the
keys it uses are listed in :data:`KNOWN_KEYS`. Missing or null keys are left out of the page.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from core.robot import ANGLE_FIELDS

#: Keys of the stored calibration the page reads (all optional).
KNOWN_KEYS = (
    "id",
    "created_at",
    "robot",
    "robot_id",
    "nominal",
    "nominal_robot_id",
    "estimates",
    "unidentifiable",
    "dependencies",
    "correlation",
    "parameters",
    "indices",
    "predicted_rms_mm",
    "residuals",
    "residuals_before",
    "residuals_after",
    "rms_before_mm",
    "rms_after_mm",
    "max_before_mm",
    "max_after_mm",
    "rms_after_inliers_mm",
    "validation_rms_mm",
    "validation_rms_before_mm",
    "outliers",
    "n_measurements",
    "robust",
    "sigma_scale",
    "reduced_chi2",
    "iterations",
    "converged",
    "status",
    "message",
    "elapsed_s",
    "warnings",
    "verdict",
    "findings",
    "validation",
    "model_selection",
)

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 1.5em auto;
       max-width: 1100px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.15em; margin-top: 1.6em;
     border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
.sub { color: #666; margin-top: 0; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ddd; padding: 0.25em 0.6em; text-align: right; }
th { background: #f4f4f4; } td.name, th.name { text-align: left; font-family: monospace; }
.kpi { display: flex; flex-wrap: wrap; gap: 0.8em; margin: 0.8em 0; }
.kpi div { background: #f6f8fa; border: 1px solid #e1e4e8; border-radius: 6px;
           padding: 0.5em 0.9em; min-width: 9em; }
.kpi b { display: block; font-size: 1.25em; }
.ok { color: #1a7f37; } .bad { color: #cf222e; }
.grade { display: inline-block; padding: 0.15em 0.7em; border-radius: 1em; font-weight: bold;
         color: #fff; } .grade-good { background: #1a7f37; } .grade-acceptable {
         background: #4d7c0f; } .grade-suspect { background: #9a6700; } .grade-failed {
         background: #cf222e; }
li.sev-fatal, li.sev-major { color: #cf222e; } li.sev-minor { color: #9a6700; }
li.sev-note { color: #555; } li.sev-pass { color: #1a7f37; }
img.figure { max-width: 100%; height: auto; border: 1px solid #eee; margin: 0.4em 0; }
ul.warn li { color: #9a6700; }
.headline { font-size: 1.15em; background: #f6f8fa; border-left: 4px solid #1a7f37;
            padding: 0.5em 0.9em; }
.outlier { color: #e3001b; font-weight: bold; }
a.download { display: inline-block; margin: 0.3em 0; }
footer { color: #888; font-size: 0.8em; margin-top: 2em; }
"""

# Counts the figures the browser decoded (tests read it from the DOM).
_SCRIPT = """
window.addEventListener("load", function () {
  var imgs = document.querySelectorAll("img.figure"), ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
  }
  document.body.setAttribute("data-figures-decoded", String(ok));
  document.body.setAttribute("data-figures", String(imgs.length));
});
"""


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _num(value: Any) -> float | None:
    """A finite float, or None (null, NaN, missing, not a number)."""
    if isinstance(value, bool) or value is None:
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def _fmt(value: Any, digits: int = 6) -> str:
    """``digits`` significant digits; a dash for null / NaN."""
    v = _num(value)
    return "—" if v is None else f"{v:.{digits}g}"


def _is_angle(name: str) -> bool:
    return name.rsplit(".", 1)[-1] in ANGLE_FIELDS


def _table(headers: Iterable[str], rows: Iterable[Iterable[str]], name_cols: int = 1) -> str:
    head = "".join(
        f'<th class="name">{_e(h)}</th>' if i < name_cols else f"<th>{_e(h)}</th>"
        for i, h in enumerate(headers)
    )
    body = []
    for row in rows:
        cells = "".join(
            f'<td class="name">{c}</td>' if i < name_cols else f"<td>{c}</td>"
            for i, c in enumerate(row)
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _figure_img(fig: Any, alt: str) -> str:
    from app import plots

    return f'<img class="figure" alt="{_e(alt)}" src="{plots.png_data_uri(fig)}">'


def _residual_arrays(cal: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, list[str]] | None:
    """Per-measurement residual norms before/after (mm) and ids, from what is stored."""
    res = cal.get("residuals")
    if isinstance(res, list) and res and all(isinstance(r, Mapping) for r in res):
        before = np.array([_num(r.get("before_mm")) for r in res], dtype=float)
        after = np.array([_num(r.get("after_mm")) for r in res], dtype=float)
        ids = [str(r.get("id", i)) for i, r in enumerate(res)]
        return before, after, ids
    rb, ra = cal.get("residuals_before"), cal.get("residuals_after")
    if isinstance(rb, list) and isinstance(ra, list) and rb and len(rb) == len(ra):

        def norm(v: Any) -> float:
            if isinstance(v, list):
                parts = [_num(x) for x in v]
                parts = [x for x in parts if x is not None]
                return math.sqrt(sum(x * x for x in parts)) if parts else math.nan
            x = _num(v)
            return abs(x) if x is not None else math.nan

        before = np.array([norm(v) for v in rb], dtype=float)
        after = np.array([norm(v) for v in ra], dtype=float)
        return before, after, [str(i) for i in range(len(rb))]
    return None


def _outlier_names(cal: Mapping[str, Any]) -> list[str]:
    """The flagged measurements as people find them: id, and the CSV line for uploads."""
    res = cal.get("residuals")
    if isinstance(res, list) and res and all(isinstance(r, Mapping) for r in res):
        return [
            str(r.get("id", i)) + (f" (line {r['line']})" if r.get("line") is not None else "")
            for i, r in enumerate(res)
            if r.get("outlier")
        ]
    return [str(o) for o in cal.get("outliers") or []]


def _headline(cal: Mapping[str, Any]) -> str:
    """The inliers' RMS after calibration, with what it leaves out (the outliers by name)."""
    inlier = _num(cal.get("rms_after_inliers_mm"))
    if inlier is None:
        inlier = _num(cal.get("rms_after_mm"))
    if inlier is None:
        return ""
    names = _outlier_names(cal)
    n = _num(cal.get("n_measurements"))
    text = f"Inlier RMS after calibration: <b>{_fmt(inlier, 4)} mm</b>"
    if n is not None:
        text += f" over {int(n) - len(names)} of {int(n)} measurements"
    extra = []
    if _num(cal.get("rms_after_mm")) is not None:
        extra.append(f"all measurements {_fmt(cal['rms_after_mm'], 4)} mm")
    if _num(cal.get("rms_before_mm")) is not None:
        extra.append(f"nominal model {_fmt(cal['rms_before_mm'], 4)} mm")
    if _num(cal.get("reduced_chi2")) is not None:
        extra.append(f"reduced χ² {_fmt(cal['reduced_chi2'], 3)}")
    if extra:
        text += " (" + "; ".join(extra) + ")"
    text += "."
    if names:
        text += (
            f' <span class="outlier">{len(names)} outlier(s) left out: '
            f"{_e(', '.join(names))}</span>."
        )
    return f'<p class="headline">{text}</p>'


def _download(cal: Mapping[str, Any]) -> str:
    """The calibrated model as a JSON download (a data URI: works on a saved page too)."""
    robot = cal.get("robot")
    if not isinstance(robot, Mapping) or not robot:
        return ""
    data = base64.b64encode(json.dumps(robot, indent=2).encode("utf-8")).decode("ascii")
    stem = str(cal.get("robot_id") or f"calibrated-{cal.get('id', 'robot')}")
    where = (
        f" It is stored as robot <code>{_e(cal['robot_id'])}</code>."
        if cal.get("robot_id")
        else " It is not stored as a robot (see the warnings)."
    )
    return (
        f'<p><a class="download" download="{_e(stem)}.json" '
        f'href="data:application/json;base64,{data}">Download the calibrated model '
        f"({_e(robot.get('name', 'robot'))}, Robot JSON)</a>.{where}</p>"
    )


def _axes_section(cal: Mapping[str, Any]) -> str:
    """RMS of the signed residuals along base x, y, z: inliers and all measurements."""
    res = cal.get("residuals")
    if not isinstance(res, list) or not res:
        return ""
    rows = [r for r in res if isinstance(r, Mapping) and isinstance(r.get("after_xyz_mm"), list)]
    if not rows:
        return ""
    xyz = np.array(
        [[_num(v) if _num(v) is not None else np.nan for v in r["after_xyz_mm"][:3]] for r in rows]
    )
    inlier = np.array([not r.get("outlier") for r in rows])
    table = []
    for axis, name in enumerate("xyz"):
        col = xyz[:, axis]
        seen = np.isfinite(col)
        if not seen.any():
            continue
        good = seen & inlier

        def rms(v: np.ndarray) -> float:
            return float(np.sqrt(np.mean(v**2))) if v.size else math.nan

        table.append(
            [
                name,
                str(int(seen.sum())),
                _fmt(rms(col[good]), 4),
                _fmt(rms(col[seen]), 4),
                _fmt(float(np.mean(col[good])) if good.any() else math.nan, 3),
                _fmt(float(np.max(np.abs(col[seen]))), 4),
            ]
        )
    if not table:
        return ""
    return (
        "<h2>Residuals by axis (calibrated − measured, base frame)</h2>"
        + _table(
            [
                "axis",
                "measured",
                "RMS inliers (mm)",
                "RMS all (mm)",
                "mean inliers (mm)",
                "max |·| (mm)",
            ],
            table,
        )  # fmt: skip
    )


def _kpis(cal: Mapping[str, Any]) -> str:
    items = []

    def add(label: str, key: str, unit: str = " mm") -> None:
        v = _num(cal.get(key))
        if v is not None:
            items.append(f"<div>{_e(label)}<b>{_fmt(v, 4)}{_e(unit)}</b></div>")

    add("RMS after, inliers", "rms_after_inliers_mm")
    add("RMS after, all", "rms_after_mm")
    add("RMS before", "rms_before_mm")
    add("max before", "max_before_mm")
    add("max after", "max_after_mm")
    add("predicted RMS (Cramér–Rao)", "predicted_rms_mm")
    add("validation RMS after", "validation_rms_mm")
    add("validation RMS before", "validation_rms_before_mm")
    add("reduced χ²", "reduced_chi2", "")
    if "converged" in cal and cal["converged"] is not None:
        cls, word = ("ok", "yes") if cal["converged"] else ("bad", "no")
        items.append(f'<div>converged<b class="{cls}">{word}</b></div>')
    if _num(cal.get("iterations")) is not None:
        items.append(f"<div>iterations<b>{int(float(cal['iterations']))}</b></div>")
    if _num(cal.get("n_measurements")) is not None:
        items.append(f"<div>measurements<b>{int(float(cal['n_measurements']))}</b></div>")
    return f'<div class="kpi">{"".join(items)}</div>' if items else ""


def _estimates_section(cal: Mapping[str, Any]) -> str:
    est = cal.get("estimates")
    if not isinstance(est, list) or not est:
        return ""
    rows, names, delta, std, angular = [], [], [], [], []
    for e in est:
        if not isinstance(e, Mapping) or "name" not in e:
            continue
        name = str(e["name"])
        nom, val, sd = _num(e.get("nominal")), _num(e.get("estimate")), _num(e.get("std"))
        unit = "deg" if _is_angle(name) else "mm"
        d = None if nom is None or val is None else val - nom
        ratio = None if d is None or sd is None or sd == 0 else abs(d) / sd
        rows.append([_e(name), _e(unit), _fmt(nom), _fmt(val), _fmt(d), _fmt(sd), _fmt(ratio, 3)])
        if d is not None:
            names.append(name)
            delta.append(d)
            std.append(math.nan if sd is None else sd)
            angular.append(_is_angle(name))
    out = ["<h2>Estimated parameters</h2>"]
    # The whole table in the page (no inner scroll box), so that it prints whole.
    out.append(
        _table(["parameter", "unit", "nominal", "estimate", "error", "std", "|error|/std"], rows)
    )
    if names:
        from app import plots

        fig = plots.figure_parameter_errors(
            names, np.array(delta), np.array(std), np.array(angular)
        )
        out.append(_figure_img(fig, "estimated parameter errors with 2-sigma bars"))
    corr = cal.get("correlation")
    if isinstance(corr, list) and corr and len(corr) == len(est):
        try:
            c = np.array([[_num(x) if _num(x) is not None else np.nan for x in r] for r in corr])
        except (TypeError, ValueError):
            c = None
        if c is not None and c.shape == (len(est), len(est)):
            from app import plots

            labels = [str(e.get("name", i)) for i, e in enumerate(est)]
            fig = plots.figure_correlation(labels, c)
            off = np.abs(c - np.diag(np.diag(c)))
            worst = (
                np.unravel_index(np.nanargmax(off), off.shape) if np.isfinite(off).any() else None
            )
            if worst is not None:
                out.append(
                    f"<p>Largest correlation: {_e(labels[worst[0]])} with "
                    f"{_e(labels[worst[1]])}, {_fmt(c[worst], 3)}.</p>"
                )
            out.append(_figure_img(fig, "correlation of the estimates"))
    return "".join(out)


def _residuals_section(cal: Mapping[str, Any]) -> str:
    arrays = _residual_arrays(cal)
    if arrays is None:
        return ""
    before, after, ids = arrays
    from app import plots

    out = ["<h2>Residuals per measurement</h2>"]
    out.append(
        "<p>|model − measured| of each measurement's position part, with the nominal model "
        "(before) and the calibrated one (after), mm.</p>"
    )
    res = cal.get("residuals")
    entries = [r if isinstance(r, Mapping) else {} for r in res] if isinstance(res, list) else []
    entries += [{}] * (len(ids) - len(entries))
    flagged = np.array([bool(r.get("outlier")) for r in entries[: len(ids)]], dtype=bool)
    labels = [
        ident + (f" (line {r['line']})" if r.get("line") is not None else "")
        for ident, r in zip(ids, entries, strict=False)
    ]
    figure = plots.figure_calibration_residuals(before, after, flagged, labels)
    alt = "residuals before and after"
    if flagged.any():
        alt += "; outliers marked: " + ", ".join(np.array(labels)[flagged])
    out.append(_figure_img(figure, alt))
    rows = []
    for i, ident in enumerate(ids):
        r = entries[i]
        line = "" if r.get("line") is None else _e(r["line"])
        outlier = '<span class="outlier">outlier</span>' if flagged[i] else ""
        rows.append(
            [_e(ident), line, _e(r.get("measure", "")), _fmt(before[i]), _fmt(after[i]), outlier]
        )
    out.append(
        "<details><summary>table</summary>"
        + _table(
            ["id", "line", "measure", "before (mm)", "after (mm)", "outlier"], rows, name_cols=3
        )
        + "</details>"
    )
    return "".join(out)


def _indices_section(cal: Mapping[str, Any]) -> str:
    idx = cal.get("indices")
    if not isinstance(idx, Mapping) or not idx:
        return ""
    keys = [k for k in ("O1", "O2", "O3", "O4", "O5", "logdet") if k in idx]
    if not keys:
        return ""
    out = ["<h2>Observability of the measured set</h2>"]
    out.append(
        "<p>Indices of Observa's docs/conventions.md over the estimated parameters' columns of E "
        "(O1: the seed's eq. 16; logdet: D-optimality).</p>"
    )
    out.append(_table(keys, [[_fmt(idx.get(k)) for k in keys]], name_cols=0))
    return "".join(out)


def _unidentifiable_section(cal: Mapping[str, Any]) -> str:
    names = cal.get("unidentifiable")
    if not isinstance(names, list) or not names:
        return ""
    deps = {
        str(d.get("name")): d
        for d in cal.get("dependencies") or []
        if isinstance(d, Mapping) and "name" in d
    }
    rows = []
    for n in names:
        d = deps.get(str(n))
        combo = ""
        if d is not None:
            terms = [
                f"{_fmt(c, 3)}·{_e(p)}"
                for p, c in zip(
                    d.get("combination") or [], d.get("coefficients") or [], strict=False
                )
            ]
            combo = " + ".join(terms) if terms else "no effect on these measurements"
        rows.append([_e(n), combo])
    return "<h2>Not identifiable from these measurements (kept nominal)</h2>" + _table(
        ["parameter", "moves with"], rows, name_cols=2
    )


def _verdict_section(cal: Mapping[str, Any]) -> str:
    verdict = cal.get("verdict")
    if not isinstance(verdict, Mapping) or verdict.get("grade") not in (
        "good",
        "acceptable",
        "suspect",
        "failed",
    ):
        return ""
    grade = str(verdict["grade"])
    out = [
        '<h2 id="verdict">Verdict</h2>',
        f'<p><span class="grade grade-{_e(grade)}" data-grade="{_e(grade)}">{_e(grade)}</span></p>',
    ]
    checks = [c for c in verdict.get("checks") or [] if isinstance(c, Mapping)]
    if checks:
        items = "".join(
            f'<li class="sev-{_e(c.get("severity", ""))}"><b>{_e(c.get("name", ""))}</b> '
            f"({_e(c.get('severity', ''))}): {_e(c.get('reason', ''))}</li>"
            for c in checks
        )
    else:
        items = "".join(f"<li>{_e(r)}</li>" for r in verdict.get("reasons") or [])
    out.append(f'<ul class="reasons">{items}</ul>')
    findings = [f for f in cal.get("findings") or [] if isinstance(f, Mapping)]
    if findings:
        out.append('<h3>Misconfiguration found</h3><ul class="warn">')
        out += [
            f"<li><b>{_e(f.get('code', ''))}</b>: {_e(f.get('message', ''))}</li>" for f in findings
        ]
        out.append("</ul>")
    return "\n".join(out)


def _validation_section(cal: Mapping[str, Any]) -> str:
    val = cal.get("validation")
    if not isinstance(val, Mapping):
        return ""
    source = {
        "validation": "validation measurements",
        "holdout": "held-out part of the measurements",
        "cross_validation": f"{_e(val.get('folds', ''))}-fold cross-validation",
    }.get(str(val.get("source")), _e(val.get("source", "")))
    rows = [
        ["RMS", _fmt(val.get("rms_before_mm"), 4), _fmt(val.get("rms_after_mm"), 4)],
        ["max", _fmt(val.get("max_before_mm"), 4), _fmt(val.get("max_after_mm"), 4)],
    ]
    out = [
        '<h2 id="validation">Held-out validation</h2>',
        f"<p>{source}, {_e(val.get('n_measurements', ''))} measurements not used for fitting "
        "(TCP position error, mm):</p>",
        _table(["", "before", "after"], rows),
    ]
    folds = [v for v in val.get("fold_rms_mm") or []]
    if folds:
        out.append("<p>RMS after per fold: " + ", ".join(_fmt(v, 4) for v in folds) + " mm.</p>")
    return "\n".join(out)


def _selection_section(cal: Mapping[str, Any]) -> str:
    trials = [t for t in cal.get("model_selection") or [] if isinstance(t, Mapping)]
    if len(trials) < 2:
        return ""
    rows = [
        [
            _e(t.get("action", "")),
            _e(", ".join(map(str, t.get("changed") or [])))
            if t.get("action") != "start"
            else f"{len(t.get('changed') or [])} identifiable at nominal",
            _e(t.get("n_parameters", "")),
            _fmt(t.get("criterion"), 6),
            "yes" if t.get("converged") else "no",
            "kept" if t.get("accepted") else "rejected",
        ]
        for t in trials
    ]
    return "<h2>Parameter sets tried</h2>" + _table(
        ["action", "parameters", "L", "criterion", "converged", "outcome"], rows, name_cols=2
    )


def render_calibration_report(calibration: Mapping[str, Any]) -> str:
    """The HTML page of one stored calibration.

    Parameters
    ----------
    calibration : the stored calibration as ``GET /v1/calibrations/{id}`` returns it; every key
        of :data:`KNOWN_KEYS` is optional.

    Returns
    -------
    A complete HTML5 document (str), self-contained (no network needed).
    """
    cal = calibration if isinstance(calibration, Mapping) else {}
    robot = cal.get("robot") if isinstance(cal.get("robot"), Mapping) else {}
    nominal = cal.get("nominal") if isinstance(cal.get("nominal"), Mapping) else {}
    name = robot.get("name") or "robot"
    # Named by the calibrated robot (its stored id when it has one), not by the nominal.
    shown = f"{name} ({cal['robot_id']})" if cal.get("robot_id") else name
    title = f"Calibration {cal.get('id', '')} — {shown}".strip()
    sub = []
    if cal.get("created_at"):
        sub.append(f"stored {_e(cal['created_at'])}")
    if robot.get("convention"):
        sub.append(f"convention {_e(robot['convention'])}")
    if cal.get("robot_id"):
        sub.append(f"calibrated robot {_e(cal['robot_id'])}")
    if nominal.get("name") or cal.get("nominal_robot_id"):
        words = [_e(nominal["name"])] if nominal.get("name") else []
        if cal.get("nominal_robot_id"):
            words.append(f"({_e(cal['nominal_robot_id'])})")
        sub.append("from the nominal " + " ".join(words))
    if cal.get("robust"):
        sub.append(f"loss {_e(cal['robust'])}")
    if cal.get("status"):
        sub.append(f"status {_e(cal['status'])}")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="sub">{" · ".join(sub)}</p>' if sub else "",
        _headline(cal),
        _kpis(cal),
        _download(cal),
        _verdict_section(cal),
        _validation_section(cal),
    ]
    if cal.get("message"):
        parts.append(f"<p>{_e(cal['message'])}</p>")
    warnings = [w for w in cal.get("warnings") or [] if w]
    if warnings:
        parts.append('<ul class="warn">' + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul>")
    parts += [
        _residuals_section(cal),
        _axes_section(cal),
        _estimates_section(cal),
        _indices_section(cal),
        _selection_section(cal),
        _unidentifiable_section(cal),
        "<footer>Observa calibration report. Units: mm and degrees. Figures are embedded; the "
        "page needs no network.</footer>",
        f"<script>{_SCRIPT}</script>",
        "</body></html>",
    ]
    return "\n".join(p for p in parts if p)
