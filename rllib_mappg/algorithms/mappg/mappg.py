"""MAPPG (Multi-agent Phasic Policy Gradient) and MAPPO: config and algorithm.

MAPPG = MAPPO's policy phase (clipped surrogate, one centralised critic V(s) on the
global state, decentralised GRU actors on local observations) plus, every
``aux_interval`` iterations, an auxiliary phase that regresses each actor's
auxiliary value head V_aux(s) onto the critic's return targets under a mirror-descent
trust region (the MAPPG paper, section IV: "Multi-agent Phasic Policy Gradient";
section numbers in this package's comments refer to it).
"""

from __future__ import annotations

import logging
import time
from typing import Any, Dict, List, Optional, Tuple, Type, Union

import ray
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig, NotProvided
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import (
    ALL_MODULES,
    ENV_RUNNER_RESULTS,
    LEARNER_RESULTS,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_MODULE_STEPS_TRAINED_LIFETIME,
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
    flat_size,
    mappg_actor_params,
    mappg_actor_row_floats,
    mappg_critic_params,
    mappg_critic_row_floats,
    space_bytes,
)
from rllib_mappg.multi_agent_config import (  # noqa: F401 (re-exported)
    MultiAgentEnvConfigMixin,
    make_env_instance,
    map_agent_to_own_module,
    map_to_shared_policy,
)
# Re-exported: these names were defined here before rllib_mappg.names held them.
from rllib_mappg.names import (  # noqa: F401
    CRITIC_MODULE_ID,
    CRITIC_ROWS,
    CRITIC_STATE_IN,
    MAPPG_RESULTS,
    SHARED_POLICY_ID,
)
from rllib_mappg.schedules import MD_ANNEAL_MODES, md_step_size
from rllib_mappg.algorithms.mappg.torch.model_config import (
    ACTOR_DEFAULTS,
    CRITIC_DEFAULTS,
    actor_model_config,
    check_model_config,
    critic_model_config,
)

logger = logging.getLogger(__name__)

AUX_KL_MODES = ("mirror_descent", "ppg")
AUX_OPTIMIZER_MODES = ("separate", "shared")

#: Allowed values of MAPPG's own options (RLlib's: ``config_ranges.COMMON_RANGES``).
MAPPG_RANGES = {
    "lambda_": Range("float", low=0, high=1),
    "bootstrap_time_limit": Range("bool"),
    "adam_eps": Range("float", low=0, low_open=True),
    "clip_param": Range("float", low=0, low_open=True),
    "vf_clip_param": Range("float", low=0, low_open=True),
    "use_value_clip": Range("bool"),
    "use_huber": Range("bool"),
    "huber_delta": Range("float", low=0, low_open=True),
    "vf_loss_coeff": Range("float", low=0),
    "entropy_coeff": Range("float", low=0),
    "use_aux_phase": Range("bool"),
    "aux_interval": Range("int", low=1),
    "aux_epochs": Range("int", low=0),
    "aux_minibatch_size": Range("int", low=1, none_ok=True),
    "aux_critic_epochs": Range("int", low=0),
    "beta_clone": Range("float", low=0),
    "md_t_start": Range("float", low=0, low_open=True),
    # The KL weight is 1/t_k.
    "md_t_end": Range("float", low=0, low_open=True),
    "md_anneal_timesteps": Range("int", low=1),
    "aux_lr": Range("float", low=0, none_ok=True),
    "learner_thread_shards": Range("int", low=1, also=("auto",)),
    "use_array_connectors": Range("bool"),
}


class MAPPGConfig(MultiAgentEnvConfigMixin, AlgorithmConfig):
    """Configuration of MAPPG (and, with ``use_aux_phase=False``, of MAPPO).

    Policy phase (MAPPO; defaults from marlbenchmark/on-policy's MPE scripts):
        lr (7e-4), gamma (0.99), lambda_ (0.95): Adam step size, discount, GAE lambda.
        clip_param (0.2): PPO ratio clip epsilon.
        adam_eps (1e-8): Adam's epsilon for every module (torch's default; the
            official MAPPO code uses 1e-5).
        vf_clip_param (0.2): value clipping range, in normalised-value units;
            ``use_value_clip`` (True) switches it on.
        use_huber (True), huber_delta (10.0): Huber instead of squared value error.
        vf_loss_coeff (1.0): weight of the critic loss.
        entropy_coeff (0.01): entropy bonus beta_S.
        grad_clip (10.0): global-norm gradient clip per module (MAPPO max_grad_norm).
        num_epochs (10), minibatch_size (None = whole batch, MAPPO num_mini_batch 1).
        train_batch_size_per_learner (3200 env steps: MAPPO's 128 threads x 25 steps).
        share_policy (True): one actor for all agents (MPE); False: one per agent
            (MaMuJoCo). Ignored when ``multi_agent(policies=...)`` is set explicitly.

    Sampling (defaults for a 2-core machine):
        use_lean_env_runner (True): sample with
            ``rllib_mappg.env_runners.LeanMultiAgentEnvRunner`` (same episodes and
            metrics as RLlib's stock ``MultiAgentEnvRunner``, 2-3x faster on 2
            cores); False: the stock runner (as
            ``rllib_mappg.env_runners.SeededMultiAgentEnvRunner``). Applies while
            ``env_runner_cls`` is one of these; any other ``env_runner_cls`` is
            left alone. Both give every sub-env of every runner (training and
            evaluation) an independent random stream, from ``seed`` when it is set
            (reproducible) and from fresh entropy otherwise; RLlib's own runner
            leaves all sub-envs on one stream without a seed and overlaps the
            runners' streams with one.
        num_env_runners (2) x num_envs_per_env_runner (32), num_cpus_per_env_runner
            (0.5): two runner processes sample in parallel, one core each, while the
            learner in the driver waits; then the learner runs while the runners
            wait, so the two phases never compete for the cores. 32 envs per runner
            spread the per-step forward pass (dispatch-bound, about flat in batch
            size) over more env steps. Ray's bundle is 1 + 2 x 0.5 = 2 CPUs. Runners
            set torch to one thread (``LeanMultiAgentEnvRunner``).
        torch_threads_per_learner ("auto"): torch intra-op threads of the learner's
            process (the driver when num_learners=0); an int, or None for torch's
            default. "auto" counts the CPUs the learner has to itself while it
            updates: with num_learners=0 the driver's plus the env runners'
            (sampling and updates take turns), i.e. 1 + 2 x 0.5 = 2 threads with
            the defaults; a remote learner's num_cpus_per_learner. Two threads
            made the Spread-3 policy phase 1.43x and the aux phase 1.63x faster
            on 2 cores; on a core that another process holds, a second thread
            makes updates slower, so shared-core layouts (fractional CPUs) get 1.
        learner_thread_shards ("auto"): the policy and aux phases' minibatches split into
            this many shards of sequences, whose forward and backward passes run on
            threads of their own (one torch thread each), their gradients summed
            for one optimizer step on the whole minibatch's losses (the same step
            up to float summation order). "auto": the learner's torch thread count
            above (2 with the defaults); 1 runs each minibatch in one pass on
            torch's intra-op threads. Minibatches with fewer than 16 sequences per
            shard of a module, and runs with several learners, take one pass. On
            2 cores Spread-8's policy phase took 2.75 s this way against 3.12 s in
            one pass (``torch/thread_shards.py``).
        use_array_connectors (True): the learner connector's bootstrap-step,
            zero-padding and GRU-state pieces are the package's array versions of
            RLlib's (``rllib_mappg/connectors/``: the same train batch; on Spread-3
            RLlib's bootstrap-step piece took ~0.07 s per iteration, a quarter of the
            learner connector, its padding more than half, its state piece an
            eighth); False: RLlib's own
            ``AddOneTsToEpisodesAndTruncate``, ``AddTimeDimToBatchAndZeroPad`` and
            ``AddStatesFromEpisodesToBatch``, e.g. to rule the package's pieces out
            when something looks wrong.

    Auxiliary phase (paper IV.C):
        use_aux_phase (True): False gives plain MAPPO from the same code.
        aux_interval (4): K_aux, run the aux phase every K_aux training iterations
            on all policy-phase data gathered since the previous aux phase.
        aux_epochs (2): m, passes over that data for the actors' aux loss. One
            pass over K_aux=4 iterations' data costs about 4 policy-phase epochs;
            2 passes learned as 4 did (results/parity/README.md, section 2d).
        aux_minibatch_size (None = the policy phase's minibatch): aux minibatch
            size in timesteps of each module's batch, the unit of RLlib's
            ``minibatch_size`` (per module: a shared MPE actor's batch holds
            n_agents x env steps). None takes ``minibatch_size``, or, when that is
            None too (one minibatch per policy-phase epoch), splits each aux epoch
            into as many minibatches as iterations were buffered, so every aux step
            sees as much data as a policy-phase step.
        aux_critic_epochs (2): extra critic epochs on the same data; 0 gives NV.
        aux_kl ("mirror_descent"): KL(pi_theta || pi_theta_k) weighted 1/t_k;
            "ppg": beta_clone * KL(pi_old || pi_theta) (NMD; with NV: NA).
        beta_clone (1.0): the fixed weight for ``aux_kl="ppg"`` (PPG's value).
        md_t_start (1.0), md_t_end (0.1): t_k anneals from start to end ...
        md_anneal_timesteps (10_000_000): ... over this many sampled env steps,
        md_anneal ("linear"): or "exponential" or "constant".
        aux_lr (None = lr): Adam step size of the actors' aux-phase steps (the
            V_aux + KL loss). The critic's extra aux epochs keep the critic's
            policy-phase step size ``lr``: they continue the same regression.
        aux_optimizer ("separate"): "separate": the actors' aux steps use an Adam
            of their own (PPG's arrangement), so the policy phase's Adam moments see
            policy gradients only; "shared": the policy phase's Adam takes them too,
            which on Spread-3 slowed learning by ~8 team return at 250k env steps
            (results/parity/README.md, "Why MAPPG trailed MAPPO"). The critic's
            extra epochs always use its own optimizer (the objective is the same as
            in the policy phase).
    """

    def __init__(self, algo_class: Optional[Type[Algorithm]] = None):
        super().__init__(algo_class=algo_class or MAPPG)
        # RLlib base settings, MAPPO's values.
        self._set_centralised_critic_defaults()
        self.lr = 7e-4
        self.gamma = 0.99
        self.num_epochs = 10
        self.minibatch_size = None
        self.train_batch_size_per_learner = 3200
        self.torch_threads_per_learner = "auto"
        self.learner_thread_shards = "auto"
        self.use_array_connectors = True
        # Policy phase.
        self.lambda_ = 0.95
        self.bootstrap_time_limit = True
        self.adam_eps = 1e-8
        self.clip_param = 0.2
        self.vf_clip_param = 0.2
        self.use_value_clip = True
        self.use_huber = True
        self.huber_delta = 10.0
        self.vf_loss_coeff = 1.0
        self.entropy_coeff = 0.01
        # Auxiliary phase.
        self.use_aux_phase = True
        self.aux_interval = 4
        self.aux_epochs = 2
        self.aux_minibatch_size = None
        self.aux_critic_epochs = 2
        self.aux_kl = "mirror_descent"
        self.beta_clone = 1.0
        self.md_t_start = 1.0
        self.md_t_end = 0.1
        self.md_anneal_timesteps = 10_000_000
        self.md_anneal = "linear"
        self.aux_lr = None
        self.aux_optimizer = "separate"

    @override(AlgorithmConfig)
    def training(
        self,
        *,
        lambda_: float = NotProvided,
        bootstrap_time_limit: bool = NotProvided,
        adam_eps: float = NotProvided,
        clip_param: float = NotProvided,
        vf_clip_param: float = NotProvided,
        use_value_clip: bool = NotProvided,
        use_huber: bool = NotProvided,
        huber_delta: float = NotProvided,
        vf_loss_coeff: float = NotProvided,
        entropy_coeff: float = NotProvided,
        share_policy: bool = NotProvided,
        use_aux_phase: bool = NotProvided,
        aux_interval: int = NotProvided,
        aux_epochs: int = NotProvided,
        aux_minibatch_size: Optional[int] = NotProvided,
        aux_critic_epochs: int = NotProvided,
        aux_kl: str = NotProvided,
        beta_clone: float = NotProvided,
        md_t_start: float = NotProvided,
        md_t_end: float = NotProvided,
        md_anneal_timesteps: int = NotProvided,
        md_anneal: str = NotProvided,
        aux_lr: Optional[float] = NotProvided,
        aux_optimizer: str = NotProvided,
        use_lean_env_runner: bool = NotProvided,
        torch_threads_per_learner: Optional[Union[int, str]] = NotProvided,
        learner_thread_shards: Union[int, str] = NotProvided,
        use_array_connectors: bool = NotProvided,
        **kwargs,
    ) -> "MAPPGConfig":
        """Sets MAPPG's training options (see the class docstring for each one)."""
        super().training(**kwargs)
        self._set_options(dict(locals()))
        return self

    @override(AlgorithmConfig)
    def get_default_rl_module_spec(self) -> RLModuleSpec:
        from rllib_mappg.algorithms.mappg.torch.mappg_torch_rl_module import MAPPGActorTorchRLModule

        return RLModuleSpec(module_class=MAPPGActorTorchRLModule)

    @override(AlgorithmConfig)
    def get_default_learner_class(self):
        from rllib_mappg.algorithms.mappg.torch.mappg_torch_learner import MAPPGTorchLearner

        return MAPPGTorchLearner

    @property
    @override(AlgorithmConfig)
    def _model_config_auto_includes(self) -> Dict[str, Any]:
        # RLlib's connectors read max_seq_len from every module's model_config.
        return super()._model_config_auto_includes | ACTOR_DEFAULTS | CRITIC_DEFAULTS

    def _critic_module_spec(self, actor_spec: RLModuleSpec) -> RLModuleSpec:
        from rllib_mappg.algorithms.mappg.torch.centralised_critic_torch_rl_module import (
            CentralisedCriticTorchRLModule,
        )

        return RLModuleSpec(
            module_class=CentralisedCriticTorchRLModule,
            observation_space=actor_spec.observation_space["state"],
            action_space=actor_spec.action_space,
            model_config=self.model_config,
            learner_only=True,
        )

    @property
    def aux_phase_minibatch_size(self) -> Optional[int]:
        """Aux minibatch size in timesteps per module, or None: one policy-phase batch.

        Same unit as ``minibatch_size`` (RLlib: rows of each module's batch). None
        means what the policy phase does with ``minibatch_size=None``: each buffered
        iteration's batch is one minibatch.
        """
        size = self.aux_minibatch_size or self.minibatch_size
        return int(size) if size else None

    def md_beta(self, env_steps: float) -> float:
        """The aux phase's KL weight after ``env_steps``: 1/t_k, or beta_clone for ppg."""
        if self.aux_kl == "ppg":
            return float(self.beta_clone)
        return 1.0 / md_step_size(
            env_steps,
            t_start=self.md_t_start,
            t_end=self.md_t_end,
            anneal_timesteps=self.md_anneal_timesteps,
            mode=self.md_anneal,
        )

    def _memory_sizes(self, obs_spaces):
        # The aux phase keeps every policy-phase batch since the last one; each
        # agent's rows carry its observation and the global state.
        batch = int(self.train_batch_size_per_learner)
        step = sum(space_bytes(space) for space in obs_spaces.values())
        return batch, (int(self.aux_interval) * batch * step if self.use_aux_phase else 0)

    def _minibatch_rows(self, module_rows: int) -> Tuple[int, int]:
        """(rows of one policy-phase minibatch, of one aux-phase minibatch; 0 without
        the aux phase) of an actor module whose train batch has ``module_rows`` rows."""
        policy = min(int(self.minibatch_size or module_rows), module_rows)
        if not self.use_aux_phase:
            return policy, 0
        # The aux phase draws from the aux_interval batches it buffered.
        aux = int(self.aux_phase_minibatch_size or module_rows)
        return policy, min(aux, int(self.aux_interval) * module_rows)

    def _network_sizes(self, obs_spaces, act_spaces):
        model_config = self.user_model_config()
        actor, critic = actor_model_config(model_config), critic_model_config(model_config)
        groups = self._actor_groups(list(obs_spaces))
        sums = {"input": 0, "hidden": 0, "gru": 0, "heads": 0}
        batch = int(self.train_batch_size_per_learner)
        policy_floats = aux_floats = policy_rows = aux_rows = 0
        state_dim = 0
        for aids in groups.values():
            space, act = obs_spaces[aids[0]], act_spaces[aids[0]]
            obs_dim, state_dim = flat_size(space["obs"]), flat_size(space["state"])
            for key, params in mappg_actor_params(obs_dim, state_dim, act, actor).items():
                sums[key] += params
            rows_p, rows_a = self._minibatch_rows(len(aids) * batch)
            policy_rows, aux_rows = policy_rows + rows_p, aux_rows + rows_a
            # The policy phase scores every actor row with the critic; the aux phase
            # runs the actors' observation and state branches.
            policy_floats += rows_p * (
                mappg_actor_row_floats(obs_dim, state_dim, act, actor, state_branch=False)
                + mappg_critic_row_floats(state_dim, critic))
            aux_floats += rows_a * mappg_actor_row_floats(obs_dim, state_dim, act, actor,
                                                          state_branch=True)
        critic_params = mappg_critic_params(state_dim, critic)
        second_adam = self.use_aux_phase and self.aux_optimizer == "separate"
        actor_copies = LEARNER_PARAM_COPIES + (2 if second_adam else 0)
        actor_copies_what = ("weights, gradients, Adam's two moments"
                             + (" and the aux phase's Adam's two" if second_adam else ""))
        critic_copies_what = "weights, gradients, Adam's two moments"
        owner = "the actor's" if len(groups) == 1 else f"the {len(groups)} actors'"
        gru, critic_gru = int(actor["gru_hidden"]), int(critic["critic_gru_hidden"])
        parts = [
            NetworkPart(f"{owner} input layers (input_size {actor['input_size']})",
                        sums["input"], actor_copies, actor_copies_what, True,
                        "model_config input_size"),
            NetworkPart(f"{owner} hidden layers {list(actor['hidden'])}", sums["hidden"],
                        actor_copies, actor_copies_what, True, "model_config hidden"),
            NetworkPart(f"{owner} GRU (gru_hidden {gru})", sums["gru"], actor_copies,
                        actor_copies_what, True, "model_config gru_hidden"),
            NetworkPart(f"{owner} policy and value heads", sums["heads"], actor_copies,
                        actor_copies_what, True,
                        "model_config gru_hidden" if gru else "model_config hidden"),
            NetworkPart(f"the critic's layers (critic_hidden {list(critic['critic_hidden'])})",
                        critic_params["layers"], LEARNER_PARAM_COPIES, critic_copies_what,
                        False, "model_config critic_hidden"),
            NetworkPart(f"the critic's GRU (critic_gru_hidden {critic_gru})",
                        critic_params["gru"], LEARNER_PARAM_COPIES, critic_copies_what,
                        False, "model_config critic_gru_hidden"),
        ]
        parts = [part for part in parts if part.params]
        if aux_floats > policy_floats:
            return parts, aux_floats, f"{aux_rows:,} rows of the aux phase"
        return parts, policy_floats, f"{policy_rows:,} rows of the policy phase"

    def _check_model_config(self, model_config: Dict[str, Any]) -> None:
        check_model_config(model_config)

    def _check_own_options(self) -> None:
        check_ranges(self, COMMON_RANGES, type(self).__name__)
        check_ranges(self, MAPPG_RANGES, type(self).__name__)
        for key, modes in (("aux_kl", AUX_KL_MODES), ("aux_optimizer", AUX_OPTIMIZER_MODES),
                           ("md_anneal", MD_ANNEAL_MODES)):
            if getattr(self, key) not in modes:
                raise ValueError(f"Invalid {type(self).__name__}: {key} must be one of "
                                 f"{modes}, got {getattr(self, key)!r}.")
        if self.md_t_end > self.md_t_start:
            raise ValueError(
                f"Invalid {type(self).__name__}: md_t_end ({self.md_t_end}) must be <= "
                f"md_t_start ({self.md_t_start}): t_k anneals downwards."
            )


class MAPPOConfig(MAPPGConfig):
    """MAPPGConfig with the auxiliary phase off: plain MAPPO from the same code."""

    def __init__(self, algo_class: Optional[Type[Algorithm]] = None):
        super().__init__(algo_class=algo_class or MAPPO)
        self.use_aux_phase = False


def merge_aux_phase_results(per_learner: list) -> Dict[str, Dict[str, float]]:
    """One set of aux-phase figures from every learner's ``run_aux_phase`` result:
    losses averaged over the learners (the gradients were), sequence counts summed."""
    merged: Dict[str, Dict[str, float]] = {}
    for result in per_learner:
        for module_id, values in result.items():
            for key, value in values.items():
                merged.setdefault(module_id, {}).setdefault(key, []).append(value)
    return {
        module_id: {
            key: float(sum(v)) if key == "aux_num_sequences" else float(sum(v) / len(v))
            for key, v in values.items()
        }
        for module_id, values in merged.items()
    }


class MAPPG(VerifiedCheckpointMixin, LocalEvaluationMixin, Algorithm):
    """MAPPG on RLlib's new API stack.

    ``training_step``: sample episodes with the multi-agent env runners, run the
    MAPPO policy phase through ``LearnerGroup.update``, and every ``aux_interval``
    iterations the auxiliary phase through ``MAPPGTorchLearner.run_aux_phase``;
    then sync the actor weights to the env runners (the critic stays on the
    learner). Per-iteration figures land in ``result["mappg"]``; aux losses per
    module in ``result["learners"][<module>]``.
    """

    @classmethod
    @override(Algorithm)
    def get_default_config(cls) -> MAPPGConfig:
        return MAPPGConfig()

    @staticmethod
    def progress_parts(result: Dict[str, Any]) -> List[str]:
        """MAPPG's fields of ``rllib train``'s progress line: throughput, phase times
        and, in aux iterations, the aux phase's losses (means over actors)."""
        from rllib_mappg.cli.progress import fmt

        mappg = result.get(MAPPG_RESULTS, {})
        parts = [
            f"{fmt(mappg.get('env_steps_per_s'), '.0f')} steps/s",
            f"sample {fmt(mappg.get('sample_time_s'), '.2f')}s",
            f"policy {fmt(mappg.get('policy_phase_time_s'), '.2f')}s",
        ]
        if mappg.get("aux_phase_ran"):
            modules = [m for m in result.get(LEARNER_RESULTS, {}).values() if isinstance(m, dict)]
            value_losses = [m["aux_value_loss"] for m in modules if "aux_value_loss" in m]
            kls = [m["aux_kl"] for m in modules if "aux_kl" in m]
            critic = [m["aux_critic_loss"] for m in modules if "aux_critic_loss" in m]
            parts.append(
                f"aux {fmt(mappg.get('aux_phase_time_s'), '.2f')}s "
                f"md_beta {fmt(mappg.get('md_beta'), '.3f')} "
                f"aux_value_loss {fmt(sum(value_losses) / max(len(value_losses), 1), '.4f')} "
                f"aux_kl {fmt(sum(kls) / max(len(kls), 1), '.2e')} "
                f"aux_critic_loss {fmt(critic[0] if critic else float('nan'), '.4f')}")
        return parts

    @override(Algorithm)
    def save_to_path(self, path=None, *, state=None, **kwargs) -> str:
        # RLlib writes a multi-learner group's checkpoint from its first learner's
        # state, but each learner buffers its own shard of the iterations since the
        # last aux phase. Hand the first learner all shards for the write, so a
        # restore (into any number of learners) runs its next aux phase on all data.
        staged = (state is None and self.config.use_aux_phase
                  and self.config.num_learners > 1 and self.learner_group is not None)
        if staged:
            from rllib_mappg.algorithms.mappg.mappg_learner import merge_aux_buffers

            shards = [r.get() for r in self.learner_group.foreach_learner(
                lambda learner: learner.aux_buffer_state())]
            merged = ray.put(merge_aux_buffers(shards))
            self.learner_group.foreach_learner(
                lambda learner, m=merged: learner.stage_aux_buffer(ray.get(m)))
        try:
            return super().save_to_path(path, state=state, **kwargs)
        finally:
            if staged:
                self.learner_group.foreach_learner(lambda learner: learner.stage_aux_buffer(None))

    @override(Algorithm)
    def training_step(self) -> None:
        cfg = self.config
        t0 = time.perf_counter()
        episodes, env_runner_results = sample_env_steps(
            self.env_runner_group, cfg.total_train_batch_size, cfg.sample_timeout_s)
        if not episodes:
            return
        self.metrics.aggregate(env_runner_results, key=ENV_RUNNER_RESULTS)
        # Counted now: with num_learners=0 the learner connector elongates episodes.
        sampled_steps = sum(len(e) for e in episodes)
        t1 = time.perf_counter()

        env_steps = self.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME))
        learner_results = self.learner_group.update(
            episodes=episodes,
            timesteps={
                NUM_ENV_STEPS_SAMPLED_LIFETIME: env_steps,
                NUM_MODULE_STEPS_TRAINED_LIFETIME: self.metrics.peek(
                    (LEARNER_RESULTS, ALL_MODULES, NUM_MODULE_STEPS_TRAINED_LIFETIME),
                    default=0,
                ),
            },
            num_epochs=cfg.num_epochs,
            minibatch_size=cfg.minibatch_size,
            shuffle_batch_per_epoch=cfg.shuffle_batch_per_epoch,
        )
        self.metrics.aggregate(learner_results, key=LEARNER_RESULTS)
        t2 = time.perf_counter()

        # training_iteration counts completed iterations, so this one is number +1.
        aux_due = cfg.use_aux_phase and (self.training_iteration + 1) % cfg.aux_interval == 0
        md_beta = cfg.md_beta(env_steps)
        if aux_due:
            aux_results = self.learner_group.foreach_learner(
                lambda learner, beta=md_beta: learner.run_aux_phase(kl_coeff=beta)
            )
            phase_means = merge_aux_phase_results([r.get() for r in aux_results])
            for module_id, values in phase_means.items():
                for key, value in values.items():
                    self.metrics.log_value((LEARNER_RESULTS, module_id, key), value, window=1)
        t3 = time.perf_counter()

        modules_to_update = set(learner_results[0].keys()) - {ALL_MODULES, CRITIC_MODULE_ID}
        self.env_runner_group.sync_weights(
            from_worker_or_learner_group=self.learner_group,
            policies=modules_to_update,
            inference_only=True,
        )
        t4 = time.perf_counter()
        figures = {
            "aux_phase_ran": float(aux_due),
            "md_beta": md_beta,
            "sample_time_s": t1 - t0,
            "policy_phase_time_s": t2 - t1,
            "aux_phase_time_s": t3 - t2,
            "sync_weights_time_s": t4 - t3,
            "env_steps_per_s": sampled_steps / (t4 - t0) if t4 > t0 else 0.0,
        }
        for key, value in figures.items():
            self.metrics.log_value((MAPPG_RESULTS, key), value, window=1)


class MAPPO(MAPPG):
    """MAPPO: MAPPG's policy phase alone (``use_aux_phase=False``)."""

    @classmethod
    @override(Algorithm)
    def get_default_config(cls) -> MAPPOConfig:
        return MAPPOConfig()


def _register() -> None:
    # At import, so that Tune finds "MAPPG"/"MAPPO" and the envs by name in any process
    # that has this module loaded: a driver using the classes, and a worker unpickling
    # a config whose class lives here.
    from ray.tune.registry import register_trainable

    from rllib_mappg.envs import register_envs

    register_envs()
    register_trainable("MAPPG", MAPPG)
    register_trainable("MAPPO", MAPPO)


_register()
