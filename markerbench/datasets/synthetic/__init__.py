"""Synthetic Secchi-disk generators: geometry, exact and reference renderers, datasets."""
