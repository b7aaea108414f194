"""Baselines of the PF-UCLT paper behind ``occtrack estimate --method`` (Sections V-A and VI-A).

- :mod:`occtrack.pfuclt.baselines.independent`: one PF per robot, object estimates fused (V-A).
- :mod:`occtrack.pfuclt.baselines.ekf`: a joint EKF over all robot poses and the object.
- :mod:`occtrack.pfuclt.baselines.mmgo`: offline nonlinear least squares (MMG-O, ref. [5]),
  Levenberg-Marquardt (:mod:`~occtrack.pfuclt.baselines.mmgo_solve`) over the factors of
  :mod:`~occtrack.pfuclt.baselines.mmgo_factors` from the start point of
  :mod:`~occtrack.pfuclt.baselines.mmgo_start`, on block-tridiagonal normal equations
  (:mod:`~occtrack.pfuclt.baselines.mmgo_linalg`).

The ``naive`` joint PF is :class:`occtrack.pfuclt.filter.PFUCLT` with ``rearrange=False``. Each
baseline is registered by name in :mod:`occtrack.pfuclt.methods`; none imports the runner.
"""
