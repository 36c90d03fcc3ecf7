"""The NumPy edge: validate the arguments, run :func:`~nashseek.solve`, raise on a failed
outcome and pack the arrays (:func:`~nashseek.simulate`, :func:`~nashseek.simulate_batch`)."""
