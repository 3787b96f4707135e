"""LeRobot configuration of the simulated LASA robot (`--robot.type=lasa_sim`)."""

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig

from lerobot_rfmp.envs.lasa_env import STARTS, check_settings
from lerobot_rfmp.lasa import load_demonstrations
from lerobot_rfmp.policy.validation import config_errors_logged


@RobotConfig.register_subclass("lasa_sim")
@dataclass(kw_only=True)
class LasaRobotConfig(RobotConfig):
    """The LASA system as a simulated robot that `lerobot-rollout` drives (see `lerobot_rfmp.robots.LasaRobot`).

    Args:
        shape: The LASA shape, one of `lerobot_rfmp.lasa.AVAILABLE_SHAPES` (e.g. "Sshape", "WShape", "Multi_L").
        variant: "euclidean" (positions in millimetres on R^2), "sphere" (unit vectors of S^2), "orientation"
            (unit quaternions (qw, qx, qy, qz) of S^3) or "pose" ([x, y, z, qw, qx, qy, qz, gripper]), as in the
            datasets of `lerobot-rfmp-convert-lasa --variant`.
        start: "demo" starts from the start of demonstration `seed % n_demos`; "random" from a random
            demonstration's start plus Gaussian noise of `start_noise` (both drawn from `seed`), as the LASA
            environment's `reset(seed=seed)` does.
        seed: Chooses the start (see `start`); every `connect()` starts there again.
        start_noise: Standard deviation of the "random" start noise, as a fraction of the demonstrations' extent
            (their largest distance to the goal).
    """

    shape: str = "Sshape"
    variant: str = "euclidean"
    start: str = "demo"
    seed: int = 0
    start_noise: float = 0.05

    def __post_init__(self):
        super().__post_init__()
        with config_errors_logged("LasaRobotConfig"):
            if self.start not in STARTS:
                raise ValueError(f"`start` must be one of {STARTS}. Got {self.start!r}.")
            if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
                raise ValueError(f"`seed` must be a non-negative integer. Got {self.seed!r}.")
            check_settings({"start_noise": self.start_noise})
            load_demonstrations(self.shape, self.variant)  # a ValueError names the valid shapes and variants
