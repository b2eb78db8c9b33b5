"""Names the package's files share: module ids, train-batch columns, result and
state keys.

A leaf: it imports nothing (of the package or beyond), so an RL module, a connector
or a learner can name a column without importing the algorithm that writes it, and
no import circle can form through a constant.
"""

#: ModuleID of the one actor that all agents use with ``share_policy=True``.
SHARED_POLICY_ID = "shared_policy"
#: ModuleID of an algorithm's centralised critic inside the learner's MultiRLModule
#: (learner only: env runners never hold it).
CRITIC_MODULE_ID = "shared_critic"

#: Train-batch column of a recurrent critic's GRU state at each sequence start
#: ([B, critic_gru_hidden]), written by ``CentralisedCriticGAE``.
CRITIC_STATE_IN = "critic_state_in"
#: Train-batch column ([B] bool, B sequences or rows) of the rows the critic trains
#: on: False where the row repeats another agent's row of the same env steps
#: (same global state, targets, predictions and mask: with a shared policy
#: every agent carries a copy of the one V(s) regression). Written by
#: ``CentralisedCriticGAE``; a batch without it trains the critic on every row.
CRITIC_ROWS = "critic_rows"
#: Output column of the actor's aux-phase forward pass: V_aux(s) [B, T].
AUX_VALUES = "aux_values"

#: Top-level key of MAPPG's own per-iteration figures in the result dict.
MAPPG_RESULTS = "mappg"
#: Top-level key of MADDPG's own per-iteration figures in the result dict.
MADDPG_RESULTS = "maddpg"
#: Key under ``result["env_runners"]`` of the mean team return per episode.
TEAM_RETURN_KEY = "team_episode_return_mean"
#: Keys under ``result["evaluation"]["env_runners"]`` of one evaluation's team returns
#: and episode lengths, one entry per episode (``TeamReturnCallback``).
EVALUATION_TEAM_RETURNS_KEY = "team_episode_returns"
EVALUATION_EPISODE_LENS_KEY = "episode_lens"

#: Learner state key of the buffered aux-phase data.
AUX_BUFFER_COMPONENT = "mappg_aux_buffer"
#: Algorithm-state key of MADDPG's replay buffer (with ``store_buffer_in_checkpoints``).
REPLAY_BUFFER_STATE = "maddpg_replay_buffer"
