"""RFMP under LeRobot's real-time chunking engine, emulated frame by frame with exact inference delays: success,
DTWD, jerk and the distance of the actions from the manifold per (consumed, dropped, delay) case.

Usage:
    OMP_NUM_THREADS=1 python scripts/emulate_rtc.py --checkpoint outputs/rfmp_sphere/checkpoints/last/pretrained_model \\
        --variant sphere --output outputs/rtc_emulation/sphere.json

CONSUMED actions are executed while a chunk is computed, LeRobot's queue drops its first DROPPED rows and the policy
is told the inference delay DELAY (`--case CONSUMED:DROPPED:DELAY`, repeatable). Prints a Markdown table and writes
the JSON. See `experiments.rtc_emulation` and docs/smooth-motions.md.
"""

from experiments.rtc_emulation import main

if __name__ == "__main__":
    main()
