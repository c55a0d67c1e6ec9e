"""AMS: Agility Meets Stability — one whole-body tracking policy for the Unitree G1."""

__version__ = "0.1.0"
