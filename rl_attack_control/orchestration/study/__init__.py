"""
Studies (SPEC §7): many resolved scenarios run on an engine, one table of results, a summary.

Many resolved scenarios run on an engine, one tidy table of results and a summary.
:mod:`.spec` reads a study into points and runs, :mod:`.engines` runs batches of them (local
processes or Dask), :mod:`.runner` keeps the folder, the journal and the faults,
:mod:`.results` writes the tables and :mod:`.summary` the summary and its plots.
"""
