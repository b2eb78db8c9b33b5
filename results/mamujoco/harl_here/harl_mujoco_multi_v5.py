"""HARL's MujocoMulti, rebuilt on gymnasium-robotics mamujoco_v1 (Gymnasium's -v5 tasks).

Replaces only the env constructor of PKU-MARL/HARL for a reference run beside
rllib-mappg: the same interface and the same observation rule as HARL's own class
(every agent: znorm([task observation, one-hot agent id]); state: znorm(task
observation)), the same done / bad_transition rule, actions mapped to the robot's
joints by mamujoco's factorization. Not part of rllib-mappg.
"""
import numpy as np
from gymnasium.spaces import Box
from gymnasium_robotics import mamujoco_v1


def _z(x):
    x = np.asarray(x, dtype=np.float64)
    return (x - np.mean(x)) / np.std(x)


class MujocoMulti:
    def __init__(self, env_args, **kwargs):
        scenario = env_args["scenario"].split("-")[0]  # "Walker2d-v2" -> "Walker2d"
        self.agent_conf = env_args["agent_conf"]
        self.episode_limit = int(env_args["episode_limit"])
        self.par = mamujoco_v1.parallel_env(scenario, self.agent_conf, agent_obsk=0,
                                            max_episode_steps=self.episode_limit)
        self.task = self.par.single_agent_env
        self.possible_agents = list(self.par.possible_agents)
        self.n_agents = len(self.possible_agents)
        self._seed = None
        self._seeded = False
        self.steps = 0
        obs, _ = self.task.reset()
        self._task_obs = obs
        self.obs_size = obs.shape[0] + self.n_agents
        self.share_obs_size = obs.shape[0]
        self.observation_space = [Box(low=-10, high=10, shape=(self.obs_size,)) for _ in range(self.n_agents)]
        self.share_observation_space = [Box(low=-10, high=10, shape=(self.share_obs_size,))
                                        for _ in range(self.n_agents)]
        self.action_space = tuple(self.par.action_space(a) for a in self.possible_agents)
        self.n = self.n_agents

    def get_obs(self):
        state = self._task_obs
        return [_z(np.concatenate([state, np.eye(self.n_agents, dtype=np.float32)[a]]))
                for a in range(self.n_agents)]

    def get_state(self):
        normed = _z(self._task_obs)
        return [normed for _ in range(self.n_agents)]

    def step(self, actions):
        local = {a: np.asarray(actions[i][: self.action_space[i].shape[0]], dtype=np.float64)
                 for i, a in enumerate(self.possible_agents)}
        global_action = self.par.map_local_actions_to_global_action(local)
        obs, reward, terminated, truncated, info_n = self.task.step(global_action)
        self._task_obs = obs
        self.steps += 1
        done_n = bool(terminated or truncated)
        info = dict(info_n)
        if done_n:
            # HARL's rule: an episode that ends before the limit is a true end.
            info["bad_transition"] = self.steps >= self.episode_limit
        rewards = [[float(reward)]] * self.n_agents
        dones = [done_n] * self.n_agents
        infos = [info for _ in range(self.n_agents)]
        return self.get_obs(), self.get_state(), rewards, dones, infos, None

    def reset(self, **kwargs):
        self.steps = 0
        if not self._seeded and self._seed is not None:
            obs, _ = self.task.reset(seed=self._seed)
            self._seeded = True
        else:
            obs, _ = self.task.reset()
        self._task_obs = obs
        return self.get_obs(), self.get_state(), None

    def seed(self, seed):
        self._seed = int(seed)
        self._seeded = False

    def render(self, **kwargs):
        return self.task.render()

    def close(self):
        self.task.close()

    def get_avail_actions(self):
        return None

    def get_env_info(self):
        return {"state_shape": self.share_obs_size, "obs_shape": self.obs_size,
                "n_actions": max(s.shape[0] for s in self.action_space),
                "n_agents": self.n_agents, "episode_limit": self.episode_limit,
                "action_spaces": self.action_space, "actions_dtype": np.float32,
                "normalise_actions": False}
