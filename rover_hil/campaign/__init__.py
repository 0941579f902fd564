"""Campaigns: many runs of the harness over controllers, slopes, soils, scenarios, seeds
and faults, on a Dask cluster, into one Parquet table and a report.

`spec` reads a campaign file, `runs` turns it into runs (keys, seeds), `execute` runs one
on a worker (over a pty, CAN, or in process: `in_process`), `table` keeps the results,
`engine` runs a campaign on Dask, `report` writes report.md and its plots.
"""
