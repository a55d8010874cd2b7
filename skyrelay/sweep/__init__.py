"""``skyrelay sweep``: studies of many missions on Dask distributed (one row per run)."""
