"""Test-session set-up: this process's numerical libraries run single-threaded, as every worker process's do
(:func:`fmicpem.execution.worker.default_single_threaded`, before numpy is imported), so that a computation
here and the same one on workers give bitwise the same numbers. A variable the caller set is kept."""

from fmicpem.execution.worker import default_single_threaded

default_single_threaded()
