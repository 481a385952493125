"""One grasp-search trial as pure JAX: everything here is traced, jitted and vmapped.

The parameters (`params`), the control law (`controller`), the per-finger state machine
(`machine`), ray casts against a mesh held as arrays (`geometry`), the fingers' MJX
kinematics (`kinematics`), one probe (`probe`), the whole trial (`rollout`) and the lane
pool that steps many (`pool`). Nothing here reads a file, a global setting or the clock.
"""
