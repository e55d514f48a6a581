"""The station's programs: the ``station`` command line and every subcommand, the demo, the
figures, the reports and the benchmarks.  Nothing in the library packages imports them.

Importing this package pins OpenBLAS to one thread, the one place that does so: idle BLAS
threads would spin on the second core and distort every timing the station takes (DESIGN
section 8).  NumPy reads the variable once, when it is first imported, so it must be set
before that; every program starts here (``station`` and ``python -m station.apps.report``
alike) and the processes it starts inherit it.  A value the user set is kept.
"""

import os
import sys

BLAS_THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"
_before = os.environ.get(BLAS_THREADS_VARIABLE)
os.environ.setdefault(BLAS_THREADS_VARIABLE, "1")
#: Whether BLAS runs on one thread: the variable is 1 and NumPy was imported after it was.
BLAS_PINNED: bool = os.environ[BLAS_THREADS_VARIABLE] == "1" and (
    "numpy" not in sys.modules or _before == "1"
)
