"""Compare how each new RFMP chunk continues the previous one on trained checkpoints (`experiments.continuation`)."""

from experiments.continuation import main

if __name__ == "__main__":
    main()
