"""LeRobot's asynchronous robot client for one episode on `lasa_sim`, with the robot's motion in a file: what
`experiments.async_inference` runs.

Usage: `python -m experiments.logged_client TRACE_FILE ACTIONS SECONDS <robot_client arguments>`.

It runs LeRobot's own client (`lerobot.async_inference.robot_client`'s `async_client`) unchanged; the simulated
robot's `send_action` additionally keeps each action sent and the position moved to, and ends the client after
ACTIONS executed actions (the episode), or after SECONDS whatever it executed (a server that stopped answering).
TRACE_FILE then holds {"actions": [...], "positions": [...], "timed_out": bool} as JSON. LeRobot's client otherwise
runs until interrupted: it has no episodes.
"""

import json
import signal
import sys
from pathlib import Path

from lerobot_rfmp.robots import LasaRobot


class EpisodeOver(Exception):
    """Raised in the client's control loop (the main thread) to end it: its `finally` stops the client."""


def main() -> None:
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    trace_file, actions_per_episode, seconds = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    del sys.argv[1:4]
    trace = {"actions": [], "positions": [], "timed_out": False}
    send_action = LasaRobot.send_action

    def logged_send_action(robot: LasaRobot, action: dict) -> dict:
        moved = send_action(robot, action)
        trace["actions"].append(list(action.values()))
        trace["positions"].append(list(moved.values()))
        if len(trace["actions"]) == actions_per_episode:
            raise EpisodeOver
        return moved

    def timed_out(signum, frame):
        trace["timed_out"] = True
        raise EpisodeOver

    LasaRobot.send_action = logged_send_action
    from lerobot.async_inference.robot_client import async_client
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    signal.signal(signal.SIGALRM, timed_out)
    signal.alarm(seconds)
    try:
        async_client()
    except EpisodeOver:
        pass
    finally:
        signal.alarm(0)
        trace_file.write_text(json.dumps(trace))


if __name__ == "__main__":
    main()
