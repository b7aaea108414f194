"""The estimator registry: every ``estimate --method`` name and the factory that builds it.

As the planners' registry ``PLANNERS`` does for the planners, :data:`ESTIMATORS` maps a method name to
one small factory, added with the :func:`register_estimator` decorator. Every factory takes
``(ds, seed, options)``: the dataset as received (after ``--drop-*``), the seed of the numpy
Generator, and the :class:`MethodOptions` of the command line. There are two kinds:

- **online** (``@register_estimator("ekf")``): the factory returns an
  :class:`~occtrack.pfuclt.estimator.Estimator`; :func:`occtrack.pfuclt.runner.run_method`
  steps it over every time stamp with :func:`~occtrack.pfuclt.stepping.run_stepper`;
- **batch** (``@register_estimator("mmgo", batch=True)``): the factory returns a runner
  ``run(progress: bool) -> RunResult``, for methods that are not one ``step`` per time stamp:
  MMG-O solves the whole trajectory at once, and ``independent`` steps N filters and adds
  their per-robot estimates to ``RunResult.info``.

A new method is one more decorated factory here; :data:`METHODS`, ``estimate --method`` and
the unknown-method error follow. Only the standard library is imported at module level (each
factory imports its estimator when called): :mod:`occtrack.pfuclt.commands` reads
:data:`METHODS` and must stay import-light.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from occtrack.errors import InputError
from occtrack.pfuclt.choices import Fusion


@dataclass(frozen=True)
class MethodOptions:
    """What the command line gives every factory; each takes the part it needs."""

    particles: int = 250
    """M, particles of each particle filter (``pfuclt``, ``naive``, ``independent``)."""
    filter_options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments of :class:`~occtrack.pfuclt.filter.FilterSettings` (particle filters)."""
    fusion: Fusion | str = Fusion.AVERAGE
    """``independent``: how the robots' object estimates are fused (paper Section V-A)."""
    ekf_options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments of :class:`~occtrack.pfuclt.baselines.ekf.EKFSettings`."""
    mmgo_options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments of :class:`~occtrack.pfuclt.baselines.mmgo.MMGOSettings`."""


@dataclass(frozen=True)
class RegisteredEstimator:
    """One entry of :data:`ESTIMATORS`."""

    name: str
    factory: Callable[..., Any]
    """``(ds, seed, options) -> Estimator`` (online) or ``-> run(progress) -> RunResult`` (batch)."""
    batch: bool
    progress_label: str = "estimate"
    """Label of an online method's progress bar (a batch method's runner draws its own)."""


#: Method name -> its factory, in registration order (the order of ``--method`` and of errors).
ESTIMATORS: dict[str, RegisteredEstimator] = {}


def register_estimator(name: str, *, batch: bool = False, progress_label: str = "estimate"):
    """Decorator: register the factory it decorates as method ``name`` (see the module docstring)."""

    def add(factory):
        if name in ESTIMATORS:
            raise ValueError(f"estimator {name!r} is registered twice")
        ESTIMATORS[name] = RegisteredEstimator(name, factory, batch, progress_label)
        return factory

    return add


def registered(name: str) -> RegisteredEstimator:
    """The entry of method ``name``; an unknown name raises a one-line :class:`InputError`."""
    try:
        return ESTIMATORS[name]
    except KeyError:
        raise InputError(f"unknown method {name!r}; choose one of {', '.join(ESTIMATORS)}") from None


def make_settings(method: str, particles: int, **options):
    """:class:`~occtrack.pfuclt.filter.FilterSettings` of a particle filter for ``method``.

    ``pfuclt`` rearranges sub-particles (Algorithm 1 lines 16-24); every other method gets the
    plain joint PF (``naive``; ``independent`` runs one per robot). ``options`` are further
    FilterSettings fields.
    """
    registered(method)
    from occtrack.pfuclt.filter import FilterSettings

    return FilterSettings(particles=particles, rearrange=(method == "pfuclt"), **options)


def particle_filter(ds, settings, seed: int):
    """A :class:`~occtrack.pfuclt.filter.PFUCLT` over dataset ``ds`` with its own seeded Generator."""
    import numpy as np

    from occtrack.pfuclt.filter import PFUCLT
    from occtrack.pfuclt.stepping import start_time

    rng = np.random.default_rng(seed)
    return PFUCLT(ds.meta, ds.landmark_xy(), settings, rng, t0=start_time(ds))


@register_estimator("pfuclt")
def _pfuclt(ds, seed: int, options: MethodOptions):
    """Algorithm 1: the joint particle filter with sub-particle rearrangement."""
    return particle_filter(ds, make_settings("pfuclt", options.particles, **options.filter_options), seed)


@register_estimator("naive")
def _naive(ds, seed: int, options: MethodOptions):
    """The standard joint particle filter of Section III-B (Algorithm 1 without lines 16-24)."""
    return particle_filter(ds, make_settings("naive", options.particles, **options.filter_options), seed)


@register_estimator("independent", batch=True)
def _independent(ds, seed: int, options: MethodOptions):
    """One naive PF per robot, object estimates fused (Section V-A)."""
    from occtrack.pfuclt.baselines.independent import run_independent

    settings = make_settings("naive", options.particles, **options.filter_options)
    return lambda progress: run_independent(ds, settings, seed, options.fusion, progress=progress)


@register_estimator("ekf", progress_label="ekf")
def _ekf(ds, seed: int, options: MethodOptions):
    """The joint EKF over all robot poses and the object (deterministic: ``seed`` is unused)."""
    from occtrack.pfuclt.baselines.ekf import EKFSettings, JointEKF
    from occtrack.pfuclt.stepping import start_time

    return JointEKF(ds.meta, ds.landmark_xy(), EKFSettings(**options.ekf_options), t0=start_time(ds))


@register_estimator("mmgo", batch=True)
def _mmgo(ds, seed: int, options: MethodOptions):
    """MMG-O, least squares over the whole trajectory (deterministic: ``seed`` is unused)."""
    from occtrack.pfuclt.baselines.mmgo import MMGOSettings, run_mmgo

    settings = MMGOSettings(**options.mmgo_options)
    return lambda progress: run_mmgo(ds, settings, progress=progress)


#: Every method of ``estimate --method``.
METHODS: tuple[str, ...] = tuple(ESTIMATORS)
#: The methods that are one joint particle filter (:func:`particle_filter`).
PF_METHODS = ("pfuclt", "naive")
