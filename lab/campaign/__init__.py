"""Campaigns: many in-process runs (grids over axes, Monte Carlo draws over the rig's
parameters) on one executor, local or a Dask cluster, into one tidy table.

``spec`` reads a campaign file into its runs; ``rows`` runs one into its row; ``executor``
is where runs go (shared with `lab tune`); ``table`` keeps the rows, resumable, and writes
the table; ``summary`` writes the report; ``drive`` ties them together for `lab campaign`.
"""
