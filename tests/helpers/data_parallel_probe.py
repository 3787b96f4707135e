"""`lerobot-train` as one process of `accelerate launch`, recording what this process drew and ended with.

usage: accelerate launch ... tests/data_parallel_probe.py RECORD_DIR <lerobot-train arguments>

Runs LeRobot's own entry point (`lerobot.scripts.lerobot_train:main`, what `lerobot-train` runs) and then writes
`RECORD_DIR/rank<RANK>.pt`: the seed of RFMP's training generator at every update of this process, and the policy's
final state dict (trained weights, EMA weights, update count).
"""

import os
import sys

import torch

from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

seeds: list[int] = []
policies: list[RFMPPolicy] = []
training_generator = RFMPPolicy._training_generator


def recording_training_generator(self: RFMPPolicy, device: torch.device) -> torch.Generator:
    policies[:] = [self]
    generator = training_generator(self, device)
    seeds.append(generator.initial_seed())
    return generator


if __name__ == "__main__":
    record_dir = sys.argv.pop(1)
    RFMPPolicy._training_generator = recording_training_generator
    from lerobot.scripts.lerobot_train import main

    main()
    torch.save({"seeds": seeds, "state": policies[0].state_dict()}, f"{record_dir}/rank{os.environ['RANK']}.pt")
