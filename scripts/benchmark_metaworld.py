"""RFMP against LeRobot's diffusion policy on MetaWorld tasks from MetaWorld's scripted experts (state-based): record,
train, evaluate and time both policies per task (`experiments.metaworld`).

    OMP_NUM_THREADS=1 python scripts/benchmark_metaworld.py --output-dir outputs/metaworld/bench --tasks reach-v3
"""

from experiments.metaworld import main

if __name__ == "__main__":
    main()
