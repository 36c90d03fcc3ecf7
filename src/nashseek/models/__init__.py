"""The parts around a law: the plant, what the law measures, what the plant receives, and
graphs that switch over time."""
