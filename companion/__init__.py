"""companion: the outer loop of one aircraft (formation-companion)."""
import os

# As in sitl: small-vector numpy needs no OpenBLAS worker threads (set before numpy is
# imported by anything in the process, unless the user chose).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
