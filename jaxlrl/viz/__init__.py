"""Matplotlib figures and animations (numpy in, Figure out), and the HTML run report.

Split by topic so each part stays small: ``viz.style`` (the one visual language: the
confidence colour map, pattern/hand/box colours, legends), ``viz.latent`` (latent maps,
Figures 2/3 and 5), ``viz.plan`` (the reachable area, Figure 6), ``viz.rl`` (paths and
learning curves, Figure 7), ``viz.motion`` (stick figures, two-view punch GIFs),
``viz.report`` (the self-contained ``report.html``).
"""
