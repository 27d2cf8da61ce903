"""The step table is right: every step, run with a config that records which sections are read,
reads exactly the sections the table declares and writes only the outputs it declares; a seed
change makes exactly the seed-reading steps stale."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from skyplan.config import SkyplanConfig, with_overrides
from skyplan.formats.depth_datasets import write_tum
from skyplan.formats.scan import read_scan
from skyplan.manifest import read_manifest
from skyplan.pipeline import STEPS, TABLE, execute, table_markdown
from skyplan.steps import init as init_step
from skyplan.workspace import Workspace
from tests.photo_scene import install_test_scene, orbit_routes, small_config

TOUCHED: set[str] = set()
PAUSED: list[bool] = []
FIELDS = frozenset(SkyplanConfig.model_fields)
FAST = {
    "planning": {"gsd_m": 0.002, "voxel_size_m": 0.25, "occupancy_voxel_m": 0.3,
                 "overlap_front": 0.6, "overlap_side": 0.5},
    "scanner": {"face_resolution_px": 64},
    "scan": {"spacing_m": 5.0, "ring_step_m": 4.0, "outer_rings": 2},
    "export": {"formats": ["dji-wpml", "qgc-plan", "kml"]},
}


class Recording(SkyplanConfig):
    """A config that notes every top-level section a step reads."""

    def __getattribute__(self, name: str):
        if name in FIELDS and not PAUSED:
            TOUCHED.add(name)
        return super().__getattribute__(name)

    def model_dump(self, *args, **kwargs):  # a whole-config dump reads every section
        if not PAUSED:
            TOUCHED.update(FIELDS)
        return super().model_dump(*args, **kwargs)

    def digest(self, *sections: str) -> str:  # the manifest's digest is not the step's reading
        PAUSED.append(True)
        try:
            return super().digest(*sections)
        finally:
            PAUSED.pop()


def _files(ws: Workspace) -> dict[str, int]:
    """Every artifact file (not manifests or logs) with its modification time."""
    skip = (ws.manifests_dir, ws.logs_dir)
    return {str(p.relative_to(ws.root)): p.stat().st_mtime_ns for p in ws.root.rglob("*")
            if p.is_file() and not any(p.is_relative_to(s) for s in skip)}


def _check(ws: Workspace, cfg: SkyplanConfig, name: str, **kwargs) -> None:
    """Run ``name`` with a recording config; compare what it read and wrote with the table."""
    step = TABLE[name]
    before = _files(ws)
    TOUCHED.clear()
    execute(name, ws, Recording.model_validate(cfg.model_dump()), **kwargs)
    declared = {k.split(".")[0] for k in step.sections} | set(step.checks)  # dotted: one key
    assert TOUCHED == declared, f"{name}: table {sorted(declared)}, read {sorted(TOUCHED)}"
    after = _files(ws)
    written = {rel for rel, t in after.items() if before.get(rel) != t}
    outs = [ws.rel(p) for p in step.output_paths(ws)]
    stray = sorted(w for w in written if not any(w == o or w.startswith(o + os.sep)
                                                 for o in outs))
    assert not stray, f"{name} wrote undeclared {stray}"
    assert written, f"{name} wrote nothing"
    man = read_manifest(ws, name)
    ins = {ws.rel(p) for p in step.input_paths(ws)}
    assert set(man["inputs"]) <= ins
    assert all(any(o == d or o.startswith(d + os.sep) for d in outs) for o in man["outputs"])
    assert sorted(man["config_sections"]) == sorted(step.sections)


@pytest.mark.slow
def test_table_matches_what_every_step_reads_and_writes(tmp_path):
    ws = Workspace(tmp_path / "ws")
    cfg = with_overrides(SkyplanConfig(), {f"{s}.{k}": v for s, kv in FAST.items()
                                           for k, v in kv.items()}, "test")
    cfg_file = tmp_path / "fast.yaml"
    from skyplan.config import save_config

    cfg_file.write_text(save_config(cfg))
    init_step.run(ws.root, cfg_file, scene="sculpture")
    cfg = ws.load_config()  # with the airports init placed beside the scene
    chain = [s.name for s in STEPS]
    for name in chain[: chain.index("export-missions") + 1]:
        _check(ws, cfg, name)

    # a seed change: exactly the steps that read the seed are stale
    seeded = cfg.model_copy(update={"seed": cfg.seed + 1})
    for name in chain[: chain.index("export-missions") + 1]:
        step = TABLE[name]
        assert step.is_fresh(ws, cfg), name
        assert step.is_fresh(ws, seeded) == ("seed" not in step.sections), name
    assert not TABLE["route"].is_fresh(ws, seeded)

    _check(ws, cfg, "baseline", pattern="orbit")

    # depth from outside: import-depth writes the scan stage
    tum = write_tum(read_scan(ws.scan_dir), tmp_path / "tum")
    other = Workspace(tmp_path / "imported")
    other.root.mkdir()
    other.save_config(cfg)
    _check(other, cfg, "import-depth", src=Path(tum))


@pytest.mark.slow
def test_table_matches_the_photo_steps(tmp_path):
    ws = Workspace(tmp_path / "ws")
    cfg = small_config(400)
    ws.root.mkdir()
    ws.save_config(cfg)
    install_test_scene(ws)
    orbit_routes(ws)
    for name in ("capture", "reconstruct", "evaluate"):
        _check(ws, cfg, name)


def test_docs_show_the_step_table():
    text = (Path(__file__).resolve().parents[1] / "docs" / "pipeline.md").read_text()
    assert table_markdown() in text, "regenerate docs/pipeline.md's step table"


def test_table_names_real_paths_and_steps():
    ws = Workspace("/ws")
    for s in TABLE.values():
        s.input_paths(ws), s.output_paths(ws)  # every name is a Workspace path
        assert set(s.sections) <= FIELDS, s.name
        assert all(a in TABLE and not TABLE[a].chain for a in s.alternatives), s.name


def test_one_mission_format_registry():
    from skyplan.config.export import ALL_FORMATS
    from skyplan.missions import FLYABLE, FORMATS, READERS, WRITERS

    assert set(FORMATS) == set(ALL_FORMATS) == set(READERS)
    assert set(WRITERS) == set(FLYABLE) == {"dji-wpml", "litchi-csv", "qgc-plan", "mavlink-wpl"}
