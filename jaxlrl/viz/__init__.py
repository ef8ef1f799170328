"""Matplotlib figures and animations (numpy in, Figure out).

Split by topic so each part stays small: ``viz.motion`` (stick figures, segmentation),
``viz.latent`` (latent maps), ``viz.rl`` (learning curves, paths, punch animations).
"""
