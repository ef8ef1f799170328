"""jaxlrl: reinforcement learning in the latent space of a GPDM, in JAX.

Sub-packages: :mod:`jaxlrl.motion` (ASF/AMC/BVH, FK, datasets), :mod:`jaxlrl.latent`
(GPLVM/GPDM/back-constrained GPLVM), :mod:`jaxlrl.rl` (grid MDP, batched SARSA(λ)),
:mod:`jaxlrl.pipeline` (the pipeline). Importing the package never enables float64; entry points
do (``jax.config.update("jax_enable_x64", True)``).
"""

from jaxlrl.errors import JaxlrlError

__version__ = "0.1.0"

__all__ = ["JaxlrlError", "__version__"]
