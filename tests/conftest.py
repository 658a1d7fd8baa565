"""Test-session set-up: this process's numerical libraries run single-threaded, as every worker process's do
(:data:`fmicpem.execution.worker.THREAD_ENV`), so that a computation here and the same one on workers give
bitwise the same numbers (a multi-threaded BLAS sums in another order). It must run before numpy is
imported; importing the worker module does not import numpy. A variable the caller set is kept."""

import os

from fmicpem.execution.worker import THREAD_ENV

for _name, _value in THREAD_ENV.items():
    os.environ.setdefault(_name, _value)
