"""The lockstep runner's compiled paths (numba)."""
