"""PF-UCLT: unified cooperative localisation and object tracking with a particle filter.

Implements Algorithm 1 of Ahmad, Lawless & Lima, "An Online Scalable Approach to Unified
Multirobot Cooperative Localization and Object Tracking", IEEE T-RO 2017, together with the
dataset format, a dataset generator, the baselines and the ``generate-dataset`` / ``estimate``
commands. The tracked body is the *object* (the paper's word) in every Python name; the files,
keys and options keep their ``target`` names. A *robot id* is the dataset's id, a *robot index*
its 0-based position in ``meta.robots``.

Modules (one job each):

- :mod:`occtrack.pfuclt.choices`: the typed choices (StrEnums) of every fixed-string option.
- :mod:`occtrack.pfuclt.dataset`: the dataset folder format (reader, writer, validation).
- :mod:`occtrack.pfuclt.generator`: simulated team datasets (paper Section V).
- :mod:`occtrack.pfuclt.estimator`: the online estimator contract, ``step(StepInput) -> StepResult``.
- :mod:`occtrack.pfuclt.motion`: odometry and object motion models (Algorithm 1 lines 5-10, Eq. 9).
- :mod:`occtrack.pfuclt.likelihood`: landmark and object observation likelihoods (Eq. 10, 13, 14).
- :mod:`occtrack.pfuclt.rearrange`: sorting and greedy swapping of sub-particles (lines 16-24).
- :mod:`occtrack.pfuclt.resample`: low-variance and multinomial resampling (line 26).
- :mod:`occtrack.pfuclt.relocalise`: re-localising a lost robot from its landmarks (our choice, VI-B).
- :mod:`occtrack.pfuclt.filter`: the estimator itself, one instance per robot.
- :mod:`occtrack.pfuclt.stepping`: feeding a dataset to an estimator step by step; ``RunResult``.
- :mod:`occtrack.pfuclt.drops`: communication and vision failures (``--drop-*``, Section VI-B).
- :mod:`occtrack.pfuclt.methods`: the estimator registry (``estimate --method`` name -> factory).
- :mod:`occtrack.pfuclt.runner`: running a named method over a dataset and writing its estimates.
- :mod:`occtrack.pfuclt.metrics`: the paper's error metrics (Section IV-C) and ``summary.json``.
- :mod:`occtrack.pfuclt.baselines`: the ``independent``, ``ekf`` and ``mmgo`` baselines.
- :mod:`occtrack.pfuclt.bench`: ``bench pfuclt``, time and memory against N.
- :mod:`occtrack.pfuclt.experiment_runs` / :mod:`occtrack.pfuclt.experiment_plots`: the paper's
  experiments (Figs. 2-4, 6-9 in simulation) and their box plots.
- :mod:`occtrack.pfuclt.commands`: the command-line sub-commands; :mod:`occtrack.pfuclt.experiments`
  the ``experiment pfuclt-*`` commands.

Importing this package imports nothing heavy; import the sub-modules you need.
"""
