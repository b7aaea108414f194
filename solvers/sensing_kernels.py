"""The information weight of one measurement as a small CasADi kernel, mapped over the active ones.

``weight = delta^2 / r`` (Eqs. 5c, 7) of a camera-body pair depends only on the camera's and
the body's positions and on the positions of the quadrotors that may occlude it; one SX
kernel per number of occluder slots ``K`` computes it with the same code as the full problem
(:func:`occtrack.geometry.view.signed_distance_to_view`, :func:`occtrack.geometry.view.availability`,
:meth:`occtrack.models.TeamModel.noise_variance`). A pruned problem maps the kernels over the
measurements kept by :mod:`solvers.pruning`, so measurements and occluders left out cost
nothing and no function is rebuilt when the active set changes: kernels are built once per
``K`` (milliseconds), maps once per bucketed count (microseconds).

Calls go through CasADi's ``Function.buffer`` on persistent numpy arrays: converting numpy
arrays to CasADi matrices costs more than the kernels themselves for a few hundred
measurements. By default the kernels run compiled to C (:mod:`solvers.kernel_cache`, 6-8x
faster than CasADi's interpreter), for the occluder counts of :data:`KERNEL_SLOTS` only, so
that a cold cache compiles at most 20 small files.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from occtrack.geometry.prisms import Prism
from occtrack.geometry.view import availability, signed_distance_to_view
from occtrack.models import CameraModel, TeamModel
from solvers import kernel_cache

#: Height of the padding occluder (m): a measurement grouped with others that have more
#: occluders fills its spare slots with it. It lies above every camera, so its shadow term is
#: ``INACTIVE`` (view.py): the signed distance is unchanged and its derivatives are zero.
PAD_HEIGHT = 1.0e3
#: Cost model of one kernel call, in microseconds, measured on the 2-core machine: a fixed
#: overhead per call (gathers, the call, copies), per instance, and per occluder slot of an
#: instance. Interpreted, the SX kernel runs about 224 + 135 K instructions at about 3.5 ns
#: each; compiled, an instance costs 0.3 us plus 0.03 us per slot.
CALL_US = 30.0
INSTANCE_US = {False: 0.8, True: 0.3}
SLOT_US = {False: 0.47, True: 0.03}
#: Occluder counts that have a kernel; a group pads its members to the smallest one that holds
#: them all (at most a quarter more slots above 8).
KERNEL_SLOTS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16, 20, 24, 28, 32, 40, 48, 56, 64)


def kernel_slots(count: int) -> int:
    """The smallest entry of :data:`KERNEL_SLOTS` that holds ``count`` occluders."""
    for slots in KERNEL_SLOTS:
        if slots >= count:
            return slots
    raise ValueError(f"count: at most {KERNEL_SLOTS[-1]} occluders per measurement, got {count}")


def group_by_slots(counts: np.ndarray, steps: int, compiled: bool = True) -> list[tuple[int, np.ndarray]]:
    """Split measurements with ``counts[m]`` occluders into groups ``(slots, members)`` that
    minimise the modelled time of one evaluation over ``steps`` steps (:data:`CALL_US` ...):
    a group pads every member to its largest count, each group is one call. Dynamic
    programming over the sorted distinct counts (there are at most ``n + 1``)."""
    counts = np.asarray(counts, dtype=int)
    if len(counts) == 0:
        return []
    values, inverse, multiplicity = np.unique(counts, return_inverse=True, return_counts=True)
    totals = np.concatenate([[0], np.cumsum(multiplicity)])
    best, cut = [0.0] + [math.inf] * len(values), [0] * (len(values) + 1)
    for j in range(1, len(values) + 1):
        for i in range(1, j + 1):
            members = steps * (totals[j] - totals[i - 1])
            slots = kernel_slots(values[j - 1])
            time = best[i - 1] + CALL_US + members * (INSTANCE_US[compiled] + SLOT_US[compiled] * slots)
            if time < best[j]:
                best[j], cut[j] = time, i
    groups, j = [], len(values)
    while j > 0:
        i = cut[j]
        groups.append((kernel_slots(values[j - 1]), np.flatnonzero((inverse >= i - 1) & (inverse <= j - 1))))
        j = i - 1
    return groups[::-1]


def capacity(count: int) -> int:
    """Instances of the map that holds ``count`` measurements: ``count`` rounded up to a
    multiple of a quarter of its leading power of two (at most 25 % padding, few maps)."""
    if count <= 8:
        return max(count, 1)
    step = 2 ** (int(math.log2(count)) - 2)
    return -(-count // step) * step


@dataclass(frozen=True)
class KernelSpec:
    """The constants of a weight kernel: the observing camera (view, noise) and the quadrotors'
    body radius. Measurements by cameras with equal settings share kernels."""

    camera: CameraModel
    body_radius: float
    #: The static occluders (constants of the kernel).
    prisms: tuple[Prism, ...] = ()

    @classmethod
    def of(cls, source: KernelSpec | TeamModel) -> KernelSpec:
        """``source`` itself, or a team's default camera (a team whose cameras are all alike)."""
        if isinstance(source, KernelSpec):
            return source
        return cls(source.default_camera, source.body_radius, source.prisms)


@functools.lru_cache(maxsize=16)
def measurement_specs(model: TeamModel, occlusions: bool = True) -> tuple[tuple[KernelSpec, ...], np.ndarray]:
    """The distinct :class:`KernelSpec` of a team's measurements, in order of first use, and the
    index of each measurement's (``occlusions=False``: without the static occluders)."""
    prisms = model.prisms if occlusions else ()
    specs = [KernelSpec(model.camera_model(m.camera), model.body_radius, prisms) for m in model.measurements]
    distinct = tuple(dict.fromkeys(specs))
    return distinct, np.array([distinct.index(s) for s in specs], dtype=int)


@functools.lru_cache(maxsize=256)
def weight_kernel(source: KernelSpec | TeamModel, slots: int, availability_only: bool = False) -> ca.Function:
    """SX ``(camera[3], body[3], occluders[3 x slots], slope, margin) -> (w, dw/dcamera,
    dw/dbody, dw/doccluders)`` with ``w = delta^2 / r`` (``availability_only``: ``w = delta``,
    for the guard term of :func:`occtrack.objective.guard_miss`).

    ``margin`` is added to the signed distance (the target margin for target measurements,
    0 for the others, as in :func:`occtrack.visibility.availabilities`). The gradient comes out
    of the same call (one reverse sweep sharing the forward one), so the cost's adjoint needs
    no second call: it is a product with the weights' adjoints in numpy."""
    spec = KernelSpec.of(source)
    camera, body = ca.SX.sym("camera", 3), ca.SX.sym("body", 3)
    occluders = ca.SX.sym("occluders", 3, slots)
    slope, margin = ca.SX.sym("slope"), ca.SX.sym("margin")
    c = [camera[i] for i in range(3)]
    b = [body[i] for i in range(3)]
    o = [[occluders[i, k] for i in range(3)] for k in range(slots)]
    sd = signed_distance_to_view(c, b, o, spec.camera.view, spec.body_radius, spec.prisms)
    delta = availability(sd + margin, slope)
    distance_sq = sum((bi - ci) * (bi - ci) for bi, ci in zip(b, c, strict=True))
    weight = delta if availability_only else delta * delta / spec.camera.noise_variance(distance_sq)
    grads = (
        [ca.densify(ca.gradient(weight, v)) for v in (camera, body, occluders)]
        if slots
        else [ca.densify(ca.gradient(weight, v)) for v in (camera, body)] + [ca.SX(3, 0)]
    )
    return ca.Function(
        f"availability{slots}" if availability_only else f"weight{slots}",
        [camera, body, occluders, slope, margin],
        [weight, *grads],
        ["camera", "body", "occluders", "slope", "margin"],
        ["weight", "d_camera", "d_body", "d_occluders"],
    )


class MappedKernel:
    """:func:`weight_kernel` mapped over ``size`` instances, on persistent buffers."""

    def __init__(
        self, source: KernelSpec | TeamModel, slots: int, size: int, compiled: bool = True, availability_only=False
    ) -> None:
        self.slots, self.size = slots, size
        spec = KernelSpec.of(source)
        if compiled:
            kernel = compiled_kernel(spec, slots, availability_only)
        else:
            kernel = weight_kernel(spec, slots, availability_only)
        mapped = kernel.map("weights", "serial", size, [3], [])
        self.camera, self.body = np.zeros(3 * size), np.zeros(3 * size)
        self.occluders, self.slope, self.margin = np.zeros(3 * slots * size), np.zeros(1), np.zeros(size)
        self.weights = np.zeros(size)
        self.d_camera, self.d_body, self.d_occluders = (
            np.zeros(3 * size),
            np.zeros(3 * size),
            np.zeros(3 * slots * size),
        )
        inputs = (self.camera, self.body, self.occluders, self.slope, self.margin)
        outputs = (self.weights, self.d_camera, self.d_body, self.d_occluders)
        self._buffer, self._evaluate = mapped.buffer()
        for index, array in enumerate(inputs):
            self._buffer.set_arg(index, memoryview(array))
        for index, array in enumerate(outputs):
            self._buffer.set_res(index, memoryview(array))

    def views(self, count: int):
        """Writable views ``camera``, ``body`` ``(count, 3)``, ``occluders`` ``(count, slots, 3)``
        and ``margin`` ``(count,)`` of the inputs; instances past ``count`` keep whatever they
        held (finite: zeros or an earlier load) and their outputs are not read."""
        return (
            self.camera[: 3 * count].reshape(count, 3),
            self.body[: 3 * count].reshape(count, 3),
            self.occluders[: 3 * self.slots * count].reshape(count, self.slots, 3),
            self.margin[:count],
        )

    def evaluate(self, count: int):
        """Weights ``(count,)`` and their gradients with respect to the camera, the body
        ``(count, 3)`` and the occluders ``(count, slots, 3)``, at the inputs loaded: views of
        the output buffers, valid until this kernel is evaluated again."""
        self._evaluate()
        return (
            self.weights[:count],
            self.d_camera[: 3 * count].reshape(count, 3),
            self.d_body[: 3 * count].reshape(count, 3),
            self.d_occluders[: 3 * self.slots * count].reshape(count, self.slots, 3),
        )


@functools.lru_cache(maxsize=256)
def compiled_kernel(source: KernelSpec | TeamModel, slots: int, availability_only: bool = False) -> ca.Function:
    """:func:`weight_kernel` compiled to C (:mod:`solvers.kernel_cache`)."""
    return kernel_cache.compiled(weight_kernel(KernelSpec.of(source), slots, availability_only))


def prebuild_kernels(model: TeamModel, compiled: bool = True, occlusions: bool = True, guard: bool = False) -> None:
    """Build the kernels of every occluder count a team can have (up to ``n``), so that no plan
    pays for a build: interpreted, about 25 ms each; compiled, about a second each the first
    time on a machine and milliseconds from the disk cache afterwards. ``guard``: the
    availability kernels of the guard term too."""
    for spec in measurement_specs(model, occlusions)[0]:
        for slots in KERNEL_SLOTS:
            if slots <= kernel_slots(model.layout.n_quads):
                for availability_only in (False, True) if guard else (False,):
                    if compiled:
                        compiled_kernel(spec, slots, availability_only)
                    else:
                        weight_kernel(spec, slots, availability_only)


@functools.lru_cache(maxsize=256)
def mapped_kernel(
    spec: KernelSpec, slots: int, size: int, compiled: bool = True, availability_only: bool = False
) -> MappedKernel:
    return MappedKernel(spec, slots, size, compiled, availability_only)
