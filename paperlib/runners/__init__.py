"""How notebooks are run: one papermill run, the sweep over a cluster, the stamp of published notebooks, the CLI."""
