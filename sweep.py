"""Run a grid of algorithms x envs x seeds with Ray, each run exactly as ``train.py`` would run it.

A thin entry point: the command line is :mod:`sb3_pearl_zoo.sweep` (``python sweep.py --help``), also
installed as ``python -m sb3_pearl_zoo.sweep``.
"""

import sys

from sb3_pearl_zoo.sweep import main

if __name__ == "__main__":
    sys.exit(main())
