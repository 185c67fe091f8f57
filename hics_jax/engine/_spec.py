"""What fixes a run before any number: its random road and the static part of its solve."""

from __future__ import annotations

from dataclasses import dataclass, field

from .._errors import InputError
from ..inputs import (
    AMPLITUDES,
    ISO_BAND,
    LapTrace,
    RoadEvent,
    RoadProfile,
    load_profile,
)
from ._solver import SolverConfig


@dataclass(frozen=True)
class RoadSpec:
    """The random road every seed draws from.

    Attributes:
        iso_class: ISO 8608 class ``"A"`` … ``"H"`` (the paper: A).
        level: ``"upper"`` (Eq. 32) or ``"geometric_mean"`` of the class.
        amplitudes: ``"fixed"`` (Eq. 32's amplitudes, random phases) or ``"rayleigh"``
            (circular Gaussian coefficients: the same mean PSD, a realistic spread between
            seeds; docs/inputs.md).
        band: spatial-frequency band, cycles/m.
        dx: road grid step, m.
        track_width: None for independent tracks (the paper), or a width for coherent ones.
        margin: road length beyond the distance driven, m. It must exceed the wheelbase (the
            front wheels run that far ahead); it is a fixed number, not the wheelbase plus a
            margin, so that the road of a seed is the same whether or not the setup is being
            differentiated (a traced wheelbase has no value to size an array with).
        file: a measured profile CSV (columns ``s, left, right``, m) to drive over instead of
            the random road; loaded into ``profile`` on construction (docs/inputs.md).
        detrend: remove the profile's linear trend as well as its mean.
        profile: a :class:`~hics_jax.inputs.RoadProfile` (hashable by content); every seed
            drives the same profile.
        events: discrete :class:`~hics_jax.inputs.RoadEvent` s added to the road. With
            ``iso_class=None`` and no profile they are alone on a flat road.

    Example:
        >>> import hics_jax
        >>> rough = hics_jax.RoadSpec(iso_class="C")
        >>> res = hics_jax.simulate(hics_jax.load_setup("bs19-passive"),
        ...                         hics_jax.ConstantSpeed(duration=1.0), seeds=2, road=rough)
        >>> smooth = hics_jax.simulate(hics_jax.load_setup("bs19-passive"),
        ...                            hics_jax.ConstantSpeed(duration=1.0), seeds=2)
        >>> # class C is 4x the height of class A
        >>> bool((res.metrics["bounce_std"] > 3 * smooth.metrics["bounce_std"]).all())
        True
    """

    iso_class: str | None = "A"
    level: str = "upper"
    amplitudes: str = "fixed"
    band: tuple[float, float] = ISO_BAND
    dx: float = 0.05
    track_width: float | None = None
    margin: float = 10.0
    # The path is not part of the key: the profile's content digest is.
    file: str | None = field(default=None, compare=False)
    detrend: bool = False
    profile: RoadProfile | None = None
    events: tuple[RoadEvent, ...] = ()

    def __post_init__(self):
        # Load outside jit, once: the spec keeps the hashable profile, never raw arrays.
        object.__setattr__(self, "events", tuple(self.events))
        if self.amplitudes not in AMPLITUDES:
            raise InputError(
                f"road amplitudes: expected 'fixed' or 'rayleigh', got {self.amplitudes!r}")
        if self.file is not None and self.profile is None:
            object.__setattr__(self, "profile", load_profile(self.file, detrend=self.detrend))


@dataclass(frozen=True)
class BatchConfig:
    """The static part of a batch solve: everything that fixes the compiled shapes.

    Separate from the dynamic inputs (setup, trace, seeds) so that one compiled function
    serves every setup of the same model and every seed chunk; build it from a concrete trace
    with :meth:`for_trace`.

    Attributes:
        road: the road spec every seed draws from.
        solver: the integration method.
        road_length: length of each seed's road, m (distance driven plus ``road.margin``).
        duration: the run's length, s.
        n_save: number of uniform time samples of the outputs to keep (0: none).

    Example:
        >>> import hics_jax
        >>> from hics_jax.engine import BatchConfig
        >>> cfg = BatchConfig.for_trace(hics_jax.ConstantSpeed(duration=2.0).trace())
        >>> cfg.duration, cfg.road_length  # 50 m driven plus the 10 m margin
        (2.0, 60.0)
    """

    road: RoadSpec
    solver: SolverConfig
    road_length: float
    duration: float
    n_save: int = 0

    @classmethod
    def for_trace(
        cls,
        trace: LapTrace,
        road: RoadSpec | None = None,
        solver: SolverConfig | None = None,
        n_save: int = 0,
    ) -> BatchConfig:
        """The configuration for a run of ``trace`` (its arrays must be concrete)."""
        road = RoadSpec() if road is None else road
        return cls(
            road=road,
            solver=SolverConfig() if solver is None else solver,
            road_length=float(trace.distance) + road.margin,
            duration=float(trace.lap_time),
            n_save=int(n_save),
        )
