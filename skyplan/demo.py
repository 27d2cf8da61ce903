"""`skyplan demo`: the whole chain on a built-in scene, against traditional flight patterns.

One exploration (scan + fuse) serves every plan: it is run once in ``DIR/skyplan`` and
copied, with its manifests, into one workspace per baseline pattern, so the plans differ
only in their viewpoints. Each workspace then runs the rest of the chain and the demo ends
with the comparison table of `skyplan compare`.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from skyplan.compare import compare
from skyplan.config import PRESET_DIR
from skyplan.errors import InputError, SkyplanError
from skyplan.pipeline import execute, run_chain
from skyplan.steps import init
from skyplan.ui import console, info, is_quiet
from skyplan.workspace import Workspace, write_text

DEMO_CONFIG = PRESET_DIR / "demo.yaml"
SHARED_STEPS = ("scan", "fuse")


@dataclass
class DemoResult:
    workspaces: list[Path]
    not_flown: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    table: str = ""
    failed: dict[str, str] = field(default_factory=dict)   # plan -> "step: error line"
    errors: list[SkyplanError] = field(default_factory=list)


def _share_exploration(src: Workspace, dst: Workspace) -> None:
    """Copy the scan and voxel map (and their manifests) so dst need not fly them again."""
    for folder in (src.scan_dir, src.voxels_dir):
        target = dst.root / folder.relative_to(src.root)
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(folder, target)
    dst.manifests_dir.mkdir(parents=True, exist_ok=True)
    for step in SHARED_STEPS:
        shutil.copy2(src.manifest_path(step), dst.manifest_path(step))


def _run_plan(ws: Workspace, name: str, main_ws: Workspace, config: Path, scene: str,
              max_photos: int, result: DemoResult, say) -> None:
    """init, plan, fly and evaluate one plan (skyplan's or a baseline pattern's)."""
    init.run(ws.root, config, force=True, scene=scene)
    if name == "skyplan":
        run_chain(ws, stop="export-missions", on_step=say)
    else:
        say("share exploration")
        if "skyplan" in result.failed and not main_ws.voxels_dir.exists():
            raise InputError("no exploration to share: skyplan's scan/fuse failed",
                             str(main_ws.root), "see skyplan's error above")
        _share_exploration(main_ws, ws)
        say("baseline")
        execute("baseline", ws, ws.load_config(), pattern=name)
        run_chain(ws, start="coverage", stop="export-missions", on_step=say)
    n_views = len(ws.load_viewpoints().viewpoints)
    if n_views <= max_photos:
        run_chain(ws, start="capture", on_step=say)
    else:
        result.not_flown.append(name)
        info(f"  {name}: {n_views} photos > --max-photos {max_photos}: planned and "
             "exported, not photographed or reconstructed")


def run(root: str | Path, scene: str = "pavilion", patterns: tuple[str, ...] = ("lawnmower",
        "oblique"), config: str | Path | None = None, max_photos: int = 450) -> DemoResult:
    """Plan, fly (simulated), reconstruct and evaluate skyplan and each baseline pattern.

    Plans with more than ``max_photos`` viewpoints are planned, routed and exported but not
    photographed and reconstructed (to keep the demo to minutes); the table says so. A plan
    that fails does not stop the others: its row of the table says where it failed
    (``failed``), and the CLI exits non-zero.
    """
    root = Path(root)
    if root.exists() and any(root.iterdir()) and not (root / "skyplan").exists():
        raise InputError("folder exists and is not a skyplan demo", str(root),
                         "choose an empty or new folder")
    config = Path(config) if config else DEMO_CONFIG
    result = DemoResult(workspaces=[])
    main_ws = Workspace(root / "skyplan")
    for name in ("skyplan", *patterns):
        ws = Workspace(root / name)
        t0 = time.time()
        info(f"[bold]== {name}[/bold] ({ws.root})")
        step = ["init"]

        def say(s: str, step=step) -> None:
            step[0] = s
            info(f"  ▶ {s}")

        try:
            _run_plan(ws, name, main_ws, config, scene, max_photos, result, say)
        except SkyplanError as err:   # this plan failed: record it, run the others
            result.failed[name] = f"{step[0]}: {err.line()}"
            result.errors.append(err)
            info(f"  [red]{name} failed at {step[0]}[/red]: {err.line()}")
        result.seconds[name] = round(time.time() - t0, 1)
        result.workspaces.append(ws.root)
    cmp = compare(result.workspaces)
    cmp.status = {Workspace(p).root.name: result.failed.get(Workspace(p).root.name, "ok")
                  for p in result.workspaces}
    result.table = cmp.render("markdown")
    write_text(root / "comparison.md", result.table)
    write_text(root / "comparison.json", cmp.render("json"))
    if not is_quiet():
        console.print(cmp.render("rich"))
    return result
