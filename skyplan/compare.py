"""`skyplan compare`: workspaces side by side — images, flight, coverage, reconstruction.

:func:`compare` reads each workspace's artifacts (``viewpoints.json``, ``routes.json``,
``coverage/report.json``, ``eval/report.json``, ``images/poses.json``) and returns a
:class:`CompareResult` that renders as a rich table, Markdown or JSON and draws the plots.
Missing parts are ``None`` (shown as "—"); a path that is not a workspace gives an error
line instead of a column. Coverage on the ground truth comes from the coverage report when it
was computed from the current viewpoints, else it is computed here with
``skyplan.geometry.coverage.coverage_on_mesh`` (when the ground-truth mesh exists).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skyplan.errors import InputError, SkyplanError
from skyplan.formats.images import read_poses
from skyplan.geometry.coverage import coverage_on_mesh
from skyplan.manifest import read_manifest
from skyplan.scenes import load_scene
from skyplan.workspace import Workspace, file_digest, read_json, write_json, write_text

DASH = "—"
# Region labels reported per workspace when the scene has them (others go to JSON only).
KEY_REGIONS = ("facade", "eave_underside", "courtyard_facade", "overhang_underside", "roof",
               "sculpture", "column")


@dataclass
class WorkspaceSummary:
    """Everything compare knows of one workspace (``None`` = not available)."""

    name: str
    path: str
    error: str | None = None
    source: str | None = None
    n_images: int | None = None
    n_captured: int | None = None
    flight_length_m: float | None = None
    makespan_s: float | None = None
    n_sorties: int | None = None
    drone_time_s: dict[str, float] = field(default_factory=dict)
    coverage: dict[str, Any] | None = None  # gt surface: frac_ge1, frac_ge3, frac_h_ge3, ...
    coverage_source: str | None = None  # "report", "computed"
    per_region: dict[str, dict[str, float]] = field(default_factory=dict)
    evaluation: dict[str, Any] | None = None
    histogram: dict[str, list[float]] | None = None
    notes: list[str] = field(default_factory=list)
    heat: dict[str, Any] | None = field(default=None, repr=False)  # heat-map cache

    def structure(self) -> dict[str, float]:
        """Area-weighted coverage of every labelled region but the ground and hidden ones
        (the scene's structure: what a plan is for), from ``per_region``."""
        from skyplan.scenes import HIDDEN_LABELS

        regs = [v for k, v in self.per_region.items()
                if k not in ("ground", *HIDDEN_LABELS) and v.get("area_m2")]
        area = sum(v["area_m2"] for v in regs)
        if not regs or area <= 0:
            return {}
        return {key: sum(v["area_m2"] * v[key] for v in regs) / area
                for key in ("frac_ge1", "frac_ge3", "frac_h_ge3")
                if all(v.get(key) is not None for v in regs)} | {"area_m2": area}

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "path": self.path, "error": self.error, "source": self.source,
            "n_images": self.n_images, "n_captured": self.n_captured,
            "flight_length_m": self.flight_length_m, "makespan_s": self.makespan_s,
            "n_sorties": self.n_sorties, "drone_time_s": self.drone_time_s,
            "coverage": self.coverage, "coverage_source": self.coverage_source,
            "per_region": self.per_region, "structure": self.structure() or None,
            "evaluation": self.evaluation,
            "histogram": self.histogram, "notes": self.notes,
        }


def _fmt_num(v: Any, kind: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return DASH
    if kind == "int":
        return str(int(v))
    if kind == "pct":
        return f"{100.0 * float(v):.1f} %"
    if kind == "m":
        return f"{float(v):.1f} m"
    if kind == "mm":
        return f"{1000.0 * float(v):.1f} mm"
    if kind == "min":
        return f"{float(v) / 60.0:.1f} min"
    if kind == "frac":
        return f"{float(v):.3f}"
    return str(v)


@dataclass
class CompareResult:
    """The comparison; ``rows()`` is the table (metric label + one cell per workspace)."""

    workspaces: list[WorkspaceSummary]
    created_at: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    status: dict[str, str] | None = None  # workspace name -> "ok" or where it failed (demo)

    @property
    def valid(self) -> list[WorkspaceSummary]:
        return [w for w in self.workspaces if w.error is None]

    def error_lines(self) -> list[str]:
        return [f"{w.path}: {w.error}" for w in self.workspaces if w.error is not None]

    def _regions(self) -> list[str]:
        present = {r for w in self.valid for r in w.per_region}
        return [r for r in KEY_REGIONS if r in present]

    def _drones(self) -> list[str]:
        seen: list[str] = []
        for w in self.valid:
            seen += [d for d in w.drone_time_s if d not in seen]
        return seen

    def rows(self) -> list[tuple[str, list[str]]]:
        """(label, cells) per metric, one cell per valid workspace."""
        ws = self.valid

        def row(label: str, getter, kind: str) -> tuple[str, list[str]]:
            return label, [_fmt_num(getter(w), kind) for w in ws]

        cov = lambda key: lambda w: (w.coverage or {}).get(key)  # noqa: E731
        ev = lambda key: lambda w: (w.evaluation or {}).get(key)  # noqa: E731
        out = [("status", [self.status.get(w.name, "ok") if self.status else "ok"
                           for w in ws])] if self.status else []
        out += [
            ("plan", [w.source or DASH for w in ws]),
            row("images (viewpoints)", lambda w: w.n_images, "int"),
            row("photos captured", lambda w: w.n_captured, "int"),
            row("total flight length", lambda w: w.flight_length_m, "m"),
        ]
        for d in self._drones():
            out.append(row(f"flight time {d}", lambda w, d=d: w.drone_time_s.get(d), "min"))
        out += [
            row("fleet makespan", lambda w: w.makespan_s, "min"),
            row("sorties", lambda w: w.n_sorties, "int"),
            row("GT covered, >= 1 view", cov("frac_ge1"), "pct"),
            row("GT covered, >= 3 views", cov("frac_ge3"), "pct"),
            row("GT reconstructable, h >= 3", cov("frac_h_ge3"), "pct"),
        ]
        st = lambda key: lambda w: w.structure().get(key)  # noqa: E731
        out += [
            row("structure, >= 1 view", st("frac_ge1"), "pct"),
            row("structure, >= 3 views", st("frac_ge3"), "pct"),
            row("structure, h >= 3", st("frac_h_ge3"), "pct"),
        ]
        for r in self._regions():
            out.append(row(f"{r}: >= 3 views", lambda w, r=r: w.per_region.get(r, {}).get(
                "frac_ge3"), "pct"))
        out += [
            row("images registered (SfM)", ev("registered_images"), "int"),
            row("error median", ev("error_median_m"), "mm"),
            row("error p90", ev("error_p90_m"), "mm"),
            row("accuracy", ev("accuracy"), "pct"),
            row("completeness", ev("completeness"), "pct"),
            row("F-score", ev("fscore"), "frac"),
            row("structure: accuracy", ev("structure_accuracy"), "pct"),
            row("structure: completeness", ev("structure_completeness"), "pct"),
            row("structure: F-score", ev("structure_fscore"), "frac"),
        ]
        return out

    def headers(self) -> list[str]:
        return [w.name for w in self.valid]

    # renderers --------------------------------------------------------------------------
    def render(self, fmt: str = "rich"):
        """The table as a rich ``Table`` (``"rich"``), Markdown text or JSON text."""
        if fmt == "rich":
            return self.to_rich()
        if fmt == "markdown":
            return self.to_markdown()
        if fmt == "json":
            import json

            return json.dumps(_clean(self.to_dict()), indent=1)
        raise InputError(f"unknown table format '{fmt}'", "render", "use rich, markdown or json")

    def to_rich(self):
        from rich.table import Table

        table = Table(title="skyplan compare", show_lines=False)
        table.add_column("metric", style="bold")
        for h in self.headers():
            table.add_column(h, justify="right")
        for label, cells in self.rows():
            table.add_row(label, *cells)
        notes = [f"{w.name}: {n}" for w in self.valid for n in w.notes]
        if notes:
            table.caption = "\n".join(notes)
        return table

    def to_markdown(self) -> str:
        heads = ["metric", *self.headers()]
        lines = ["| " + " | ".join(heads) + " |",
                 "|" + "|".join(["---"] + ["---:"] * (len(heads) - 1)) + "|"]
        for label, cells in self.rows():
            lines.append("| " + " | ".join([label, *cells]) + " |")
        for w in self.valid:
            lines += [f"\n- {w.name}: {n}" for n in w.notes]
        for e in self.error_lines():
            lines.append(f"\n- error: {e}")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        return {"format": "skyplan-compare", "version": 1, "created_at": self.created_at,
                "workspaces": [w.to_dict() for w in self.workspaces],
                "table": {"headers": ["metric", *self.headers()],
                          "rows": [[label, *cells] for label, cells in self.rows()]}}

    def json_data(self) -> dict[str, Any]:
        """:meth:`to_dict` with non-finite numbers as null (what ``--json`` writes)."""
        return _clean(self.to_dict())

    def write_json(self, path: str | Path) -> None:
        write_json(path, self.json_data())

    def write_markdown(self, path: str | Path) -> None:
        write_text(path, self.to_markdown())

    def plot(self, folder: str | Path) -> list[Path]:
        """Error distributions on one axis and coverage heat-maps side by side (PNG)."""
        from skyplan.plots import plot_coverage, plot_errors

        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise InputError("--plots names an existing file; it takes a folder", str(folder),
                             "pass a new or existing folder for the plots")
        folder.mkdir(parents=True, exist_ok=True)
        out = []
        p = plot_errors(self.valid, folder / "error_distribution.png")
        if p is not None:
            out.append(p)
        p = plot_coverage(self.valid, folder / "coverage_heatmaps.png")
        if p is not None:
            out.append(p)
        return out


def _clean(obj: Any) -> Any:
    """JSON-safe copy (NaN/inf -> None, numpy -> python)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _num(d: dict, key: str) -> float | None:
    v = d.get(key)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


# collecting ---------------------------------------------------------------------------
def _viewpoints_part(ws: Workspace, s: WorkspaceSummary):

    if not ws.viewpoints.exists():
        return None
    vs = ws.load_viewpoints()
    s.source = vs.source
    s.n_images = len(vs.viewpoints)
    return vs


def _routes_part(ws: Workspace, s: WorkspaceSummary) -> None:

    if not ws.routes.exists():
        return
    r = ws.load_routes()
    s.flight_length_m = float(sum(d.length_m for d in r.drones))
    s.makespan_s = float(r.makespan_s)
    s.n_sorties = int(sum(len(d.sorties) for d in r.drones))
    s.drone_time_s = {d.id: float(d.duration_s) for d in r.drones}


def _captured_part(ws: Workspace, s: WorkspaceSummary) -> None:
    if ws.poses.exists():
        s.n_captured = len(read_poses(ws.poses))


def _coverage_report_is_current(ws: Workspace) -> bool | None:
    """True/False when the coverage manifest records the viewpoints digest; None if unknown."""
    man = read_manifest(ws, "coverage")
    if not man or not ws.viewpoints.exists():
        return None
    rel = ws.rel(ws.viewpoints)
    digest = man.get("inputs", {}).get(rel)
    if digest is None:
        return None
    return digest == file_digest(ws.viewpoints)


def _set_coverage(s: WorkspaceSummary, surf: dict, source: str) -> None:
    s.coverage = {k: _num(surf, k) for k in ("area_m2", "n_samples", "frac_ge1", "frac_ge3",
                                             "frac_h_ge3")}
    s.coverage_source = source
    s.per_region = {str(lab): {k: _num(v, k) for k in ("area_m2", "frac_ge1", "frac_ge3",
                                                       "frac_h_ge3") if k in v}
                    for lab, v in (surf.get("per_region") or {}).items() if isinstance(v, dict)}


def _coverage_part(ws: Workspace, s: WorkspaceSummary, vs, cfg) -> None:
    report = ws.coverage_report
    current = _coverage_report_is_current(ws)
    gt = None
    if report.exists():
        gt = (read_json(report, "coverage report").get("surfaces") or {}).get("gt")
    if gt is not None and current is not False:
        _set_coverage(s, gt, "report")
        return
    if vs is None or not ws.gt_mesh.exists():
        if gt is not None:  # stale, and nothing to recompute it with
            _set_coverage(s, gt, "report (stale)")
            s.notes.append("coverage report predates the current viewpoints")
        return
    sc = load_scene(ws)
    _set_coverage(s, coverage_on_mesh(sc.vertices, sc.triangles, sc.labels,
                                      list(sc.label_names), vs, cfg), "computed")


def _eval_part(ws: Workspace, s: WorkspaceSummary) -> None:
    path = ws.eval_report
    if not path.exists():
        return
    rep = read_json(path, "evaluation report")
    s.evaluation = {k: _num(rep, k) for k in (
        "tau_m", "error_mean_m", "error_median_m", "error_p90_m", "accuracy", "completeness",
        "fscore", "registered_images", "captured_images", "mean_reprojection_error_px")}
    st = rep.get("structure") if isinstance(rep.get("structure"), dict) else {}
    s.evaluation |= {f"structure_{k}": _num(st, k) for k in ("accuracy", "completeness", "fscore")}
    hist = rep.get("histogram")
    if isinstance(hist, dict) and "bin_edges_m" in hist and "counts" in hist:
        s.histogram = {"bin_edges_m": [float(x) for x in hist["bin_edges_m"]],
                       "counts": [float(x) for x in hist["counts"]]}


def summarize(path: str | Path) -> WorkspaceSummary:
    """One workspace's summary; a non-workspace gives ``error``, broken parts give notes."""
    path = Path(path)
    s = WorkspaceSummary(name=path.name or str(path), path=str(path))
    ws = Workspace(path)
    if not path.is_dir() or not ws.config_path.exists():
        s.error = "not a skyplan workspace (no skyplan.yaml)"
        return s
    try:
        cfg = ws.load_config()
    except SkyplanError as err:
        s.error = f"unreadable workspace config ({err.line()})"
        return s
    vs = None
    try:
        vs = _viewpoints_part(ws, s)
    except InputError as err:
        s.notes.append(f"viewpoints: {err.line()}")
    for part in (_routes_part, _captured_part, _eval_part):
        try:
            part(ws, s)
        except InputError as err:
            s.notes.append(f"{part.__name__.strip('_').replace('_part', '')}: {err.line()}")
    try:
        _coverage_part(ws, s, vs, cfg)
    except InputError as err:
        s.notes.append(f"coverage: {err.line()}")
    return s


def compare(workspaces: list[Path]) -> CompareResult:
    """Summaries of the given workspaces, in order (duplicate names get their full path)."""
    if not workspaces:
        raise InputError("no workspace given", "compare", "pass one or more workspace folders")
    rows = [summarize(p) for p in workspaces]
    names = [r.name for r in rows]
    for r in rows:
        if names.count(r.name) > 1:
            r.name = r.path
    return CompareResult(workspaces=rows)


def load_compare_json(path: str | Path) -> dict[str, Any]:
    """Read a JSON written by :meth:`CompareResult.write_json`."""
    data = read_json(path, "comparison")
    if data.get("format") != "skyplan-compare":
        raise InputError("not a skyplan comparison", str(path), "write it with `skyplan compare`")
    return data


__all__ = ["CompareResult", "WorkspaceSummary", "compare", "summarize", "load_compare_json"]
