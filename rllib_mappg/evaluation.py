"""Evaluate a MAPPG / MAPPO / MADDPG checkpoint in this process, without Ray or env runners.

``evaluate_checkpoint(path)`` rebuilds the checkpoint's env (its ``env_config``,
optionally overridden), loads the actor modules (the learner-only critic is not
needed to act) and plays full episodes as RLlib's multi-agent env runner does:
agents mapped by the config's ``policy_mapping_fn`` once per episode, one batched
forward pass per module and step, GRU states from ``get_initial_state()`` carried
across steps, actions from the module's own ``compute_actions`` (greedy: the
distribution's deterministic action, as RLlib's ``GetActions``; Box actions
unsquashed or clipped as ``NormalizeAndClipActions`` sends them). Episode ``i``
resets the env and seeds torch's sampling (in a forked RNG) with ``seed + i``, so
a checkpoint, seed and options give the same returns. The team return is the sum
of all agents' returns over their number, as ``TeamReturnCallback`` logs it.
``rllib evaluate`` (``cli/evaluate.py``) runs this; videos: ``videos.py``.
"""

from __future__ import annotations

import logging
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np

from rllib_mappg.checkpoints import (  # noqa: F401 (load_*: public here too)
    load_actor_modules,
    load_checkpoint_config,
    load_modules,
    read_checkpoint,
)
from rllib_mappg.rllib_internals import env_runner as rllib_env_runner
from rllib_mappg.videos import check_video_path, headless_mujoco_gl, render_fps, write_video

logger = logging.getLogger(__name__)

__all__ = [
    "load_checkpoint_config",
    "load_actor_modules",
    "evaluate_checkpoint",
]

def _build_env(env: Any, env_config: Dict[str, Any]):
    from rllib_mappg.envs import ENV_CREATORS, make_env

    if isinstance(env, str) and env in ENV_CREATORS:
        return make_env(env, env_config)
    # Another registered env name (register_env) or an env class.
    from rllib_mappg.algorithms.mappg.mappg import make_env_instance

    return make_env_instance(env, env_config)


def _local_space(space: Any) -> Any:
    """The part of an observation space that acting reads (``obs`` of Dict(obs, state))."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Dict) and "obs" in space.spaces and "state" in space.spaces:
        return space["obs"]
    return space


def _check_spaces(env: Any, agent: str, module_id: str, module: Any) -> None:
    env_obs = _local_space(env.get_observation_space(agent))
    mod_obs = _local_space(module.observation_space)
    if getattr(env_obs, "shape", None) != getattr(mod_obs, "shape", None):
        raise ValueError(
            f"Agent {agent!r} observes {env_obs} in this env, but module {module_id!r} was "
            f"trained on {mod_obs}: the env_config override changes what the agents observe. "
            "Evaluate with the checkpoint's agent count and observation settings."
        )
    env_act = env.get_action_space(agent)
    if env_act != module.action_space:
        raise ValueError(
            f"Agent {agent!r} has action space {env_act} in this env, but module "
            f"{module_id!r} was trained with {module.action_space}."
        )


def _stats(values: list) -> Dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()),
            "max": float(a.max())}


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def act(module: Any, observations: list, states: list, *, explore: bool,
        normalize_actions: bool, clip_actions: bool) -> Tuple[list, list]:
    """Env actions and next states of the agents that share ``module``, in one
    batched ``compute_actions`` call (the acting path deployed policies use)."""
    # Decentralised execution: only each agent's local observation is passed on.
    local = np.stack([o["obs"] for o in observations])
    state = ({k: np.stack([s[k] for s in states]) for k in states[0]}
             if states and states[0] else {})
    actions, next_state = module.compute_actions(
        local, state, explore=bool(explore), normalize_actions=bool(normalize_actions),
        clip_actions=bool(clip_actions))
    if not next_state:  # a feed-forward actor (MADDPG)
        return list(actions), [{} for _ in observations]
    return list(actions), [{k: v[i] for k, v in next_state.items()}
                           for i in range(len(observations))]


def evaluate_checkpoint(
    path: Any,
    *,
    episodes: int = 10,
    explore: bool = False,
    env_config: Optional[Mapping[str, Any]] = None,
    seed: int = 0,
    trust_unverified: bool = False,
    video: Any = None,
    video_fps: Optional[float] = None,
    video_max_frames: int = 500,
) -> Dict[str, Any]:
    """Runs ``episodes`` full episodes of a MAPPG/MAPPO/MADDPG checkpoint in this process.

    Args:
        path: The algorithm checkpoint directory (``algo.save_to_path`` or Tune's
            ``checkpoint_00000N``). Nothing is written there.
        episodes: Number of episodes (>= 1).
        explore: False: greedy actions (the distribution's deterministic action);
            True: sampled actions (``forward_exploration``), as in training.
        env_config: Keys merged over the checkpoint's ``env_config`` (e.g.
            ``{"max_cycles": 50}``); they must not change the agents' spaces.
        seed: Episode ``i`` resets the env with ``seed + i`` and seeds torch's
            action sampling with ``seed + i``.
        trust_unverified: also evaluate a checkpoint without a manifest (see
            :func:`load_checkpoint_config`).
        video: a ``.gif`` or ``.mp4`` path: the first episode's frames (the reset
            and every step, at most ``video_max_frames``) are written there; the env
            is built with ``render_mode="rgb_array"``. ``.mp4`` needs imageio-ffmpeg
            (the ``video`` extra).
        video_fps: frames per second of the video (default: the env's
            ``render_fps``, at most 50, GIF's limit).
        video_max_frames: the most frames the video keeps, the reset's included; the
            episode runs on to its end either way, scored as without a video.

    Returns:
        A JSON-serialisable dict: ``checkpoint``, ``algorithm``, ``env``,
        ``env_config`` (the one used), ``episodes``, ``explore``, ``seed``,
        ``team_return`` and ``episode_length`` (each ``{"mean", "std", "min",
        "max"}``; std is the population std), ``returns`` and ``lengths`` (per
        episode, in order), and with ``video`` also ``video`` (its path) and
        ``video_frames``. Team return = one agent's return (see module doc).

    Raises:
        FileNotFoundError, ValueError: bad path / not a MAPPG checkpoint (see
            :func:`load_checkpoint_config`), a bad ``env_config`` (the env adapters
            name unknown keys and scenarios), or spaces that no longer match.
    """
    import torch

    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}.")
    if env_config is not None and not isinstance(env_config, Mapping):
        raise ValueError(f"env_config must be a mapping, got {env_config!r}.")

    p, algo_cls, config = read_checkpoint(path, trust_unverified)
    if config.env is None:
        raise ValueError(f"The config stored in {p} names no env.")
    for side in ("env_to_module", "module_to_env"):
        if rllib_env_runner.user_connector_builder(config, side) is not None:
            logger.warning(
                "The checkpoint's config has a custom %s_connector; this evaluator feeds "
                "raw env observations to the modules and does not apply it.", side)
    merged_env_config = dict(config.env_config or {})
    merged_env_config.update(env_config or {})
    video_path = check_video_path(video) if video is not None else None
    if video_path is not None:
        merged_env_config["render_mode"] = "rgb_array"
        headless_mujoco_gl(config.env)
    modules = load_modules(p)

    env = _build_env(config.env, merged_env_config)
    returns, lengths = [], []
    frames: Optional[list] = [] if video_path is not None else None
    try:
        agent_module = {a: _module_of(a, config.policy_mapping_fn, modules)
                        for a in env.possible_agents}
        for agent, mid in agent_module.items():
            _check_spaces(env, agent, mid, modules[mid])
        with torch.random.fork_rng(devices=[]):
            for ep in range(int(episodes)):
                torch.manual_seed(int(seed) + ep)
                ep_return, ep_len = _run_episode(
                    env, int(seed) + ep, agent_module, modules, explore, config,
                    frames=frames if ep == 0 else None, max_frames=int(video_max_frames),
                )
                returns.append(ep_return)
                lengths.append(ep_len)
    finally:
        env.close()

    env_name = config.env if isinstance(config.env, str) else getattr(
        config.env, "__qualname__", repr(config.env))
    extra: Dict[str, Any] = {}
    if video_path is not None:
        fps = video_fps or min(float(render_fps(env)), 50.0)
        write_video(frames or [], video_path, fps)
        extra = {"video": str(video_path), "video_frames": len(frames or [])}
    return {
        "checkpoint": str(p),
        "algorithm": algo_cls.__name__,
        "env": env_name,
        "env_config": _jsonable(merged_env_config),
        "episodes": int(episodes),
        "explore": bool(explore),
        "seed": int(seed),
        "team_return": _stats(returns),
        "episode_length": _stats(lengths),
        "returns": [float(r) for r in returns],
        "lengths": [int(n) for n in lengths],
        **extra,
    }


def _module_of(agent: str, mapping_fn, modules: Dict[str, Any]) -> str:
    mid = mapping_fn(agent, None)
    if mid not in modules:
        raise ValueError(
            f"policy_mapping_fn maps agent {agent!r} to module {mid!r}, but the "
            f"checkpoint holds the actor modules {sorted(modules)}.")
    return mid


def _run_episode(env, env_seed, agent_module, modules, explore, config,
                 frames: Optional[list] = None, max_frames: int = 500):
    """One episode; returns (team return, length in env steps). With ``frames``, appends
    ``env.render()`` after the reset and after each step (up to ``max_frames``)."""
    acting = dict(explore=explore, normalize_actions=getattr(config, "normalize_actions", True),
                  clip_actions=getattr(config, "clip_actions", False))
    obs, _ = env.reset(seed=env_seed)
    if frames is not None:
        frames.append(env.render())
    states: Dict[str, Any] = {}
    agent_returns: Dict[str, float] = {}
    done_agents: set = set()
    length = 0
    while True:
        by_module: Dict[str, list] = {}
        for agent in (a for a in obs if a not in done_agents):
            if agent not in agent_module:  # an agent that joined mid-run
                agent_module[agent] = _module_of(agent, config.policy_mapping_fn, modules)
            by_module.setdefault(agent_module[agent], []).append(agent)
        actions = {}
        for mid, group in by_module.items():
            for agent in group:
                if agent not in states:
                    states[agent] = modules[mid].get_initial_state()
            acts, next_states = act(modules[mid], [obs[a] for a in group],
                                    [states[a] for a in group], **acting)
            for agent, action, state in zip(group, acts, next_states):
                actions[agent], states[agent] = action, state
        if not actions:
            # Every agent that observed something is done, but the env did not end
            # the episode: stop rather than loop forever.
            break
        obs, rewards, terminateds, truncateds, _ = env.step(actions)
        length += 1
        if frames is not None and len(frames) < max_frames:
            frames.append(env.render())
        for agent, reward in rewards.items():
            agent_returns[agent] = agent_returns.get(agent, 0.0) + float(reward)
        if terminateds.get("__all__") or truncateds.get("__all__"):
            break
        done_agents.update(a for a in set(terminateds) | set(truncateds)
                           if a != "__all__" and (terminateds.get(a) or truncateds.get(a)))
    return sum(agent_returns.values()) / max(1, len(agent_returns)), length
