"""``smofc sweep``: parameter and Monte Carlo studies of the lockstep simulator on Dask.

    study.py    the study file: base scenario, fixed keys, axes, seeds -> one RunSpec a run
    task.py     what a worker does with a RunSpec (the lockstep simulator) -> a table row
    engine.py   where runs go: this process, a LocalCluster, or an existing Dask scheduler
    store.py    the append-only record of finished runs (what --resume reads) and the table
    stats.py    means and confidence intervals per point
    figures.py  one- and two-axis figures
    sweep_cli.py  the command
"""
