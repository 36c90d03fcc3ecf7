"""The problem: games, their Nash equilibria, communication graphs and their JAX operators."""
