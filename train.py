"""Train one algorithm on one env from its YAML hyperparameters into a run folder (RL Zoo's interface).

A thin entry point: the command line is :mod:`sb3_pearl_zoo.train` (``python train.py --help``), also
installed as ``python -m sb3_pearl_zoo``.
"""

import sys

from sb3_pearl_zoo.train import main

if __name__ == "__main__":
    sys.exit(main())
