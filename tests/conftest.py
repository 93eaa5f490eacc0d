import os

# Tests run on 2 cores beside other work; keep BLAS single-threaded so timings stay sane.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
