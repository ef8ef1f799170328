"""jaxlrl.runtime.release_compiled_programs: compiled programs hold memory mappings until
JAX's caches drop them, and the release drops them once past its share of the limit."""

import sys

import jax
import jax.numpy as jnp
import pytest

from jaxlrl import runtime


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc (Linux)")
def test_release_drops_the_mappings_of_compiled_programs_only_past_its_share():
    assert runtime.memory_maps() is not None
    fns = [jax.jit(lambda x, i=i: jnp.sin(x) * i + jnp.cos(x) ** 2) for i in range(40)]
    for i, f in enumerate(fns):
        f(jnp.ones(i + 3)).block_until_ready()
    held, limit = runtime.memory_maps()
    assert 0 < held < limit
    assert runtime.release_compiled_programs(share=1.0) is False
    assert runtime.memory_maps()[0] >= held - 10  # nothing dropped below the share
    assert runtime.release_compiled_programs(share=0.0) is True
    # 40 programs of about six mappings each are gone, though the functions still exist
    assert runtime.memory_maps()[0] < held - 100
    assert float(fns[5](jnp.ones(8))[0]) == pytest.approx(
        float(jnp.sin(1.0) * 5 + jnp.cos(1.0) ** 2)
    )
