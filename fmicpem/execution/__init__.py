"""Execution and storage of batches of independent runs (issue 4).

A study runs hundreds to thousands of independent co-simulations, one per sample point theta.
:func:`run_batch` runs them in parallel on a local process pool or a Dask cluster (one code path: both are
``concurrent.futures`` executors), commits each run's row to the study folder's :class:`Store` as soon as it
ends, records a run that raises, times out or crashes its worker process as failed with its reason, and
resumes a batch that was killed without recomputing a finished run. A run's seed depends on (study seed,
run index) only (:func:`make_tasks`), so results do not depend on the executor or the number of workers.

This package is generic: it knows nothing of the master or of FMUs; the task function is the caller's.
"""

from fmicpem.execution.backends import WorkerStartError
from fmicpem.execution.batch import StudyFolderError, record_series, run_batch
from fmicpem.execution.progress import Progress, format_progress
from fmicpem.execution.store import SERIES_FORMAT, Store
from fmicpem.execution.tasks import Task, make_tasks, task_seed

__all__ = ["Progress", "SERIES_FORMAT", "Store", "StudyFolderError", "Task", "format_progress", "make_tasks",
           "record_series", "run_batch", "task_seed", "WorkerStartError"]
