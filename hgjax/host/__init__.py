"""A sweep run on the host: the sweep file, the run directory, the compiled program.

Nothing here is traced: it reads sweeps and meshes, checks them, cuts trials into chunks,
compiles the batched trial of `hgjax.trial` once and feeds it, and writes the run.
"""
