"""dbhl: dynamic-balance humanoid locomotion on narrow terrain (Unitree H1-2, MuJoCo)."""

__version__ = "0.1.0"
