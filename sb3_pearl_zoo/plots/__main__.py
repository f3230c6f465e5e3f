"""``python -m sb3_pearl_zoo.plots SUBCOMMAND ...``: see :mod:`sb3_pearl_zoo.plots.cli`."""

from sb3_pearl_zoo.plots.cli import main

if __name__ == "__main__":
    main()
