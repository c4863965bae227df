"""jaxgen's jitted env behind other libraries' interfaces (optional extras).

  * ``jaxgen.adapters.gymnasium_env``: ``CoverageEnv`` (a ``gymnasium.Env``: the team is one
    agent with a ``MultiDiscrete([4] * n)`` action, ``Discrete(4)`` for n = 1) and
    ``CoverageVectorEnv`` (a ``gymnasium.vector.VectorEnv`` of B envs in one jitted, vmapped
    step with same-step auto-reset). Extra: ``pip install 'jaxgen[gym]'``.
  * ``jaxgen.adapters.pettingzoo_env``: ``CoverageParallelEnv`` (a PettingZoo ``ParallelEnv``,
    one agent per robot). Extra: ``pip install 'jaxgen[pettingzoo]'``.
  * ``jaxgen.adapters.jumanji_env``: ``JumanjiCoverage``, a jumanji ``Environment`` (jittable,
    vmappable; the ``bench`` extra has jumanji).
  * ``jaxgen.adapters.jaxmarl_env``: ``JaxMARLCoverage``, a JaxMARL ``MultiAgentEnv`` (per-agent
    flat observations of a chosen observation, available actions, pool auto-reset; JaxMARL's
    wrappers run over it). Extra: ``pip install 'jaxgen[jax]'``.
  * ``jaxgen.adapters.gymnax_env``: ``GymnaxCoverage``, a gymnax ``Environment`` for one agent
    (PureJaxRL / rejax style code). Extra: ``pip install 'jaxgen[jax]'``.

Every adapter takes a registered name (``jaxgen.registered_environments()``): ``from_name`` for
the Gymnasium and PettingZoo classes, the first argument for the JAX ones.

The Gymnasium and PettingZoo adapters pass their library's own API checker (tested). Observations are numpy copies of jaxgen's
``Observation`` (grid window as uint8 0/1, features float32 in [0, 1], action mask as int8 (PettingZoo's mask dtype)).
The step is jaxgen's jitted step; the per-call host transfer is the adapter's cost (use
``CoverageVectorEnv`` with a large B, or jaxgen's own API, for throughput).
"""
