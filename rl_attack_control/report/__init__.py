"""Figures and the HTML page of a run log (matplotlib)."""
