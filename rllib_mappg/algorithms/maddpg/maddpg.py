"""MADDPG (Lowe et al. 2017) on the package's envs and env runners: config and
algorithm.

Decentralised deterministic actors on local observations (Gumbel-softmax for
Discrete actions, tanh + Gaussian exploration noise for Box actions), one
centralised critic Q_i(s, a_1..a_n) on the global state and the joint action, target
networks with Polyak averaging, and a replay buffer of joint transitions. The
MAPPG paper's MADDPG baseline follows EPyMARL; the defaults here are EPyMARL's
``src/config/algs/maddpg.yaml`` values except the actor's width (the paper's
footnote 1: 2 x 400; see ``tuned_examples/maddpg_*.yaml``).
"""

from __future__ import annotations

import math
import time
from typing import Any, Dict, List, Optional, Type

import gymnasium as gym
import numpy as np
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig, NotProvided
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    LEARNER_RESULTS,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
)

from rllib_mappg.algorithm_common import (
    LocalEvaluationMixin,
    VerifiedCheckpointMixin,
    sample_env_steps,
)
from rllib_mappg.config_ranges import COMMON_RANGES, Range, check_ranges
from rllib_mappg.memory_estimate import (
    LEARNER_PARAM_COPIES,
    NetworkPart,
    action_head_sizes,
    flat_size,
    mlp_params,
    space_bytes,
)
from rllib_mappg.multi_agent_config import MultiAgentEnvConfigMixin
from rllib_mappg.names import CRITIC_MODULE_ID, MADDPG_RESULTS, REPLAY_BUFFER_STATE  # noqa: F401 (re-exported)
from rllib_mappg.rllib_internals import learner as rllib_learner
from rllib_mappg.replay_buffers import (
    JointTransitionBuffer,
    action_dim,
    episodes_to_joint_transitions,
)
from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module import MADDPG_MODEL_DEFAULTS, maddpg_model_config



#: Allowed values of MADDPG's own options (RLlib's: ``config_ranges.COMMON_RANGES``).
MADDPG_RANGES = {
    "env_steps_per_iteration": Range("int", low=1),
    "updates_per_iteration": Range("int", low=0),
    "learning_starts": Range("int", low=0),
    "replay_buffer_capacity": Range("int", low=1),
    "store_buffer_in_checkpoints": Range("bool"),
    "tau": Range("float", low=0, high=1, low_open=True),
    "reg": Range("float", low=0),
    "gumbel_temperature": Range("float", low=0, low_open=True),
    "standardise_rewards": Range("bool"),
    # The noise's log-std is its log.
    "exploration_noise_std": Range("float", low=0, low_open=True),
    "exploration_noise_final_std": Range("float", low=0, low_open=True),
    "exploration_noise_anneal_timesteps": Range("int", low=1),
}


class MADDPGConfig(MultiAgentEnvConfigMixin, AlgorithmConfig):
    """Config for :class:`MADDPG`.

    Sampling and updates (units: env steps = joint steps of all agents):
        env_steps_per_iteration (1600): env steps sampled per training iteration,
            over all env runners (2 x 32 envs x 25 steps).
        updates_per_iteration (64): gradient steps (critic, then actors, then the
            targets' Polyak step) per iteration once ``learning_starts`` is reached;
            64 per 1600 steps is EPyMARL's one update per 25-step episode.
        train_batch_size_per_learner (400): joint transitions per gradient step,
            drawn uniformly from the buffer (EPyMARL: 16 episodes x 25 steps).
        learning_starts (400): env steps in the buffer before the first update.
        replay_buffer_capacity (1_250_000): joint transitions kept (EPyMARL: 50,000
            episodes x 25 steps); the oldest go first.
        store_buffer_in_checkpoints (False): also save the buffer's contents in
            checkpoints (large: up to capacity rows), so a restored run resumes
            with it instead of refilling from empty.
        seed: also seeds the buffer's sampling.

    Losses:
        lr (5e-4): Adam step size of the actors and of the critic (EPyMARL).
        gamma (0.99), tau (0.01): Polyak rate of the target networks.
        grad_clip (10.0): global-norm clip per optimizer (EPyMARL's grad_norm_clip).
        reg (0.001): weight of mean(raw actor outputs^2) in the actor loss
            (EPyMARL's logit regulariser).
        gumbel_temperature (1.0): of the straight-through Gumbel-softmax through
            which the actor loss reaches Discrete actors.
        standardise_rewards (True): rewards standardised by a running mean/std.
        exploration_noise_std (0.1) -> exploration_noise_final_std (0.1) over
            exploration_noise_anneal_timesteps (1_000_000) env steps, linearly:
            std of the Gaussian noise on Box actions in [-1, 1] units (before
            scaling to the space). Discrete actors explore by sampling their
            categorical (the forward value of a hard Gumbel-softmax sample).

    Actors and env runners: share_policy (True; one actor for all agents, as the
    paper does on MPE; False: one actor per agent), ``model_config`` keys
    ``actor_hidden`` ([400, 400]), ``critic_hidden`` ([128, 128]), ``activation``
    ("relu"); use_lean_env_runner (True) and torch_threads_per_learner (1) as
    ``MAPPGConfig``. With ``num_learners`` >= 2 every learner draws its own
    ``train_batch_size_per_learner`` rows per update and the gradients are averaged
    (an update then sees num_learners x that many transitions).
    """

    serves_multi_discrete_actions = False

    def __init__(self, algo_class: Optional[Type[Algorithm]] = None):
        super().__init__(algo_class=algo_class or MADDPG)
        self._set_centralised_critic_defaults()
        self.lr = 5e-4
        self.gamma = 0.99
        self.train_batch_size_per_learner = 400
        self.torch_threads_per_learner = 1
        self.env_steps_per_iteration = 1600
        self.updates_per_iteration = 64
        self.learning_starts = 400
        self.replay_buffer_capacity = 1_250_000
        self.store_buffer_in_checkpoints = False
        self.tau = 0.01
        self.reg = 0.001
        self.gumbel_temperature = 1.0
        self.standardise_rewards = True
        self.exploration_noise_std = 0.1
        self.exploration_noise_final_std = 0.1
        self.exploration_noise_anneal_timesteps = 1_000_000

    @override(AlgorithmConfig)
    def training(
        self,
        *,
        share_policy: bool = NotProvided,
        env_steps_per_iteration: int = NotProvided,
        updates_per_iteration: int = NotProvided,
        learning_starts: int = NotProvided,
        replay_buffer_capacity: int = NotProvided,
        store_buffer_in_checkpoints: bool = NotProvided,
        tau: float = NotProvided,
        reg: float = NotProvided,
        gumbel_temperature: float = NotProvided,
        standardise_rewards: bool = NotProvided,
        exploration_noise_std: float = NotProvided,
        exploration_noise_final_std: float = NotProvided,
        exploration_noise_anneal_timesteps: int = NotProvided,
        use_lean_env_runner: bool = NotProvided,
        torch_threads_per_learner: Optional[int] = NotProvided,
        **kwargs,
    ) -> "MADDPGConfig":
        """Sets MADDPG's training options (see the class docstring for each one)."""
        super().training(**kwargs)
        self._set_options(dict(locals()))
        return self

    @property
    @override(AlgorithmConfig)
    def total_train_batch_size(self) -> int:
        # RLlib sizes rollout fragments ("auto") from this: one iteration's sample.
        return int(self.env_steps_per_iteration)

    def noise_std(self, env_steps: float) -> float:
        """Exploration noise std after ``env_steps`` (linear schedule)."""
        frac = min(1.0, max(0.0, env_steps / max(1, self.exploration_noise_anneal_timesteps)))
        return self.exploration_noise_std + frac * (
            self.exploration_noise_final_std - self.exploration_noise_std)

    def _memory_sizes(self, obs_spaces):
        # A joint transition holds every agent's local observation and the global
        # state once, each also for the next step (JointTransitionBuffer).
        spaces = list(obs_spaces.values())
        row = sum(space_bytes(s["obs"]) for s in spaces)
        if spaces:
            row += space_bytes(spaces[0]["state"])
        return int(self.env_steps_per_iteration), 2 * int(self.replay_buffer_capacity) * row

    def _network_sizes(self, obs_spaces, act_spaces):
        cfg = maddpg_model_config(self.user_model_config())
        actor_hidden, critic_hidden = list(cfg["actor_hidden"]), list(cfg["critic_hidden"])
        groups = self._actor_groups(list(obs_spaces))
        batch = int(self.train_batch_size_per_learner)
        actor_params = floats = 0
        for aids in groups.values():
            obs_dim = flat_size(obs_spaces[aids[0]]["obs"])
            out = action_head_sizes(act_spaces[aids[0]])[0]
            actor_params += mlp_params(obs_dim, actor_hidden, out)
            floats += batch * len(aids) * (obs_dim + sum(actor_hidden) + out)
        agents = list(obs_spaces)
        # Q_i(s, a_1..a_n, one-hot i): one critic row per agent and transition.
        critic_in = (flat_size(obs_spaces[agents[0]]["state"])
                     + sum(action_dim(s) for s in act_spaces.values()) + len(agents))
        floats += batch * len(agents) * (critic_in + sum(critic_hidden) + 1)
        copies = LEARNER_PARAM_COPIES + 1
        copies_what = "weights, target network, gradients, Adam's two moments"
        owner = "the actor's" if len(groups) == 1 else f"the {len(groups)} actors'"
        parts = [
            NetworkPart(f"{owner} layers (actor_hidden {actor_hidden})", actor_params, copies,
                        copies_what, True, "model_config actor_hidden"),
            NetworkPart(f"the critic's layers (critic_hidden {critic_hidden})",
                        mlp_params(critic_in, critic_hidden, 1), copies, copies_what, False,
                        "model_config critic_hidden"),
        ]
        return parts, floats, f"{batch * len(agents):,} rows of {batch:,} joint transitions"

    def _check_model_config(self, model_config: Dict[str, Any]) -> None:
        maddpg_model_config(model_config)

    def _check_own_options(self) -> None:
        check_ranges(self, COMMON_RANGES, type(self).__name__)
        check_ranges(self, MADDPG_RANGES, type(self).__name__)

    @override(AlgorithmConfig)
    def get_default_rl_module_spec(self) -> RLModuleSpec:
        from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module import MADDPGActorTorchRLModule

        return RLModuleSpec(module_class=MADDPGActorTorchRLModule)

    @override(AlgorithmConfig)
    def get_default_learner_class(self):
        from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_learner import MADDPGTorchLearner

        return MADDPGTorchLearner

    @property
    @override(AlgorithmConfig)
    def _model_config_auto_includes(self) -> Dict[str, Any]:
        return super()._model_config_auto_includes | MADDPG_MODEL_DEFAULTS

    def agent_layout(self, spaces: Optional[Dict[str, Any]] = None):
        """(agent ids in the critic's order, their module ids, action spaces)."""
        from rllib_mappg.connectors.agent_order import agent_order

        agents, _, act_spaces = self._check_env_spaces()
        ordered = agent_order(agents)
        modules = [self.policy_mapping_fn(a, None) for a in ordered]
        return ordered, modules, [act_spaces[a] for a in ordered]

    def _critic_module_spec(self, actor_spec: RLModuleSpec) -> RLModuleSpec:
        from rllib_mappg.algorithms.maddpg.torch.maddpg_torch_rl_module import MADDPGCriticTorchRLModule

        _, _, act_spaces = self.agent_layout()
        state_space = actor_spec.observation_space["state"]
        return RLModuleSpec(
            module_class=MADDPGCriticTorchRLModule,
            observation_space=state_space,
            action_space=actor_spec.action_space,
            model_config={
                **self.model_config,
                "state_dim": int(math.prod(state_space.shape)),
                "action_dims": [action_dim(s) for s in act_spaces],
                "num_agents": len(act_spaces),
            },
            learner_only=True,
        )


class MADDPG(VerifiedCheckpointMixin, LocalEvaluationMixin, Algorithm):
    """MADDPG on RLlib's new API stack.

    ``training_step``: sample ``env_steps_per_iteration`` env steps with the
    multi-agent env runners, add them to the joint replay buffer, and once it holds
    ``learning_starts`` steps run ``updates_per_iteration`` updates of
    ``MADDPGTorchLearner.maddpg_update`` on uniformly drawn batches; then set the
    exploration noise and sync the actors' weights to the env runners. Figures land
    in ``result["maddpg"]``, losses in ``result["learners"]["shared_critic"]``.
    """

    @classmethod
    @override(Algorithm)
    def get_default_config(cls) -> MADDPGConfig:
        return MADDPGConfig()

    @staticmethod
    def progress_parts(result: Dict[str, Any]) -> List[str]:
        """MADDPG's fields of ``rllib train``'s progress line: throughput, update
        count and time, buffer size, the critic's and actors' losses."""
        from rllib_mappg.cli.progress import fmt

        maddpg = result.get(MADDPG_RESULTS, {})
        critic = result.get(LEARNER_RESULTS, {}).get(CRITIC_MODULE_ID, {})
        return [
            f"{fmt(maddpg.get('env_steps_per_s'), '.0f')} steps/s",
            f"sample {fmt(maddpg.get('sample_time_s'), '.2f')}s",
            f"updates {fmt(maddpg.get('updates'), '.0f')} in "
            f"{fmt(maddpg.get('update_time_s'), '.2f')}s",
            f"buffer {fmt(maddpg.get('buffer_size'), '.0f')}",
            f"critic_loss {fmt(critic.get('critic_loss'), '.4f')} "
            f"actor_loss {fmt(critic.get('actor_loss'), '.4f')}",
        ]

    @override(Algorithm)
    def setup(self, config) -> None:
        super().setup(config)
        cfg = self.config
        self._agents, self._agent_modules, spaces = cfg.agent_layout()
        self._action_dims = [action_dim(s) for s in spaces]
        self._discrete = [isinstance(s, gym.spaces.Discrete) for s in spaces]
        self._buffer = JointTransitionBuffer(cfg.replay_buffer_capacity, seed=cfg.seed)
        self._set_noise(0)

    def _set_noise(self, env_steps: float) -> float:
        std = self.config.noise_std(env_steps)
        self.learner_group.foreach_learner(
            lambda learner, v=math.log(std): learner.set_noise_log_std(v))
        return std

    @override(Algorithm)
    def training_step(self) -> None:
        cfg = self.config
        t0 = time.perf_counter()
        episodes, env_runner_results = sample_env_steps(
            self.env_runner_group, cfg.env_steps_per_iteration, cfg.sample_timeout_s)
        if not episodes:
            return
        self.metrics.aggregate(env_runner_results, key=ENV_RUNNER_RESULTS)
        rows = episodes_to_joint_transitions(episodes, self._agents)
        self._buffer.add(rows)
        t1 = time.perf_counter()

        env_steps = self.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME))
        updates = 0
        if len(self._buffer) >= max(1, cfg.learning_starts) and cfg.updates_per_iteration:
            # train_batch_size_per_learner rows for each learner and update.
            num_learners = max(1, cfg.num_learners)
            batches = [[self._buffer.sample(cfg.train_batch_size_per_learner)
                        for _ in range(num_learners)]
                       for _ in range(cfg.updates_per_iteration)]
            # Bound as defaults: a closure over `self` would ship the whole algorithm
            # to a remote learner (num_learners=1).
            results = self.learner_group.foreach_learner(
                lambda learner, b=batches, mods=list(self._agent_modules),
                dims=list(self._action_dims), disc=list(self._discrete):
                learner.maddpg_update(b, agent_modules=mods, action_dims=dims, discrete=disc))
            per_learner = [r.get() for r in results]
            means = {key: float(np.mean([m[key] for m in per_learner])) for key in per_learner[0]}
            for key, value in means.items():
                self.metrics.log_value((LEARNER_RESULTS, CRITIC_MODULE_ID, key), value, window=1)
            updates = cfg.updates_per_iteration
        t2 = time.perf_counter()
        std = self._set_noise(env_steps)
        self.env_runner_group.sync_weights(
            from_worker_or_learner_group=self.learner_group,
            policies=sorted(set(self._agent_modules)),
            inference_only=True,
        )
        t3 = time.perf_counter()
        figures = {
            "buffer_size": float(len(self._buffer)),
            "updates": float(updates),
            "noise_std": std,
            "sample_time_s": t1 - t0,
            "update_time_s": t2 - t1,
            "sync_weights_time_s": t3 - t2,
            "updates_per_s": updates / (t2 - t1) if t2 > t1 and updates else 0.0,
            "env_steps_per_s": len(rows["reward"]) / (t3 - t0) if t3 > t0 else 0.0,
        }
        for key, value in figures.items():
            self.metrics.log_value((MADDPG_RESULTS, key), value, window=1)

    @override(Algorithm)
    def get_state(self, components=None, *, not_components=None, **kwargs) -> Dict[str, Any]:
        state = super().get_state(components, not_components=not_components, **kwargs)
        if self.config.store_buffer_in_checkpoints and rllib_learner.wants_component(
                self, REPLAY_BUFFER_STATE, components, not_components):
            state[REPLAY_BUFFER_STATE] = self._buffer.get_state()
        return state

    @override(Algorithm)
    def set_state(self, state: Dict[str, Any]) -> None:
        super().set_state(state)
        if REPLAY_BUFFER_STATE in state:
            self._buffer.set_state(state[REPLAY_BUFFER_STATE])


def _register() -> None:
    # At import, as rllib_mappg.algorithms.mappg.mappg does (see there).
    from ray.tune.registry import register_trainable

    from rllib_mappg.envs import register_envs

    register_envs()
    register_trainable("MADDPG", MADDPG)


_register()

__all__: List[str] = ["MADDPG", "MADDPGConfig", "MADDPG_RESULTS"]
