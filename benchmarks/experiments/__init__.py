"""Kernel variants kept for benchmark studies, outside the package.

They import product helpers (furao.backends.warp.*), never the reverse; the product's kernel
choice never reaches them. `launch.py` runs them on a product WarpBackend's arrays.
"""
