"""Analysis of seeking laws: game constants, theorem conditions, linear stability."""
