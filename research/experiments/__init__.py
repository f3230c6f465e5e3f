"""Studies and probes: each module is a script, run as ``python -m research.experiments.<name>``."""
