"""`lerobot-rollout` with its real-time chunking log in a file: what `rollout_rtc` runs.

Usage: `python -m experiments.logged_rollout LOG_FILE <lerobot-rollout arguments>`.

It runs LeRobot's own entry point (`lerobot.scripts.lerobot_rollout:main`, what `lerobot-rollout` runs) with the
RTC engine's left-over aligned to the new chunk (`lerobot_rfmp.robots.rtc_left_over`: it starts at the observation's
own step, as `predict_action_chunk` takes it) and one more log handler: the debug lines of the RTC engine (one per chunk: "RTC inference latency=...") and of
its action queue (one per chunk merged with RTC: "real_delay: d, ...", the chunk's latency in control steps, rounded
up, and the actions dropped from its start) go to LOG_FILE. `lerobot-rollout`'s console shows INFO and above only.
"""

import logging
import sys

RTC_LOGGERS = ("lerobot.rollout.inference.rtc", "lerobot.policies.rtc.action_queue")


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    handler = logging.FileHandler(sys.argv.pop(1))
    handler.setFormatter(logging.Formatter("%(name)s %(message)s"))
    for name in RTC_LOGGERS:
        logger = logging.getLogger(name)
        logger.setLevel(logging.DEBUG)
        logger.addHandler(handler)
    from lerobot.scripts.lerobot_rollout import main as lerobot_rollout

    from lerobot_rfmp.robots.rtc_left_over import use_observation_step_left_over

    use_observation_step_left_over()
    lerobot_rollout()


if __name__ == "__main__":
    main()
