"""Existing engines for runs that outgrow one process: Dask sweeps (and MPI ranks)."""
