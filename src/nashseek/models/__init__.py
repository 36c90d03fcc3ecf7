"""The parts around a law: the plant, what the law measures, what the plant receives, and
graphs that switch over time."""

# the robot arms' names join the plants' (PLANT_KINDS: ``plants=["two_link_arm", ...]``, TOML's
# ``[plants] kinds``) wherever nashseek.models is imported
from . import robots as _robots  # noqa: E402, F401
