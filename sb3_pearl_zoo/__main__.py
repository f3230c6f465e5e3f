"""``python -m sb3_pearl_zoo``: train.py's command line, from any folder once the package is installed."""

import sys

from sb3_pearl_zoo.train import main

sys.exit(main())
