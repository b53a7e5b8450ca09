"""Test-session settings.

The suite is many small linear-algebra problems on a 2-core machine: a multi-threaded
BLAS spends more time handing work between its threads than it saves there (measured:
the ident tests take 55 s with two OpenBLAS threads and 21 s with one under load). The
limit is set here, before numpy is first imported, so it also reaches the worker
processes that campaign tests spawn; an explicit setting in the environment wins.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
