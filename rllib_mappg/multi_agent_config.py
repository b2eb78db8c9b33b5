"""What every algorithm config of this package shares: the env checks, the actor
mapping, the sampling defaults' validation and strict option names.

``MAPPGConfig`` and ``MADDPGConfig`` both mix in :class:`MultiAgentEnvConfigMixin`;
module ids and mapping functions live here so that torch-free code can import them.
"""

from __future__ import annotations

import difflib
import os
import tracemalloc
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym

from rllib_mappg.config_ranges import check_seed, first_non_finite
from rllib_mappg.envs import ENV_CREATORS, check_action_space, register_envs
from rllib_mappg.memory_estimate import (
    GIB,
    NetworkPart,
    available_bytes,
    check_trial_fits_memory,
    estimate_trial_bytes,
    space_bytes,
)
from rllib_mappg.names import CRITIC_MODULE_ID, SHARED_POLICY_ID  # noqa: F401 (re-exported)


def map_to_shared_policy(agent_id, episode=None, **kwargs) -> str:
    """Policy mapping for ``share_policy=True``: every agent uses one actor."""
    return SHARED_POLICY_ID


def map_agent_to_own_module(agent_id, episode=None, **kwargs) -> str:
    """Policy mapping for ``share_policy=False``: one actor per agent, named after it."""
    return str(agent_id)


def make_env_instance(env: Any, env_config: Dict[str, Any]):
    """One env instance, as an env runner would make it, from a name registered with
    ``ray.tune.register_env``, a gymnasium id or an env class (the config's ``env``)."""
    from ray.rllib.env.env_context import EnvContext

    from rllib_mappg.rllib_internals.algorithm import registered_env

    context = EnvContext(dict(env_config or {}), worker_index=0)
    if isinstance(env, str):
        if env in ENV_CREATORS and registered_env(env) is None:
            # Registered at import, but Tune's registry forgets that across a
            # ray.shutdown(); registering here also reaches the remote env runners.
            register_envs()
        creator = registered_env(env)
        if creator is not None:
            return creator(context)
        raise ValueError(
            f"Unknown env {env!r}: register it with ray.tune.registry.register_env, or "
            "use one of this package's envs, 'mpe' or 'mamujoco'."
        )
    return env(context)


class MultiAgentEnvConfigMixin:
    """Config checks and actor mapping for centralised-critic algorithms.

    Mix in before ``AlgorithmConfig`` (``class C(MultiAgentEnvConfigMixin,
    AlgorithmConfig)``) so that ``update_from_dict`` wraps RLlib's.

    Expects the config to define ``share_policy``, ``use_lean_env_runner`` and
    ``torch_threads_per_learner`` (documented on each algorithm's config), and to
    implement ``_check_own_options``, ``_check_model_config`` and
    ``_critic_module_spec``: the shared ``validate`` and ``get_multi_rl_module_spec``
    call them.
    """

    #: Whether the algorithm's actors serve ``MultiDiscrete`` actions (MADDPG's
    #: Gumbel-softmax actor does not).
    serves_multi_discrete_actions = True

    def _set_centralised_critic_defaults(self) -> None:
        """The defaults MAPPG/MAPPO and MADDPG share: global-norm clipping at 10, one
        iteration's sample split evenly over two runners (one per core) x 32 envs,
        the lean env runner, the team-return metric, one shared actor."""
        from rllib_mappg.callbacks import TeamReturnCallback
        from rllib_mappg.env_runners import LeanMultiAgentEnvRunner

        self.grad_clip = 10.0
        self.grad_clip_by = "global_norm"
        # Split the train batch evenly over all envs of all runners (RLlib's base
        # default of 200 steps per env would overshoot small batches).
        self.rollout_fragment_length = "auto"
        self.num_env_runners = 2
        self.num_envs_per_env_runner = 32
        self.num_cpus_per_env_runner = 0.5
        self.env_runner_cls = LeanMultiAgentEnvRunner
        self.use_lean_env_runner = True
        self.callbacks_class = TeamReturnCallback
        self._model_config = {}
        self.share_policy = True

    def _set_options(self, options: Dict[str, Any]) -> None:
        """Sets the provided ones of an algorithm's ``training()`` keyword arguments
        (``options``: its ``locals()``)."""
        from ray.rllib.algorithms.algorithm_config import NotProvided

        for key, value in options.items():
            if key not in ("self", "kwargs", "__class__") and value is not NotProvided:
                setattr(self, key, value)

    def validate(self) -> None:
        # Unknown keys first (a typo explains later errors), the algorithm's own
        # options and model_config, then the env, then RLlib's own checks.
        self._check_unknown_keys()
        self._check_own_options()
        check_seed(self, type(self).__name__)
        self._check_finite_nested_options()
        self._check_sampling_options()
        self._check_model_config(self.user_model_config())
        self._set_policies_and_check_env()
        super().validate()

    def user_model_config(self) -> Dict[str, Any]:
        """The ``model_config`` the user set with ``rl_module(model_config=...)`` (or a
        YAML file), without RLlib's defaults; {} where none was set."""
        # RLlib keeps it only as the private _model_config of AlgorithmConfig; this
        # mixin's own __init__ sets it, so reading it here is reading our own state.
        return self._model_config if isinstance(self._model_config, dict) else {}

    def _check_finite_nested_options(self) -> None:
        # The range checks see only top-level options; an inf inside model_config or
        # env_config otherwise surfaces as an OverflowError from int(inf).
        model_config = self.user_model_config()
        for key, value in (("model_config", model_config), ("env_config", self.env_config)):
            found = first_non_finite(value, key)
            if found is not None:
                raise ValueError(f"Invalid {type(self).__name__}: {found[0]} is {found[1]!r}; "
                                 "every number in a config must be finite.")

    def _check_own_options(self) -> None:
        """Raises ValueError for an out-of-range option of the algorithm."""
        raise NotImplementedError

    def _check_model_config(self, model_config: Dict[str, Any]) -> None:
        """Raises ValueError for an unknown or bad ``model_config`` key."""
        raise NotImplementedError

    def get_multi_rl_module_spec(self, *, env=None, spaces=None, inference_only=False, **kwargs):
        spec = super().get_multi_rl_module_spec(
            env=env, spaces=spaces, inference_only=inference_only, **kwargs
        )
        # The critic is learner-only: env runners (inference_only) never build it.
        if not inference_only and CRITIC_MODULE_ID not in spec.rl_module_specs:
            actor_spec = next(iter(spec.rl_module_specs.values()))
            spec.add_modules({CRITIC_MODULE_ID: self._critic_module_spec(actor_spec)})
        return spec

    def _critic_module_spec(self, actor_spec):
        """The learner-only critic's RLModuleSpec (on the actors' global state)."""
        raise NotImplementedError

    @classmethod
    def from_tuned_example(cls, name: str):
        """A config holding one of the package's tuned examples, e.g.
        ``MAPPGConfig.from_tuned_example("mappg_spread.yaml")``: the settings that
        the package's results were measured with, ``base:`` files resolved; the
        file's env and env_config too (change them with ``.environment(...)``).
        ``MAPPGConfig()`` alone keeps the paper's literal network (ReLU MLP 2x64 and
        a GRU, PyTorch's init, an MLP critic) and RLlib-style generic defaults.

        Args:
            name: a file under ``tuned_examples/``, e.g. "mappo_walker.yaml" or
                "cluster/mappg_walker_32cpu.yaml" (not a sweep: search spaces are
                Tune's, not a config's).

        Raises:
            ValueError: an unknown name (the message lists the files), or a file of
                another algorithm family (a MADDPG file for MAPPGConfig).
        """
        from rllib_mappg.experiment_files import is_search_space, load_packaged_experiment
        from rllib_mappg.experiments.spec import TUNED_EXAMPLES

        if not isinstance(name, str) or not (TUNED_EXAMPLES / name).is_file():
            names = sorted(p.name for p in TUNED_EXAMPLES.iterdir() if p.name.endswith(".yaml"))
            raise ValueError(f"No tuned example {name!r}; choose one of {names}.")
        experiment = load_packaged_experiment(TUNED_EXAMPLES, name)
        config = cls()
        runs = ("MADDPG",) if type(config).__name__ == "MADDPGConfig" else ("MAPPG", "MAPPO")
        if experiment.get("run") not in runs:
            raise ValueError(f"tuned_examples/{name} runs {experiment.get('run')}; "
                             f"{cls.__name__} takes files that run {' or '.join(runs)}.")

        def searched(d):
            return any(is_search_space(v) or (isinstance(v, dict) and searched(v)) for v in d.values())

        settings = dict(experiment.get("config") or {})
        if searched(settings):
            raise ValueError(f"tuned_examples/{name} holds search spaces: run it with "
                             "`rllib train file` (Tune), or start from its base file.")
        if experiment.get("env") is not None:
            settings["env"] = experiment["env"]
        return config.update_from_dict(settings)

    def update_from_dict(self, config_dict: Dict[str, Any]):
        # YAML files and Tune param_spaces write the networks' options as
        # `model_config: {...}`; AlgorithmConfig would try to set its read-only
        # property. Merge them into the module config instead.
        config_dict = dict(config_dict)
        model_config = config_dict.pop("model_config", None)
        super().update_from_dict(config_dict)
        if model_config is not None:
            if not isinstance(model_config, dict):
                raise ValueError(f"model_config must be a mapping, got {model_config!r}.")
            current = self.user_model_config()
            self.rl_module(model_config={**current, **model_config})
        return self

    def _check_unknown_keys(self) -> None:
        # AlgorithmConfig.update_from_dict() sets any key it is given, so a typo in a
        # YAML file or a Tune param_space would otherwise be silently ignored.
        # "class" is set by AlgorithmConfig.from_state().
        known = set(vars(type(self)())) | {"class"}
        unknown = sorted(k for k in vars(self) if k not in known and not k.startswith("_"))
        if unknown:
            hints = []
            for key in unknown:
                close = difflib.get_close_matches(key, sorted(known), n=1)
                hints.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            raise ValueError(
                f"Unknown {type(self).__name__} config key(s): {', '.join(hints)}. "
                f"See docs/options.md or {type(self).__name__}'s docstring."
            )

    def _check_sampling_options(self) -> None:
        """Picks the env runner class from ``use_lean_env_runner``."""
        from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner

        from rllib_mappg.env_runners import LeanMultiAgentEnvRunner, SeededMultiAgentEnvRunner

        # use_lean_env_runner and torch_threads_per_learner are range-checked with
        # the other options (config_ranges.COMMON_RANGES) before this runs.
        # use_lean_env_runner picks the lean or the stock multi-agent env runner
        # (a custom env_runner_cls of any other class is left alone).
        if self.env_runner_cls in (None, MultiAgentEnvRunner, SeededMultiAgentEnvRunner,
                                   LeanMultiAgentEnvRunner):
            self.env_runner_cls = (
                LeanMultiAgentEnvRunner if self.use_lean_env_runner
                else SeededMultiAgentEnvRunner
            )

    def _set_policies_and_check_env(self) -> None:
        if self.env is None:
            return
        if not self.is_multi_agent:
            self._set_policies_from_env()
        elif self.policy_mapping_fn not in (map_to_shared_policy, map_agent_to_own_module):
            # With explicit multi_agent(...) and remote env runners the env is
            # otherwise first built inside a runner actor, where a bad space ends
            # in RLlib's IndexError in get_spaces instead of a clear message.
            self._check_env_spaces()

    def _memory_sizes(self, obs_spaces: Dict[str, gym.Space]) -> Tuple[int, int]:
        """(env steps of one train batch per learner, bytes each learner keeps across
        iterations), for the memory estimate. Algorithms that buffer override."""
        return int(self.train_batch_size_per_learner), 0

    def _network_sizes(self, obs_spaces: Dict[str, gym.Space], act_spaces: Dict[str, gym.Space]
                       ) -> Tuple[List[NetworkPart], int, str]:
        """(the parts of every module, floats one minibatch puts through them on one
        learner, how a refusal names that minibatch), for the memory estimate.
        Algorithms override; the default counts no network."""
        return [], 0, ""

    def _actor_groups(self, agents: List[str]) -> Dict[str, List[str]]:
        """Actor module id -> the agents it acts for, as the trial will map them."""
        mapping = self.policy_mapping_fn
        if not self.is_multi_agent:
            # Before the policies are set from the env: share_policy decides.
            mapping = map_to_shared_policy if self.share_policy else map_agent_to_own_module
        groups: Dict[str, List[str]] = {}
        try:
            for aid in agents:
                groups.setdefault(str(mapping(aid, None)), []).append(aid)
        except Exception:
            # A mapping that needs the episode cannot be asked here: count the
            # most modules it could give, one per agent.
            return {str(a): [a] for a in agents}
        return groups

    def _acting_module_runners(self) -> int:
        """Env runners that hold a copy of the acting modules: the training group's
        remote ones and its local one in the driver, and the evaluation group's
        where RLlib builds one (evaluation_interval or evaluation runners set)."""
        local = 1 if self.create_local_env_runner else 0
        runners = int(self.num_env_runners or 0) + local
        eval_runners = int(self.evaluation_num_env_runners or 0)
        if eval_runners > 0 or self.evaluation_interval:
            runners += eval_runners + local
        return max(1, runners)

    def _check_env_spaces(self) -> Tuple[list, Dict[str, gym.Space], Dict[str, gym.Space]]:
        """Build the env once; its agents and spaces, checked for what the actors need
        and for whether the trial can fit this machine's memory."""
        tracing = tracemalloc.is_tracing()
        if not tracing:
            tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        try:
            env = make_env_instance(self.env, self.env_config)
            env_bytes = max(0, tracemalloc.get_traced_memory()[0] - before)
        finally:
            if not tracing:
                tracemalloc.stop()
        try:
            agents = list(env.possible_agents)
            obs_spaces = {a: env.get_observation_space(a) for a in agents}
            act_spaces = {a: env.get_action_space(a) for a in agents}
        finally:
            env.close()
        algo = getattr(self.algo_class, "__name__", "This algorithm")
        for aid, space in obs_spaces.items():
            if not (isinstance(space, gym.spaces.Dict) and {"obs", "state"} <= set(space.spaces)):
                raise ValueError(
                    f"{algo} needs every agent's observation to be Dict(obs=..., state=...) "
                    f"carrying the env's global state; agent {aid!r} of env {self.env!r} "
                    f"has {space}. Use the 'mpe'/'mamujoco' envs or wrap yours in "
                    "rllib_mappg.envs.GlobalStateMultiAgentEnv."
                )
        for aid, space in act_spaces.items():
            check_action_space(space, aid, f"env {self.env!r}")
            if isinstance(space, gym.spaces.MultiDiscrete) and not self.serves_multi_discrete_actions:
                raise ValueError(
                    f"{algo} serves Discrete and Box actions only; agent {aid!r} of env "
                    f"{self.env!r} has {space}. For MPE, leave env_config['factored_actions'] "
                    "unset (one Discrete over every move and word); for another env, give "
                    "the agent one Discrete over all combinations."
                )
        self._check_resources(obs_spaces, env_bytes, act_spaces)
        return agents, obs_spaces, act_spaces

    def _check_resources(self, obs_spaces: Dict[str, gym.Space], env_bytes: int,
                         act_spaces: Optional[Dict[str, gym.Space]] = None) -> None:
        """Refuses sizes that cannot work: more sub-envs than one iteration's env
        steps, or a trial whose memory estimate exceeds what this machine has."""
        name = type(self).__name__
        sub_envs = max(1, int(self.num_env_runners)) * int(self.num_envs_per_env_runner)
        steps = int(self.total_train_batch_size)
        if sub_envs > steps:
            # Every sub-env steps at least once per sample, so an iteration would
            # sample sub_envs env steps, not the batch it asks for.
            raise ValueError(
                f"Invalid {name}: {sub_envs} sub-envs (num_env_runners x "
                f"num_envs_per_env_runner) but one iteration samples {steps} env steps; "
                "every sub-env steps at least once per iteration. Lower "
                f"num_envs_per_env_runner to at most "
                f"{max(1, steps // max(1, int(self.num_env_runners)))}."
            )
        batch_steps, buffered = self._memory_sizes(obs_spaces)
        per_agent = [space_bytes(s) for s in obs_spaces.values()]
        networks, minibatch_floats, minibatch_what = (
            self._network_sizes(obs_spaces, act_spaces) if act_spaces else ([], 0, ""))
        estimate = estimate_trial_bytes(
            agent_obs_bytes=per_agent, batch_env_steps=batch_steps,
            learner_buffer_bytes=buffered, num_learners=self.num_learners,
            num_env_runners=self.num_env_runners,
            num_envs_per_env_runner=self.num_envs_per_env_runner, env_bytes=env_bytes,
            networks=networks, module_runners=self._acting_module_runners(),
            minibatch_floats=minibatch_floats, minibatch_what=minibatch_what)
        what = (f"{len(per_agent)} agents x {max(per_agent, default=0):,} bytes per "
                f"observation, {batch_steps:,} env steps per batch, "
                f"{buffered / GIB:.1f} GiB buffered, "
                f"{sub_envs:,} sub-envs of {env_bytes / 1024:,.0f} KiB, "
                f"{sum(part.params for part in networks):,} network parameters")
        check_trial_fits_memory(estimate, available_bytes(), what=what, name=name)

    def _set_policies_from_env(self) -> None:
        """Derive one shared actor or one actor per agent from the env's agents."""
        agents, obs_spaces, act_spaces = self._check_env_spaces()
        if self.share_policy:
            first = agents[0]
            for aid in agents[1:]:
                if act_spaces[aid] != act_spaces[first]:
                    raise ValueError(
                        f"share_policy=True needs identical action spaces, but {first!r} "
                        f"has {act_spaces[first]} and {aid!r} has {act_spaces[aid]}. Set "
                        "share_policy: False."
                    )
                if obs_spaces[aid] != obs_spaces[first]:
                    raise ValueError(
                        f"share_policy=True needs identical observation spaces, but "
                        f"{first!r} has {obs_spaces[first]['obs']} and {aid!r} has "
                        f"{obs_spaces[aid]['obs']}. Set env_config pad_observations: True "
                        "and agent_id_in_obs: True (MAPPO's rule), or share_policy: False."
                    )
            self.multi_agent(policies={SHARED_POLICY_ID}, policy_mapping_fn=map_to_shared_policy)
        else:
            # A list, not a set: RLlib builds (and seeds) the modules in this order,
            # and a set of strings iterates in a per-process (hash) order.
            self.multi_agent(policies=list(agents), policy_mapping_fn=map_agent_to_own_module)


__all__ = [
    "CRITIC_MODULE_ID",
    "SHARED_POLICY_ID",
    "MultiAgentEnvConfigMixin",
    "make_env_instance",
    "map_agent_to_own_module",
    "map_to_shared_policy",
]


def learner_torch_threads(config) -> Optional[int]:
    """The torch intra-op thread count ``torch_threads_per_learner`` asks for.

    ``"auto"``: the CPUs the learner has to itself while it updates. The learner in
    the driver (``num_learners=0``) gets the driver's CPUs plus the env runners'
    (MAPPG samples and updates in turn, so the runners' cores are idle during the
    update); a remote learner its ``num_cpus_per_learner``. Rounded down, at least
    1, at most the cores this process may run on. Counting only reserved CPUs keeps
    two trials that share cores at one thread each: a second OpenMP thread on a core
    that another process holds made updates 1.6-1.9x slower than one thread
    (benchmarks/phase_limit.py beside a busy process, 2 cores).
    """
    threads = getattr(config, "torch_threads_per_learner", None)
    if threads != "auto":
        return threads
    if int(config.num_learners or 0) == 0:
        cpus = float(config.num_cpus_for_main_process or 0) + (
            int(config.num_env_runners or 0) * float(config.num_cpus_per_env_runner or 0))
    else:
        per_learner = config.num_cpus_per_learner
        cpus = 1.0 if per_learner == "auto" else float(per_learner)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, int(cpus + 1e-9)))


def learner_thread_shards(config) -> int:
    """The thread shards per policy- and aux-phase minibatch ``learner_thread_shards`` asks
    for: "auto" is :func:`learner_torch_threads` (1 when that is None); configs
    without the option (MADDPG) get 1."""
    shards = getattr(config, "learner_thread_shards", 1)
    if shards == "auto":
        shards = learner_torch_threads(config) or 1
    return max(1, int(shards))
