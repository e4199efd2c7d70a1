"""Numba kernels: every hot loop of the project lives here, batched over poses, particles and beams.

Modules:
- ``raycast``: exact grid ray casting (DDA) on dense grids, used by the simulator and tests.
- ``tilemap``: copy-on-write tiled occupancy grids shared between particles.
- ``scoring``: measurement likelihoods of batches of poses against particles' own maps,
  hill-climbing scan matching and the FastSLAM 2.0 Gaussian proposal.
- ``motion``: the odometry motion model (sampling and density).
- ``resample``: low-variance resampling.
- ``landmarks``: per-particle landmark EKF updates (FastSLAM 1.0).

Random numbers never come from numba's global generator: callers draw them from a seeded
``numpy.random.Generator`` and pass the arrays in.
"""
