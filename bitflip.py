"""The bit-flipping toy of Hindsight Experience Replay (Andrychowicz et al. 2017, Section 3.1).

State and goal are n bits; an action flips one bit; the reward is -1 until the state equals the
goal, and 0 when it does; an episode lasts n steps. Without HER an agent almost never sees a 0
reward once n grows past about 13; with HER it solves n = 50.

A Gymnasium goal env, so that `oe.py` treats it exactly like the Fetch tasks: dict observation
(`observation`, `achieved_goal`, `desired_goal`), a vectorised `compute_reward`, `is_success` in info.

Actions: one choice out of n+1, flip bit i for i < n, and flip nothing for i = n. The extra
"nothing" option is what makes a fixed horizon work: success is judged at the last step, as on the
Fetch tasks, so an agent that reaches the goal early must be able to stay there instead of being
forced to flip a bit away from it. It is still at most one flip per step, as in the HER paper, and
the episode still has exactly n steps.
  discrete=True (the default): a Discrete(n+1) action, which oe.py learns with DQN, as the HER
      paper did (one Q-value per action);
  discrete=False: a continuous action in [-1, 1]^(n+1) mapped to the choice i = argmax(a), which
      oe.py learns with DDPG (the actor's output scores the options).
"""
import gymnasium as gym
import numpy as np
from gymnasium import spaces

ENV_ID = "BitFlip-v0"


class BitFlipEnv(gym.Env):
    """n-bit flipping with a sparse reward; horizon n is set by `gym.make(..., max_episode_steps=n)`."""

    metadata = {"render_modes": []}

    def __init__(self, n_bits: int = 10, discrete: bool = True):
        if n_bits < 1:
            raise ValueError(f"n_bits must be at least 1, got {n_bits}")
        self.n_bits, self.discrete = n_bits, discrete
        bits = spaces.Box(0.0, 1.0, shape=(n_bits,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {"observation": bits, "achieved_goal": bits, "desired_goal": bits})
        self.action_space = spaces.Discrete(n_bits + 1) if discrete else \
            spaces.Box(-1.0, 1.0, shape=(n_bits + 1,), dtype=np.float32)
        self.state = np.zeros(n_bits, np.float32)
        self.goal = np.zeros(n_bits, np.float32)

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """0 where achieved == desired (every bit), else -1; works on a batch (..., n)."""
        return -np.any(achieved_goal != desired_goal, axis=-1).astype(np.float32)

    def _obs(self):
        return {"observation": self.state.copy(), "achieved_goal": self.state.copy(),
                "desired_goal": self.goal.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.integers(0, 2, self.n_bits).astype(np.float32)
        self.goal = self.np_random.integers(0, 2, self.n_bits).astype(np.float32)
        return self._obs(), {}

    def step(self, action):
        # discrete: the choice itself (oe.py passes it as a 1-element float array); continuous: the argmax
        i = int(np.asarray(action).reshape(-1)[0]) if self.discrete else int(np.argmax(action))
        if i < self.n_bits:
            self.state[i] = 1.0 - self.state[i]
        reward = float(self.compute_reward(self.state, self.goal))
        return self._obs(), reward, False, False, {"is_success": float(reward == 0.0)}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=BitFlipEnv)
