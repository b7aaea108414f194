"""Baselines of the PF-UCLT paper behind ``occtrack estimate --method`` (Sections V-A and VI-A).

- :mod:`occtrack.pfuclt.baselines.independent`: one PF per robot, object estimates fused (V-A).
- :mod:`occtrack.pfuclt.baselines.ekf`: a joint EKF over all robot poses and the object.
- :mod:`occtrack.pfuclt.baselines.mmgo`: offline nonlinear least squares (MMG-O, ref. [5]): Levenberg-Marquardt on block-tridiagonal normal equations (:mod:`~occtrack.pfuclt.baselines.mmgo_linalg`).

The ``naive`` joint PF is :class:`occtrack.pfuclt.filter.PFUCLT` with ``rearrange=False``.
"""
