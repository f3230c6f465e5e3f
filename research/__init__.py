"""Research on sb3-pearl, kept apart from the library (``sb3_pearl``) and the zoo (``sb3_pearl_zoo``).

``research/`` holds the studies and probes (``experiments/``), the helper scripts they share
(``scripts/``), their committed results (``results/``, run folders without models) and the lab notebook
(``notebook.md``); ``README.md`` lists every script with its command, result folder and finding.

It is a package, not an installed one, so that a study can import a helper of another folder
(``from research.scripts.reference_policies import still_policy``) without editing the import path. Run the
scripts from the repository root as modules: ``python -m research.experiments.task_inference --help``.
"""
