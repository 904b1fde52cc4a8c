"""Figures shared by several tasks (no simulator imports)."""
