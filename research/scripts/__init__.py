"""Helper scripts of the research: reference policies of every env and the export of run folders.

Run each as ``python -m research.scripts.<name>``; the studies import them as ``research.scripts.<name>``.
"""
