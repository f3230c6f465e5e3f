"""``python -m sb3_pearl.plots SUBCOMMAND ...``: see :mod:`sb3_pearl.plots.cli`."""

from sb3_pearl.plots.cli import main

if __name__ == "__main__":
    main()
