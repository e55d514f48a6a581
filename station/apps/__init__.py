"""The station's programs: the ``station`` command line and every subcommand, the demo, the
figures, the reports and the benchmarks.  Nothing in the library packages imports them.

Importing this package pins OpenBLAS to one thread, the one place that does so: idle BLAS
threads would spin on the second core and distort every timing the station takes (DESIGN
section 8).  NumPy reads the variable once, when it is first imported, so it must be set
before that; every program starts here (``station`` and ``python -m station.apps.report``
alike) and the processes it starts inherit it.  A value the user set is kept.

It also turns off NumPy's transparent-huge-page advice for large arrays
(``NUMPY_MADVISE_HUGEPAGE=0``, read by NumPy at import like the BLAS variable): on the
station's machines (THP "madvise" with synchronous defragmentation) the first touch of a
fresh 400 MB array, such as a 4096^2 scene's normals, took 1.6-2.4 s with the advice and
0.4-0.9 s without it, measured in the same run. A value the user set is kept here too.
"""

import os
import sys

BLAS_THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"
_before = os.environ.get(BLAS_THREADS_VARIABLE)
os.environ.setdefault(BLAS_THREADS_VARIABLE, "1")
#: NumPy's switch for ``madvise(MADV_HUGEPAGE)`` on large arrays (see above).
HUGEPAGE_VARIABLE = "NUMPY_MADVISE_HUGEPAGE"
#: The value the user gave it (None: NumPy's default), for a baseline run as a user's own.
HUGEPAGE_USER: str | None = os.environ.get(HUGEPAGE_VARIABLE)
os.environ.setdefault(HUGEPAGE_VARIABLE, "0")
#: Whether BLAS runs on one thread: the variable is 1 and NumPy was imported after it was.
BLAS_PINNED: bool = os.environ[BLAS_THREADS_VARIABLE] == "1" and (
    "numpy" not in sys.modules or _before == "1"
)
