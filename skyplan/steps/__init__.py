"""One module per step; each exposes ``run(ws, cfg, ...)`` returning a small result summary."""
