"""Monte-Carlo ablation sweeps: every (variant, start) of a sweep definition, run on any
``concurrent.futures.Executor``, each finished run stored at once (an interrupted sweep resumes), then
summarised in tables and a figure and kept as data (``runs.parquet``, read by :func:`load_results`).

One module a job: :mod:`.definition` (the sweep file), :mod:`.run` (the runs), :mod:`.store` (the results),
:mod:`.summary` (tables and figure), :mod:`.replays` (replay pages of failed runs). Importing this package
is light (no experiment model, pandas or matplotlib until a function needs them).
"""

from .definition import FACTORS, NAMED_START, NUMERIC_FACTORS, Sweep, load_sweep, overrides_of, same_runs, variant_name
from .replays import write_failure_replays
from .run import SUCCESS, InlineExecutor, dask_executor, run_sweep, run_task
from .store import COLUMNS, ResultStore, load_results
from .summary import plot_sweep, start_table, summary_table, wilson, write_outputs

__all__ = ["COLUMNS", "FACTORS", "NAMED_START", "NUMERIC_FACTORS", "SUCCESS", "InlineExecutor", "ResultStore", "Sweep",
           "dask_executor", "load_results", "load_sweep", "overrides_of", "plot_sweep", "run_sweep", "run_task",
           "same_runs", "start_table", "summary_table", "variant_name", "wilson", "write_failure_replays",
           "write_outputs"]
