"""One deviation evaluation per step, shared by the QP pieces (docs/conventions.md, sections 1 and 4).

The region rows (:class:`~bfr_qp.qp.region_limit.RegionLimit`) and the tracked rows
(:class:`~bfr_qp.qp.tracking_task.TrackingTask`) both need ``delta``, ``J_delta`` and
``d_t(delta)`` at the same ``(q, t)``. A :class:`DeviationCache` computes them once with
:func:`bfr_qp.deviation.compute_deviation` (the library's single implementation) and
hands the same :class:`~bfr_qp.deviation.Deviation` to every piece that asks for the
same configuration state and time.
"""

from __future__ import annotations

import mink
import numpy as np

from ..deviation import Deviation, Frame, compute_deviation
from ..exceptions import InvalidParameterError
from ..feedforward import step_linearisation
from ..paths import NominalPath, NominalPose
from ..swing_twist import TwistMemory


class DeviationCache:
    """Memo of the deviation of one frame from one nominal path.

    The key is the configuration object, a copy of its ``qpos`` and the time ``t``:
    any change of ``q`` or ``t`` recomputes, asking twice for the same state does not.
    Like every mink task, it assumes ``configuration.update()`` has run for the current
    ``qpos`` (it does not run forward kinematics itself).

    Args:
        frame: Controlled frame.
        path: Nominal path ``x_d(t)`` (eq. 3).

    Attributes:
        evaluations: Number of times :func:`compute_deviation` actually ran (for tests
            and profiling).

    Raises:
        InvalidParameterError: ``frame`` or ``path`` of the wrong type.

    """

    def __init__(self, frame: Frame, path: NominalPath):
        if not isinstance(frame, Frame):
            raise InvalidParameterError(f"frame must be a bfr_qp Frame, got {type(frame)}")
        if not isinstance(path, NominalPath):
            raise InvalidParameterError(f"path must be a NominalPath, got {type(path)}")
        self.frame = frame
        self.path = path
        self.evaluations = 0
        self._configuration: mink.Configuration | None = None
        self._qpos = np.zeros(0)  # the stored configuration's qpos (a view)
        self._q: bytes | None = None
        self._t: float | None = None
        self._nominal: NominalPose | None = None
        self._deviation: Deviation | None = None
        self._step: tuple[Deviation, float, float, str, tuple[np.ndarray, Deviation]] | None = None
        self._twist = TwistMemory()  # swing-twist chart: the twist of the last evaluation

    def store(
        self,
        configuration: mink.Configuration,
        t: float,
        nominal: NominalPose,
        deviation: Deviation,
    ) -> None:
        """Record a deviation already computed for ``(configuration.q, t)``.

        Controllers that evaluate the kinematics themselves (the base class's
        :meth:`~bfr_qp.controller.DeviationController.evaluate`) prime the cache with it.
        """
        if configuration is not self._configuration:
            self._configuration = configuration
            self._qpos = configuration.data.qpos  # a view: read when stored
        self._q = self._qpos.tobytes()
        self._t = float(t)
        self._nominal = nominal
        self._deviation = deviation

    def get(
        self, configuration: mink.Configuration, t: float, chart: str = "rotation_vector"
    ) -> tuple[NominalPose, Deviation]:
        """Nominal pose and deviation at ``(configuration.q, t)``, computed at most once.

        Args:
            configuration: mink configuration, forward kinematics up to date.
            t: Time on the path, s.
            chart: Chart of the rotational deviation (the region's ``rotation``); a
                swing-twist twist is unwrapped against the one this cache computed last
                (:class:`~bfr_qp.swing_twist.TwistMemory`).

        Returns:
            ``(nominal, deviation)``.

        """
        if (
            configuration is self._configuration
            and t == self._t
            and self._deviation is not None
            and self._deviation.chart == chart
            and configuration.data.qpos.tobytes() == self._q
        ):
            assert self._nominal is not None
            return self._nominal, self._deviation
        nominal = self.path.sample(t)
        reference = self._twist.reference(t) if chart == "swing_twist" else None
        deviation = compute_deviation(self.frame, configuration.data, nominal, chart, reference)
        if chart == "swing_twist":
            deviation.delta[3:] = self._twist.update(t, deviation.delta[3:])
        self.evaluations += 1
        self.store(configuration, t, nominal, deviation)
        return nominal, deviation

    def feedforward(
        self,
        configuration: mink.Configuration,
        t: float,
        dt: float,
        form: str,
        chart: str = "rotation_vector",
    ) -> np.ndarray:
        """The discrete feedforward (:func:`bfr_qp.feedforward.step_feedforward`) at ``(q, t)``.

        Computed at most once per deviation, step length and form, like the deviation;
        ``chart`` as in :meth:`get`.
        """
        _, deviation = self.get(configuration, t, chart)
        return self.feedforward_of(deviation, t, dt, form)

    def feedforward_of(self, deviation: Deviation, t: float, dt: float, form: str) -> np.ndarray:
        """:meth:`feedforward` of a deviation at time ``t`` (the one stored for ``t``).

        For a caller that holds the deviation it stored (:meth:`store`): the same memo,
        without comparing the configuration again.
        """
        return self._step_of(deviation, t, dt, form)[0]

    def step_deviation(
        self,
        configuration: mink.Configuration,
        t: float,
        dt: float,
        form: str,
        chart: str = "rotation_vector",
    ) -> Deviation:
        """The deviation at ``(q, t)`` with the Jacobian of its step's prediction.

        :meth:`get`'s deviation with ``J_delta(q, t + dt)``
        (:func:`bfr_qp.feedforward.step_linearisation`): what the rows of a step of
        length ``dt`` take. Computed with the feedforward, at most once per deviation,
        step length and form.
        """
        _, deviation = self.get(configuration, t, chart)
        return self._step_of(deviation, t, dt, form)[1]

    def _step_of(
        self, deviation: Deviation, t: float, dt: float, form: str
    ) -> tuple[np.ndarray, Deviation]:
        """``(feedforward, step deviation)`` of the stored ``deviation``, memoised."""
        memo = self._step
        if memo is not None and memo[0] is deviation and memo[1:4] == (t, dt, form):
            return memo[4]
        assert self._configuration is not None  # set with the deviation (get or store)
        data = self._configuration.data
        rate, J = step_linearisation(deviation, self.path, t, dt, form, self.frame, data)
        step = deviation if J is deviation.jacobian else deviation._replace(jacobian=J)
        self._step = (deviation, t, dt, form, (rate, step))
        return rate, step

    @property
    def last_deviation(self) -> Deviation | None:
        """The deviation computed or stored last (``None`` after :meth:`clear`)."""
        return self._deviation

    def clear(self) -> None:
        """Forget the stored deviation."""
        self._configuration = None
        self._q = None
        self._t = None
        self._nominal = None
        self._deviation = None
        self._step = None


def resolve_cache(cache: DeviationCache | None, frame: Frame, path: NominalPath) -> DeviationCache:
    """Return ``cache`` after checking it serves ``frame`` and ``path``, or a new one.

    Raises:
        InvalidParameterError: ``cache`` is not a :class:`DeviationCache` or belongs to
            another frame or path.

    """
    if cache is None:
        return DeviationCache(frame, path)
    if not isinstance(cache, DeviationCache):
        raise InvalidParameterError(f"cache must be a DeviationCache, got {type(cache)}")
    if cache.frame is not frame or cache.path is not path:
        raise InvalidParameterError(
            "cache must be built for the same frame and path objects as this task or limit"
        )
    return cache
