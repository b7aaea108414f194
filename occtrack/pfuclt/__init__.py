"""PF-UCLT: unified cooperative localisation and object tracking with a particle filter.

Implements Algorithm 1 of Ahmad, Lawless & Lima, "An Online Scalable Approach to Unified
Multirobot Cooperative Localization and Object Tracking", IEEE T-RO 2017, together with the
dataset format, a dataset generator and the ``generate-dataset`` / ``estimate`` commands.

Modules (one job each):

- :mod:`occtrack.pfuclt.dataset`: the dataset folder format (reader, writer, validation).
- :mod:`occtrack.pfuclt.generator`: simulated team datasets (paper Section V).
- :mod:`occtrack.pfuclt.motion`: odometry and object motion models (Algorithm 1 lines 5-10).
- :mod:`occtrack.pfuclt.likelihood`: landmark and object observation likelihoods (Eq. 10).
- :mod:`occtrack.pfuclt.rearrange`: sorting and greedy swapping of sub-particles (lines 16-24).
- :mod:`occtrack.pfuclt.resample`: low-variance and multinomial resampling (line 26).
- :mod:`occtrack.pfuclt.filter`: the estimator itself, one instance per robot.
- :mod:`occtrack.pfuclt.runner`: feeding a dataset to the estimator step by step.
- :mod:`occtrack.pfuclt.metrics`: the paper's error metrics (Section IV-C).
- :mod:`occtrack.pfuclt.baselines`: the ``independent``, ``ekf`` and ``mmgo`` baselines.
- :mod:`occtrack.pfuclt.experiment_runs` / :mod:`occtrack.pfuclt.experiment_plots`: the paper's
  experiments (Figs. 2-4, 6-9 in simulation) and their box plots.
- :mod:`occtrack.pfuclt.commands`: the command-line sub-commands; :mod:`occtrack.pfuclt.experiments`
  the ``experiment pfuclt-*`` commands.

Importing this package imports nothing heavy; import the sub-modules you need.
"""
