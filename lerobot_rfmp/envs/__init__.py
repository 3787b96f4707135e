"""The LASA environment; importing this package registers `lerobot_rfmp/LASA-v0` with gymnasium and `lasa` with
LeRobot's `EnvConfig`."""

import gymnasium as gym

from lerobot_rfmp.envs.configuration_lasa import LasaEnvConfig
from lerobot_rfmp.envs.lasa_env import DEFAULT_EPISODE_LENGTH, LASA_GYM_ID, LasaEnv

if LASA_GYM_ID not in gym.registry:
    gym.register(LASA_GYM_ID, entry_point=LasaEnv, max_episode_steps=DEFAULT_EPISODE_LENGTH)

__all__ = ["LASA_GYM_ID", "LasaEnv", "LasaEnvConfig"]
