"""The one loop: the closed-loop vector field, :func:`~nashseek.solve` and the solvers.

``closed_loop`` assembles the parts into a :class:`~nashseek.ClosedLoop`; ``solve`` integrates
it (continuous time, or sampled-data with ``sample_period``) and returns a
:class:`~nashseek.Solution`; ``imex`` is the structured implicit-explicit solver of large
networks. Everything here is pure JAX: jit- and vmap-able, never raising inside a trace.
"""
