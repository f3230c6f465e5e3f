"""The zoo layer of sb3-pearl (as RL-Zoo is to Stable-Baselines3): the algorithm registry, config
resolution from the YAML files, run folders and their logs, checkpoints, the SAC baselines, plots and
sweeps. ``train.py`` and ``sweep.py`` are thin entry points over it; the library (``sb3_pearl``) imports
nothing from here."""
