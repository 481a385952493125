"""hgjax: batched haptic grasp search in MuJoCo-MJX."""

__version__ = "0.1.0"
