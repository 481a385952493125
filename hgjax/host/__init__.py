"""A sweep run on the host; nothing here is traced.

`sweep` reads and checks the sweep file and expands it to one row per trial; `checks`
refuses what cannot run before anything is written; `program` picks the devices, the
batch and the cast and compiles the batched trial of `hgjax.trial` once; `columns` turns
table rows into the trial's inputs and its results into columns; `rundir` keeps the run
directory and what each chunk finished; `runner` tells the story of a run with them;
`workers` holds the processes `hgjax run` draws its pictures in; `cores` gives the
commands one JAX CPU device per core.
"""
