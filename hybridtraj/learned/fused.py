"""The shipped forecaster in one compiled pass: front end, network, constant-velocity fallback and blend.

:class:`FusedForecaster` computes exactly what the modular path computes,
``BlendedForecaster(LearnedForecaster(model, frontend), KinematicForecaster("cv", frontend))`` with one
shared front-end pass, in the frame of each history's last sample (where
:class:`~hybridtraj.predictor.Predictor` always calls its forecaster), but as one call into compiled code
per batch instead of some two thousand NumPy calls per forecast. Per history (steps 1-3 in
:func:`~hybridtraj.learned._fused_front._front`, the rest of 4 and 5 in
:func:`~hybridtraj.learned._fused_kernels._back`; a batch runs the GRU of step 4 for blocks of
:data:`~hybridtraj.learned.numpy_rnn.TILE` histories at once, as
:class:`~hybridtraj.learned.numpy_rnn.NumpyGRUNet` does):

1. noise level (:func:`~hybridtraj.estimators._start_kernels.noise_level`), robust start
   (:func:`~hybridtraj.estimators._start_kernels.robust_start`), the bank of five filters over process
   densities a decade apart and the parabola through the best three log-likelihoods
   (:meth:`~hybridtraj.estimators.KalmanFrontEnd.select_density`);
2. one filter over the samples merged with the 21 points of the network's grid (a grid point at a
   sample's time shares the sample's row), the RTS smoother, the grid states (propagated back by the
   motion model before the first sample) and the filtered state at the last sample
   (:meth:`~hybridtraj.estimators.KalmanFrontEnd.smooth_at`);
3. the features and their normalisation;
4. the GRU (:mod:`~hybridtraj.learned.numpy_rnn`), the residual on constant velocity, the trapezoidal rule
   and the variance head, interpolated to the forecast times
   (:class:`~hybridtraj.learned.forecaster.LearnedForecaster`);
5. the constant-velocity forecast from the filtered last state with its four variance parts
   (:class:`~hybridtraj.baselines.KinematicForecaster`), and the uncertainty-weighted blend
   (:class:`~hybridtraj.blend.BlendedForecaster`).

The tests hold it to the modular path to the float32 rounding of the network (1e-7 relative: ~2e-5 m at a
few seconds ahead). Only what the kernel implements is fused: a unidirectional GRU with a variance head,
absolute or residual on cv, any feature kind, behind a constant-acceleration front end that estimates
noise and density itself; :func:`fusable` says whether a model and front end qualify (``Predictor.load``
falls back on the modular path otherwise). The front end's constants (the bank, the start, the priors)
are frozen into the compiled code; :mod:`hybridtraj._jit` keys its cache on the whole package's source,
so an edit anywhere recompiles it.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import forecast_ok
from .._jit import kernel_array, run_rows
from .._validation import FloatArray, check_future_times, check_histories, check_name, describe
from ..baselines.kinematic import DEFAULT_WEIGHTS, KinematicForecaster
from ..estimators import KalmanFrontEnd
from ..exceptions import ValidationError
from ..guard import ACCELERATION_ENVELOPE, SPEED_ENVELOPE, check_envelope
from ..types import Forecast
from ._fused_kernels import _batch
from .features import FEATURE_KINDS, STEP
from .forecaster import LearnedForecaster
from .model import LearnedModel
from .numpy_rnn import CHUNK

__all__ = ["FusedForecaster", "fusable"]

#: Batches from this size are split over the cores (:func:`~hybridtraj._jit.run_rows`).
PARALLEL_MIN_BATCH = 64


def fusable(model: LearnedModel, frontend: KalmanFrontEnd) -> bool:
    """Whether :class:`FusedForecaster` computes this model behind this front end."""
    c = model.config
    return (
        c.cell == "gru"
        and not c.bidirectional
        and c.uncertainty
        and (not c.residual or c.baseline == "cv")
        and c.features in FEATURE_KINDS[:4]  # "bank" and "raw" run modular (BlendedForecaster)
        and not c.offset
        and c.step == STEP
        and frontend.model == "ca"
        and frontend.process_density == "auto"
        and frontend.noise_std is None
    )


# ---------------------------------------------------------------------------------------------- class
class FusedForecaster:
    """The blend of a learned model with its constant-velocity fallback, in one compiled pass.

    Parameters
    ----------
    model : LearnedModel
        A model :func:`fusable` accepts.
    frontend : KalmanFrontEnd or None
        The front end both forecasts run behind (its noise floor, gate, never-rejected innovation, gap and
        responsiveness are honoured); by default ``KalmanFrontEnd()``.
    cv_weights : tuple of 4 floats or None
        The constant-velocity forecast's variance weights; None takes the ``KinematicForecaster`` default.
        The same cv forecasts the histories too short since a restart for the network
        (:data:`~hybridtraj.learned.forecaster.MIN_SPAN`): the modular equivalent of custom weights is
        ``LearnedForecaster(model, frontend, restart_fallback=KinematicForecaster("cv", frontend,
        weights=cv_weights))`` blended with that cv.
    name : str
        Method name in tables.
    mirror : bool
        Average each forecast with the forecast of the history mirrored in the plane y = 0, mirrored back:
        what ``MirrorAveragedForecaster(FusedForecaster(model, frontend), ("y",))`` returns (to float32
        rounding), at less cost: the mirror image's front end is the history's mirrored (the front end is
        odd in y), and the two run through the network as two rows of one call.
    anchor : bool
        Keep the network's mean and report the blend's mixture as its second moment about it
        (``BlendedForecaster(..., anchor=True)``).
    guard : bool
        Lean on the coordinated turn where a history's sustained acceleration or speed passes the training
        envelope, after the mirror's average: what ``EnvelopeGuard(..., frontend)`` does around the forecaster
        (:mod:`hybridtraj.guard`), in the same pass.
    acceleration, speed : (float, float)
        The guard's bounds (:class:`~hybridtraj.guard.EnvelopeGuard`; ``Predictor.load`` takes the checkpoint's
        own where it records them, :func:`~hybridtraj.guard.envelope_bounds`, else the package's).

    ``predict`` returns what ``BlendedForecaster(LearnedForecaster(model, frontend),
    KinematicForecaster("cv", frontend), anchor=anchor)`` returns (with ``guard``, wrapped in
    ``EnvelopeGuard(..., frontend)``) for histories in their last sample's frame (see the module docstring); the
    modular forecasters are kept as ``primary`` and ``fallback`` for inspection.
    The front end's settings are read at every forecast, as the modular forecasters read them (the kernel
    takes them as numbers, refreshed when one changed): a new ``max_gap``, gate or ``min_outlier`` takes
    effect; a change the fused pass cannot run (a ``noise_std`` given, another motion model or a fixed
    density) is refused with a ValidationError.
    """

    def __init__(
        self,
        model: LearnedModel,
        frontend: KalmanFrontEnd | None = None,
        cv_weights: tuple[float, float, float, float] | None = None,
        name: str = "default",
        mirror: bool = False,
        anchor: bool = False,
        guard: bool = False,
        acceleration: tuple[float, float] = ACCELERATION_ENVELOPE,
        speed: tuple[float, float] = SPEED_ENVELOPE,
    ) -> None:
        fe = frontend if frontend is not None else KalmanFrontEnd()
        if not isinstance(model, LearnedModel):
            raise TypeError(f"model must be a LearnedModel; got {type(model).__name__}")
        if not isinstance(fe, KalmanFrontEnd):
            raise TypeError(f"frontend must be a KalmanFrontEnd or None; got {describe(frontend)}")
        check_name(name)  # it becomes every forecast's method
        for arg, value in (("mirror", mirror), ("anchor", anchor), ("guard", guard)):
            if not isinstance(value, bool):  # a truthy "no" or 0.0 must not switch a mode on or off
                raise ValidationError(f"{arg} must be True or False; got {describe(value)}")
        if not fusable(model, fe):
            raise ValueError(
                "FusedForecaster computes a unidirectional GRU with a variance head (absolute or residual on cv) "
                "behind a constant-acceleration front end that estimates noise and density; got "
                f"{model!r} behind {fe!r} (use BlendedForecaster)"
            )
        self.model = model
        self.frontend = fe
        self.acceleration = check_envelope("acceleration", acceleration)
        self.speed = check_envelope("speed", speed)
        self.name = name
        self.fallback = KinematicForecaster("cv", fe, weights=cv_weights)
        self.primary = LearnedForecaster(model, fe, name=f"{name}-net", engine="numpy", restart_fallback=self.fallback)
        c = model.config
        net = self.primary._numpy
        assert net is not None  # engine="numpy" on a unidirectional GRU
        norm = model.normalizer
        self._seen: tuple[object, ...] = ()
        self._fe = np.empty(7)
        self._sync()
        self._args = (  # kernel inputs, one compilation whatever the model (_jit.kernel_array)
            self._fe,  # _sync writes to it in place
            FEATURE_KINDS.index(c.features),
            net._packed,
            int(c.horizon),
            kernel_array(norm.mean, np.float32),
            kernel_array(np.asarray(norm.matrix, dtype=np.float32).T),
            np.float32(norm.scale),
            norm.mode != "max",  # as LearnedForecaster: white unless max
            float(model.output_scale),
            float(model.variance_scale),
            kernel_array(
                np.concatenate([self.fallback.weights, DEFAULT_WEIGHTS["ct"], self.acceleration, self.speed]),
                np.float64,
            ),
            (bool(c.residual), c.frame == "heading", bool(mirror), bool(anchor), bool(guard)),
        )
        self.mirror = bool(mirror)
        self.anchor = bool(anchor)
        self.guard = bool(guard)

    def _sync(self) -> None:
        """The kernel's front-end settings (``self._fe``, in place) from the front end, where one changed."""
        fe = self.frontend
        seen = (
            fe.noise_floor, fe.gate_probability, fe.min_outlier, fe.max_gap, fe.responsiveness, fe.model,
            fe.process_density, fe.noise_std,
        )  # fmt: skip
        if seen == self._seen:
            return
        if not fusable(self.model, fe):
            raise ValidationError(
                f"the front end of {self.name!r} was changed to one the fused pass does not run ({fe!r}: it needs "
                "model='ca', process_density='auto' and noise_std=None); build a BlendedForecaster for it"
            )
        gate = fe.gate
        self._fe[:] = [
            fe.noise_floor,
            math.inf if gate is None else gate,
            0.0 if gate is None else 1.0,
            float(fe.min_outlier) ** 2,
            fe.max_gap,
            fe.responsiveness,
            self.primary.noise_limit,
        ]
        self._seen = seen

    @property
    def min_samples(self) -> int:
        """The 5 samples the noise estimate needs."""
        return max(self.primary.min_samples, self.fallback.min_samples)

    @property
    def min_history(self) -> float:
        """Seconds of history a network forecast needs (:data:`~hybridtraj.learned.forecaster.MIN_SPAN`)."""
        return self.primary.min_history

    def __repr__(self) -> str:
        mirror = ", mirror=True" if self.mirror else ""
        anchor = ", anchor=True" if self.anchor else ""
        guard = f", guard=True, acceleration={self.acceleration!r}, speed={self.speed!r}" if self.guard else ""
        return f"FusedForecaster(primary={self.primary!r}, fallback={self.fallback!r}{mirror}{anchor}{guard})"

    def predict(self, times: FloatArray, positions: FloatArray, future_times: FloatArray) -> Forecast:
        """Forecast B histories (see :class:`~hybridtraj.forecaster.Forecaster`)."""
        out = self._predict_arrays(times, positions, future_times)
        if out is not None:
            return Forecast._derived(future_times, *out, self.name)  # the constructor's checks, compiled
        pos, vel, cov = self._run(times, positions, future_times)
        # a problem: the inputs' checks name a bad input (a NaN sample, unsorted forecast times), which the
        # kernel ran through; otherwise the constructor names what is wrong with the forecast
        t, _ = check_histories(times, positions)
        check_future_times(t[:, -1], future_times)
        return Forecast(future_times, pos, vel, cov, self.name)

    def _predict_arrays(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """Positions, velocities and covariances of :meth:`predict`, as fresh arrays that pass every check
        of the Forecast constructor, or None when they would not (then :meth:`predict` names the problem).
        For :class:`~hybridtraj.predictor.Predictor`, which offsets them and builds one Forecast."""
        fut = kernel_array(future_times, np.float64)
        pos, vel, cov = self._run(times, positions, fut)  # fresh arrays: already as the check takes them
        if forecast_ok(fut, pos.reshape(-1, 3), vel.reshape(-1, 3), cov.reshape(-1, 3, 3), True):
            return pos, vel, cov
        return None

    def _run(
        self, times: FloatArray, positions: FloatArray, future_times: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        t = kernel_array(times, np.float64)
        p = kernel_array(positions, np.float64)
        fut = kernel_array(future_times, np.float64)
        # the kernel reads what these shapes promise (compiled code checks no bounds)
        if t.ndim != 2 or p.shape != t.shape + (3,) or fut.ndim != 2 or fut.shape[0] != t.shape[0]:
            raise ValidationError(
                "times (B, N), positions (B, N, 3) and future_times (B, H) must agree; got "
                f"{t.shape}, {p.shape} and {fut.shape}"
            )
        if t.shape[1] < self.min_samples or fut.shape[1] < 1:
            raise ValidationError(
                f"each history needs at least {self.min_samples} samples and one forecast time; got "
                f"N={t.shape[1]} and H={fut.shape[1]}"
            )
        if not (fut[:, 0] > t[:, -1]).all():  # at or before the last sample: read off the grid extrapolated back
            check_future_times(t[:, -1], fut)  # raises, naming the row (a NaN too); one comparison per row here
        self._sync()
        B, H = fut.shape
        pos = np.empty((B, H, 3))
        vel = np.empty((B, H, 3))
        cov = np.empty((B, H, 3, 3))
        args = self._args

        def work(lo: int, hi: int) -> None:
            _batch(t[lo:hi], p[lo:hi], fut[lo:hi], *args, B == 1, pos[lo:hi], vel[lo:hi], cov[lo:hi])

        run_rows(work, B, PARALLEL_MIN_BATCH // 2, chunk=CHUNK)
        return pos, vel, cov
