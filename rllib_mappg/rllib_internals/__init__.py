"""Every private attribute of RLlib (and Tune) this package touches, one module per area.

RLlib keeps some state a subclass needs without a public accessor: the learner's
parameter and optimiser tables, the env runner's episode bookkeeping and metrics
counters, a connector piece's role, Tune's env registry. Reading them anywhere else
would tie many files to one RLlib release; here each use is a named function with
a comment saying why it is needed, and each module says which RLlib release it was
checked against. After an RLlib upgrade these modules (and the private methods the
package overrides, listed in docs/architecture.md) are what to re-check;
``tests/test_rllib_internals.py`` fails where a private RLlib name is used outside
them.

- :mod:`.learner`: ``Learner``/``TorchLearner`` (parameters, optimisers, learning
  rates, off-policyness, the learner connector, checkpoint components).
- :mod:`.env_runner`: ``MultiAgentEnvRunner`` (callbacks, the initial-reset flag,
  episodes kept for metrics, the weights' sequence number, Ray metric counters,
  the env-to-module pipeline) and ``AlgorithmConfig``'s connector builders.
- :mod:`.connectors`: ``ConnectorV2`` pieces (learner or env-to-module use, the
  padding piece's sequence length).
- :mod:`.algorithm`: ``Algorithm`` (its env creator) and Tune's env registry.
- :mod:`.envs`: RLlib's ``SyncVectorMultiAgentEnv`` (which sub-envs reset next step).
"""

#: The RLlib release every module here was checked against.
CHECKED_AGAINST = "2.61.0"
