"""Baseline and comparison commands: `baseline`, `compare`."""

from __future__ import annotations

from pathlib import Path

import typer

from skyplan.cli.common import json_option, run_step
from skyplan.ui import console, err_console, info

ORDER = 80  # after the chain's steps, before run/demo


def register(app: typer.Typer) -> None:
    @app.command()
    def baseline(
        workspace: Path = typer.Argument(..., help="workspace folder"),
        pattern: str = typer.Option(..., "--pattern", "-p",
                                    help="lawnmower | double-grid | oblique | orbit"),
        as_json: bool = json_option(),
    ) -> None:
        """Write a traditional flight pattern as WS/viewpoints.json (for comparison)."""
        res, _ = run_step("baseline", workspace, as_json, pattern=pattern)
        dropped = ", ".join(f"{k} {v}" for k, v in res.dropped.items())
        info(f"{res.pattern}: {res.n_viewpoints} viewpoints of {res.n_generated} generated "
             f"(dropped: {dropped}; geometry: {res.geometry}; stand-off {res.distance_m:.2f} m)"
             f" -> {res.path}")

    @app.command()
    def compare(
        workspaces: list[Path] = typer.Argument(..., help="workspace folders to compare"),
        json_out: Path = typer.Option(None, "--json",
                                      help="write the table as JSON here ('-': stdout)"),
        markdown_out: Path = typer.Option(None, "--markdown", help="write a Markdown table here"),
        plots: Path = typer.Option(None, "--plots", help="folder for the side-by-side plots"),
    ) -> None:
        """Side-by-side table of workspaces: images, flight, coverage, reconstruction error."""
        from skyplan import compare as step
        from skyplan.ui import emit, is_quiet

        res = step.compare(workspaces)
        to_stdout = json_out is not None and str(json_out) == "-"
        if not is_quiet():  # the table is the result: stdout, unless JSON goes there
            (err_console if to_stdout else console).print(res.to_rich())
        bad = [w for w in res.workspaces if w.error is not None]
        for w in bad[:-1]:
            err_console.print(f"error: {w.path}: {w.error}", markup=False, soft_wrap=True)
        if to_stdout:
            emit(res.json_data(), True)
        elif json_out is not None:
            res.write_json(json_out)
            info(f"JSON -> {json_out}")
        if markdown_out is not None:
            res.write_markdown(markdown_out)
            info(f"Markdown -> {markdown_out}")
        if plots is not None:
            for p in res.plot(plots):
                info(f"plot -> {p}")
        if bad:  # the last one becomes the command's error (one line, non-zero exit)
            from skyplan.errors import InputError

            raise InputError(bad[-1].error, bad[-1].path, "pass skyplan workspace folders")
