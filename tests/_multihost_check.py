"""One process of a two-process run (launched by test_distributed): a global sum across hosts."""

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from jaxgen.distributed import batch_sharding, initialize, make_mesh

assert initialize()  # from JAXGEN_COORDINATOR / JAXGEN_NUM_PROCESSES / JAXGEN_PROCESS_ID
mesh = make_mesh()
local = np.full((2,), jax.process_index() + 1.0, np.float32)
x = jax.make_array_from_process_local_data(batch_sharding(mesh), local)
total = jax.jit(jnp.sum, out_shardings=NamedSharding(mesh, PartitionSpec()))(x)
print(f"RESULT {jax.process_index()} {jax.process_count()} {jax.device_count()} {float(total)}")
