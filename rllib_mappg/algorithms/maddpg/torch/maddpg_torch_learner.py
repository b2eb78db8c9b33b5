"""MADDPG's torch learner: critic and actor gradient steps on joint replay batches,
then a Polyak step of every target network."""

from __future__ import annotations

from typing import Any, Dict, List, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ray.rllib.core.learner.torch.torch_learner import TorchLearner
from ray.rllib.utils.annotations import override

from rllib_mappg.multi_agent_config import learner_torch_threads
from rllib_mappg.names import CRITIC_MODULE_ID
from rllib_mappg.rllib_internals import learner as rllib_learner
from rllib_mappg.torch import distributed


class RunningRewardStats:
    """Running mean and variance of rewards (EPyMARL's ``standardise_rewards``),
    updated with every batch before it is used, as EPyMARL's RunningMeanStd."""

    def __init__(self, epsilon: float = 1e-4):
        self.mean, self.var, self.count = 0.0, 1.0, float(epsilon)

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float64)
        b_mean, b_var, b_count = float(x.mean()), float(x.var()), float(x.size)
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean += delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta ** 2 * self.count * b_count / total
        self.var, self.count = m2 / total, total

    def standardise(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / float(np.sqrt(self.var))

    def get_state(self) -> Dict[str, float]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def set_state(self, state: Dict[str, float]) -> None:
        self.mean, self.var, self.count = (float(state[k]) for k in ("mean", "var", "count"))


def polyak_update(pairs, tau: float) -> None:
    """target <- (1 - tau) * target + tau * online, parameter by parameter."""
    with torch.no_grad():
        for online, target in pairs:
            for p, tp in zip(online.parameters(), target.parameters()):
                tp.mul_(1.0 - tau).add_(p, alpha=tau)


class MADDPGTorchLearner(distributed.ExplicitSyncLearnerMixin, TorchLearner):
    """Runs MADDPG's updates (:meth:`maddpg_update`) on batches the algorithm draws
    from its replay buffer; RLlib's ``update()`` path (episodes through the learner
    connector) does not apply to replayed joint transitions.

    Per batch: (1) critic: y_i = r~ + gamma (1 - done) Q'_i(s', mu'_1(o'_1)..mu'_n(o'_n))
    with r~ the standardised team reward (``standardise_rewards``), target actions
    one-hot argmax of the target actors' logits (Discrete) or their tanh (Box), loss
    mean_i (Q_i(s, a) - y_i)^2; (2) actors: for each agent i, agent i's action from
    its current actor (straight-through Gumbel-softmax with ``gumbel_temperature``
    for Discrete, tanh for Box), every other agent's from its current actor too but
    detached (EPyMARL's MADDPGLearner), loss -mean_i Q_i + reg * mean(raw outputs^2);
    (3) Polyak step with ``tau`` on every target network. Gradients are clipped to
    ``grad_clip`` (global norm) per optimizer.
    """

    @override(TorchLearner)
    def build(self) -> None:
        threads = learner_torch_threads(self.config)
        if threads:
            torch.set_num_threads(int(threads))
        super().build()
        self._reward_stats = RunningRewardStats()
        self._sync_initial_weights()

    @override(TorchLearner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        raise NotImplementedError(
            "MADDPG trains through MADDPGTorchLearner.maddpg_update (joint replay "
            "batches), not through Learner.update()."
        )

    def _step(self, module_id: str, loss: torch.Tensor) -> float:
        optim = self.get_optimizer(module_id)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        params = [p for g in optim.param_groups for p in g["params"]]
        self._sync_gradients(params)
        norm = torch.nn.utils.clip_grad_norm_(params, float(self.config.grad_clip or 1e9))
        optim.step()
        return float(norm)

    def _check_finite(self, value: torch.Tensor, what: str) -> None:
        if not torch.isfinite(value):
            self._raise_or_defer_nonfinite(
                f"MADDPG's {what} is {float(value)}: training stops before applying it "
                "(checkpoints already written are intact). Lower lr, set grad_clip, keep "
                "standardise_rewards on, or check the env's rewards and observations."
            )

    def _encode(self, actions: torch.Tensor, dim: int, discrete: bool) -> torch.Tensor:
        if discrete:
            return F.one_hot(actions.long(), dim).float()
        return actions.float().clamp(-1.0, 1.0)

    def _per_agent(self, agent_modules: List[str], inputs: List[torch.Tensor], *,
                   target: bool) -> List[torch.Tensor]:
        """Each agent's raw actor outputs; agents sharing a module in one forward pass."""
        groups: Dict[str, List[int]] = {}
        for i, mid in enumerate(agent_modules):
            groups.setdefault(mid, []).append(i)
        out: List[Any] = [None] * len(agent_modules)
        for mid, idx in groups.items():
            module = self.module[mid]
            fn = module.target_outputs if target else module.raw_outputs
            if len(idx) == 1:
                out[idx[0]] = fn(inputs[idx[0]])
                continue
            # Same-module agents have the same observation width (validate() checks).
            rows = fn(torch.cat([inputs[i] for i in idx], 0))
            for i, part in zip(idx, torch.split(rows, [len(inputs[i]) for i in idx])):
                out[i] = part
        return out

    def maddpg_update(self, batches: Sequence[Any], *, agent_modules: List[str],
                      action_dims: List[int], discrete: List[bool]) -> Dict[str, float]:
        """One gradient step of the critic and of the actors per batch, then Polyak.

        ``batches``: one entry per update, each a joint-transition batch (dict) or,
        with several learners, a list of one batch per learner (learner r trains on
        entry r; the gradients are averaged over the learners, and the reward
        statistics are updated with all entries' rewards).

        ``agent_modules[i]`` is agent i's actor module id, in the critic's agent
        order. Returns the means over the batches of ``critic_loss``, ``actor_loss``,
        ``q_mean``, ``target_mean``, ``critic_grad_norm``, ``actor_grad_norm``.
        """
        cfg = self.config
        critic = self.module[CRITIC_MODULE_ID]
        actor_ids = list(dict.fromkeys(agent_modules))
        n = len(agent_modules)
        logs: Dict[str, List[float]] = {k: [] for k in (
            "critic_loss", "actor_loss", "q_mean", "target_mean", "critic_grad_norm",
            "actor_grad_norm")}
        rank = distributed.rank()
        for group in batches:
            # One batch per learner and update (a list), or one batch (a dict).
            group = [group] if isinstance(group, dict) else list(group)
            batch = group[rank]
            # Replay rows arrive as numpy: onto the learner's device (a GPU learner).
            dev = self.device
            t = {k: torch.as_tensor(np.asarray(v), device=dev) for k, v in batch.items()
                 if not isinstance(v, list)}
            obs = [torch.as_tensor(o, dtype=torch.float32, device=dev) for o in batch["obs"]]
            next_obs = [torch.as_tensor(o, dtype=torch.float32, device=dev)
                        for o in batch["next_obs"]]
            acts = [torch.as_tensor(a, device=dev) for a in batch["actions"]]
            state, next_state = t["state"].float(), t["next_state"].float()
            reward = t["reward"].float()
            done = t["terminated"].float()
            if cfg.standardise_rewards:
                # All learners' rewards of this update: the statistics stay the same
                # on every learner (and equal one learner's on the pooled batch).
                self._reward_stats.update(np.concatenate([
                    np.asarray(b["reward"]).reshape(-1) for b in group]))
                reward = self._reward_stats.standardise(reward)

            # (1) Critic.
            with torch.no_grad():
                target_raw = self._per_agent(agent_modules, next_obs, target=True)
                target_joint = []
                for i in range(n):
                    raw = target_raw[i]
                    if discrete[i]:
                        target_joint.append(F.one_hot(raw.argmax(-1), action_dims[i]).float())
                    else:
                        target_joint.append(torch.tanh(raw))
                target_q = critic.target_q_values(next_state, torch.cat(target_joint, -1))
                y = reward.unsqueeze(-1) + cfg.gamma * (1.0 - done).unsqueeze(-1) * target_q
            joint = torch.cat([self._encode(acts[i], action_dims[i], discrete[i])
                               for i in range(n)], -1)
            q = critic.q_values(state, joint)
            critic_loss = ((q - y) ** 2).mean()
            self._check_finite(critic_loss, "critic loss")
            logs["critic_grad_norm"].append(self._step(CRITIC_MODULE_ID, critic_loss))

            # (2) Actors.
            raws, own = self._per_agent(agent_modules, obs, target=False), []
            for i, raw in enumerate(raws):
                if discrete[i]:
                    own.append(F.gumbel_softmax(raw, tau=cfg.gumbel_temperature, hard=True))
                else:
                    own.append(torch.tanh(raw))
            rows = []
            for i in range(n):
                parts = [own[j] if j == i else own[j].detach() for j in range(n)]
                rows.append(torch.cat(parts, -1))
            q_pi = critic.q_values(state, torch.stack(rows, dim=1))
            reg = torch.stack([(r ** 2).mean() for r in raws]).mean()
            actor_loss = -q_pi.mean() + cfg.reg * reg
            self._check_finite(actor_loss, "actor loss")
            for mid in actor_ids:
                self.get_optimizer(mid).zero_grad(set_to_none=True)
            # The actor loss also reaches the critic's parameters: clear them after.
            actor_loss.backward()
            self._sync_gradients([
                p for mid in actor_ids
                for g in self.get_optimizer(mid).param_groups for p in g["params"]])
            norms = []
            for mid in actor_ids:
                optim = self.get_optimizer(mid)
                params = [p for g in optim.param_groups for p in g["params"]]
                norms.append(float(torch.nn.utils.clip_grad_norm_(
                    params, float(cfg.grad_clip or 1e9))))
                optim.step()
            self.get_optimizer(CRITIC_MODULE_ID).zero_grad(set_to_none=True)

            # (3) Targets.
            pairs = list(critic.target_pairs())
            for mid in actor_ids:
                pairs += self.module[mid].target_pairs()
            polyak_update(pairs, cfg.tau)

            logs["critic_loss"].append(critic_loss.item())
            logs["actor_loss"].append(actor_loss.item())
            logs["q_mean"].append(q.detach().mean().item())
            logs["target_mean"].append(float(y.mean()))
            logs["actor_grad_norm"].append(float(np.mean(norms)))
        return {k: float(np.mean(v)) for k, v in logs.items() if v}

    def set_noise_log_std(self, log_std: float) -> None:
        """Sets every actor's exploration-noise log-std (Box actions; synced with the weights)."""
        for mid in self.module.keys():
            module = self.module[mid]
            if mid != CRITIC_MODULE_ID and hasattr(module, "noise_log_std"):
                module.noise_log_std.fill_(float(log_std))

    @override(TorchLearner)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        if rllib_learner.wants_component(self, "maddpg_reward_stats", components, not_components):
            state["maddpg_reward_stats"] = self._reward_stats.get_state()
        return state

    @override(TorchLearner)
    def set_state(self, state) -> None:
        super().set_state(state)
        if "maddpg_reward_stats" in state:
            self._reward_stats.set_state(state["maddpg_reward_stats"])
