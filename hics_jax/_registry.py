"""The suspension parameters by name: one registry that every reader of a name consults.

Each :class:`Parameter` says where its value lives in a :class:`~hics_jax.Setup`, its unit
and physical kind (for configs with units), the range it must lie in, a plausible search
range, and what it means. Two ranges bound a value read from a file or a sweep grid: the
**physical** range, outside which no car part lies and the model's arithmetic stops meaning
anything (refused, naming the key), and the **typical** range of Formula Student cars
(outside it a one-line warning says so); docs/limits.md lists them. The config loader, the
setup writer, the optimiser, sweeps and the command line all read it, so a new parameter is
added here once.

Names are wheel- or unit-level and SI. Two names mean different things in the two models:
``k_r`` and ``c_r`` are the rear wheel rate and damping of the passive car but the roll
unit's stiffness and damping of the HIS. Wherever setups of both models meet (a sweep over a
passive and an HIS car), write the qualified name ``passive.k_r`` or ``his.k_r``; a bare
``k_r`` there is refused as ambiguous.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ._errors import ConfigError, InputError

if TYPE_CHECKING:
    from ._setup import Setup

MODELS = ("passive", "his")


@dataclass(frozen=True)
class Parameter:
    """One tunable parameter of one model.

    Attributes:
        name: the short name, e.g. ``"k_b"`` (unique within its model).
        model: ``"passive"`` or ``"his"``.
        kind: the physical kind its config value is converted from (see ``hics_jax._units``).
        unit: the SI unit it is written in.
        check: ``"positive"`` or ``"nonnegative"``: the range a config value must lie in.
        toml_key: its key in the model's setup table (``[passive]`` or ``[his]``).
        description: what it is, in a few words.
        search: a plausible ``(low, high)`` range, SI, for sweeps and searches.
        scope: ``"suspension"`` (a key of the model's table, read from
            ``setup.suspension``) or ``"setup"`` (read from the whole setup, e.g. the tyre
            damping, set by the ``[tyre]`` table).
        physical: ``(low, high)``, SI, inclusive: a value outside is refused.
        typical: ``(low, high)``, SI: a value outside is accepted with a warning.
    """

    name: str
    model: str
    kind: str
    unit: str
    check: str
    toml_key: str
    description: str
    search: tuple[float, float]
    _get: Callable = None  # type: ignore[assignment]
    _set: Callable = None  # type: ignore[assignment]
    scope: str = "suspension"
    physical: tuple[float, float] = (0.0, math.inf)
    typical: tuple[float, float] = (0.0, math.inf)

    @property
    def qualified(self) -> str:
        return f"{self.model}.{self.name}"

    def get(self, setup: Setup):
        """The parameter's value in ``setup`` (differentiable)."""
        return self._get(setup if self.scope == "setup" else setup.suspension)

    def set(self, setup: Setup, value) -> Setup:
        """``setup`` with this parameter replaced (differentiable in ``value``)."""
        if self.scope == "setup":
            return self._set(setup, value)
        return _tree_at(lambda s: s.suspension, setup, self._set(setup.suspension, value))

    def check_range(self, value, where: str) -> None:
        """Refuse a value outside :attr:`physical`; warn, once, of one outside :attr:`typical`.

        ``value`` is SI (a number or an array, every element checked); ``where`` names the
        key in the messages.

        Example:
            >>> k = lookup("k_p", "his")["his"]
            >>> k.check_range(1e300, "[his] k_p")
            Traceback (most recent call last):
            ...
            hics_jax._errors.ConfigError: [his] k_p: 1e+300 N/m is outside the physical range \
0 to 1e+14 N/m
        """
        import numpy as np

        def q(v: float) -> str:
            return f"{v:.6g} {self.unit}".rstrip()

        x = np.asarray(value, float)
        lo, hi = self.physical
        bad = x[(x < lo) | (x > hi)]
        if bad.size:
            raise ConfigError(f"{where}: {q(float(bad.flat[0]))} is outside the physical range "
                             f"{lo:g} to {q(hi)}")
        lo, hi = self.typical
        odd = x[(x < lo) | (x > hi)]
        if odd.size:
            warnings.warn(f"{where}: {q(float(odd.flat[0]))} lies outside the typical range "
                          f"{lo:g} to {q(hi)} of a Formula Student car", UnusualValueWarning,
                          stacklevel=2)


class UnusualValueWarning(UserWarning):
    """A value inside its physical range but outside what Formula Student cars use."""


def _tree_at(where, tree, value):
    import equinox as eqx  # here, not at import: the command line parses before JAX loads

    return eqx.tree_at(where, tree, value)


def _attr(name: str):
    return (lambda s: getattr(s, name),
            lambda s, v: _tree_at(lambda x: getattr(x, name), s, v))


def _damper_rate(damper: str):
    """A unit damper's rate ``C_D`` (HIS: the unit's own damping)."""
    return (lambda s: getattr(s, damper).rate,
            lambda s, v: _tree_at(lambda x: getattr(x, damper).rate, s, v))


def _wheel_damping(axle: str):
    """Passive wheel damping ``c = C_D / MR²``: held at the wheel, the piston rate follows."""

    def set_(s, v):
        return _tree_at(lambda x: getattr(x, f"damper_{axle}").rate, s,
                        v * getattr(s, f"mr_{axle}") ** 2)

    return (lambda s: getattr(s, f"c_{axle}"), set_)


def _motion_ratio(axle: str):
    """Passive motion ratio; the wheel damping is held, so the piston rate is rescaled."""

    def set_(s, v):
        c = getattr(s, f"c_{axle}")
        s = _tree_at(lambda x: getattr(x, f"mr_{axle}"), s, v)
        return _tree_at(lambda x: getattr(x, f"damper_{axle}").rate, s, c * v**2)

    return (lambda s: getattr(s, f"mr_{axle}"), set_)


# Physical and typical ranges by kind, SI (docs/limits.md). Physical: orders of magnitude
# beyond any car part, so that the model's arithmetic stays finite (a stiffness of 1e14 N/m
# still gives finite frequencies; the solver flags the seeds it cannot follow). Typical:
# what Formula Student cars are built with, widely read.
_RANGES = {
    "spring": ((0.0, 1e14), (1e3, 2e5)),           # passive wheel rate, N/m
    "unit_spring": ((0.0, 1e14), (1e3, 1e9)),      # HIS unit stiffness, N/m
    "warp_spring": ((0.0, 1e14), (0.0, 1e8)),
    "damping": ((0.0, 1e12), (0.0, 2e4)),          # passive wheel damping, N s/m
    "unit_damping": ((0.0, 1e12), (0.0, 1e8)),     # HIS unit damping rate C_D, N s/m
    "arb": ((0.0, 1e14), (0.0, 5e6)),              # N m/rad
    "motion_ratio": ((1e-2, 1e2), (0.3, 3.0)),
    "area_ratio": ((1e-3, 1e3), (0.1, 10.0)),
    "tyre_damping": ((0.0, 1e9), (0.0, 5e3)),
}


def _p(model, name, kind, unit, check, toml_key, description, search, access,
       scope="suspension", ranges="spring"):
    get, set_ = access
    physical, typical = _RANGES[ranges]
    return Parameter(name, model, kind, unit, check, toml_key, description, search, get, set_,
                     scope, physical, typical)


def _tyre_damping():
    """The tyre damping ``c_t`` of all four tyres (``[tyre] damping``; vehicle c_tf = c_tr)."""

    def set_(setup, v):
        return _tree_at(lambda s: (s.vehicle.c_tf, s.vehicle.c_tr), setup, (v, v))

    return (lambda setup: setup.vehicle.c_tf, set_)


PARAMETERS: tuple[Parameter, ...] = (
    # passive: wheel rates, wheel damping, ARBs at the wheels, motion ratios
    _p("passive", "k_f", "stiffness", "N/m", "positive", "k_f",
       "front spring rate at the wheel", (2e3, 1e5), _attr("k_f")),
    _p("passive", "k_r", "stiffness", "N/m", "positive", "k_r",
       "rear spring rate at the wheel", (2e3, 1e5), _attr("k_r")),
    _p("passive", "c_f", "damping", "N*s/m", "nonnegative", "c_f",
       "front damping at the wheel (low-speed)", (1e2, 1e4), _wheel_damping("f"),
       ranges="damping"),
    _p("passive", "c_r", "damping", "N*s/m", "nonnegative", "c_r",
       "rear damping at the wheel (low-speed)", (1e2, 1e4), _wheel_damping("r"),
       ranges="damping"),
    _p("passive", "arb_f", "roll_stiffness", "N*m/rad", "nonnegative", "arb_f",
       "front anti-roll bar, roll stiffness at the wheels", (0.0, 1e6), _attr("arb_f"),
       ranges="arb"),
    _p("passive", "arb_r", "roll_stiffness", "N*m/rad", "nonnegative", "arb_r",
       "rear anti-roll bar, roll stiffness at the wheels", (0.0, 1e6), _attr("arb_r"),
       ranges="arb"),
    _p("passive", "mr_f", "dimensionless", "", "positive", "motion_ratio_f",
       "front motion ratio, wheel travel per damper travel", (0.5, 3.0), _motion_ratio("f"),
       ranges="motion_ratio"),
    _p("passive", "mr_r", "dimensionless", "", "positive", "motion_ratio_r",
       "rear motion ratio, wheel travel per damper travel", (0.5, 3.0), _motion_ratio("r"),
       ranges="motion_ratio"),
    # HIS: modal unit stiffnesses and dampings (at the units), motion ratios
    _p("his", "k_b", "stiffness", "N/m", "positive", "k_b",
       "bounce unit stiffness", (1e4, 1e7), _attr("k_b"), ranges="unit_spring"),
    _p("his", "k_p", "stiffness", "N/m", "positive", "k_p",
       "pitch unit stiffness", (1e4, 1e8), _attr("k_p"), ranges="unit_spring"),
    _p("his", "k_r", "stiffness", "N/m", "positive", "k_r",
       "roll unit stiffness", (1e4, 1e8), _attr("k_r"), ranges="unit_spring"),
    _p("his", "k_w", "stiffness", "N/m", "nonnegative", "k_w",
       "warp unit stiffness (0: warp is free)", (0.0, 1e6), _attr("k_w"),
       ranges="warp_spring"),
    _p("his", "c_b", "damping", "N*s/m", "nonnegative", "c_b",
       "bounce unit damping rate C_D", (1e2, 1e6), _damper_rate("damper_b"),
       ranges="unit_damping"),
    _p("his", "c_p", "damping", "N*s/m", "nonnegative", "c_p",
       "pitch unit damping rate C_D", (1e2, 1e6), _damper_rate("damper_p"),
       ranges="unit_damping"),
    _p("his", "c_r", "damping", "N*s/m", "nonnegative", "c_r",
       "roll unit damping rate C_D", (1e2, 1e7), _damper_rate("damper_r"),
       ranges="unit_damping"),
    _p("his", "c_w", "damping", "N*s/m", "nonnegative", "c_w",
       "warp unit damping rate C_D", (1e2, 1e6), _damper_rate("damper_w"),
       ranges="unit_damping"),
    _p("his", "mr_f", "dimensionless", "", "positive", "motion_ratio_f",
       "front motion ratio, wheel travel per cylinder travel", (0.5, 3.0), _attr("mr_f"),
       ranges="motion_ratio"),
    _p("his", "mr_r", "dimensionless", "", "positive", "motion_ratio_r",
       "rear motion ratio, wheel travel per cylinder travel", (0.5, 3.0), _attr("mr_r"),
       ranges="motion_ratio"),
    _p("his", "area_ratios", "dimensionless", "", "positive", "area_ratios",
       "4x4 area ratios |T| of the unit chambers over the wheel cylinders", (0.25, 4.0),
       _attr("area_ratios"), ranges="area_ratio"),
    # both models: the tyre's damping (docs/models.md, "Tyre damping")
    *(_p(m, "c_t", "damping", "N*s/m", "nonnegative", "damping",
         "tyre damping, all four tyres ([tyre] damping)", (0.0, 1e3), _tyre_damping(),
         scope="setup", ranges="tyre_damping") for m in MODELS),
)
_BY_QUALIFIED = {p.qualified: p for p in PARAMETERS}
_SAME_IN_BOTH = {"mr_f", "mr_r", "c_t"}  # short names that mean the same in both models


def parameters(model: str) -> tuple[Parameter, ...]:
    """The registered parameters of one model, in registry order.

    Example:
        >>> [p.name for p in parameters("passive")][:4]
        ['k_f', 'k_r', 'c_f', 'c_r']
    """
    if model not in MODELS:
        raise InputError(f"model: expected 'passive' or 'his', got {model!r}")
    return tuple(p for p in PARAMETERS if p.model == model)


def names(model: str) -> tuple[str, ...]:
    """The short names of one model's parameters."""
    return tuple(p.name for p in parameters(model))


def lookup(name: str, models: str | Iterable[str]) -> dict[str, Parameter]:
    """Resolve a parameter name against the model(s) it must apply to.

    Args:
        name: a short name (``"k_b"``) or a qualified one (``"his.k_r"``).
        models: the model, or the models of every setup the name will be applied to.

    Returns:
        ``{model: Parameter}`` for each model the name applies to. A qualified name applies
        to its own model only; a short name must exist, with one meaning, in every model
        given.

    Raises:
        InputError: an unknown name, or a short name that means different things across the
            models (one line, naming it and the qualified spellings).

    Example:
        >>> lookup("k_b", "his")["his"].description
        'bounce unit stiffness'
        >>> sorted(lookup("his.k_r", ["his", "passive"]))
        ['his']
        >>> lookup("k_r", ["his", "passive"])
        Traceback (most recent call last):
        ...
        hics_jax._errors.InputError: parameter 'k_r' is ambiguous: passive.k_r is the rear \
spring rate at the wheel, his.k_r the roll unit stiffness; write the qualified name
    """
    models = (models,) if isinstance(models, str) else tuple(dict.fromkeys(models))
    if "." in name:
        if name not in _BY_QUALIFIED:
            raise InputError(
                f"parameter {name!r}: unknown (allowed: {', '.join(_BY_QUALIFIED)})"
            )
        p = _BY_QUALIFIED[name]
        if p.model not in models:
            raise InputError(f"parameter {name!r}: no setup here is a {p.model} model")
        return {p.model: p}
    found = {m: _BY_QUALIFIED.get(f"{m}.{name}") for m in models}
    missing = [m for m, p in found.items() if p is None]
    if missing:
        raise InputError(
            f"parameter {name!r}: unknown for the {missing[0]} model "
            f"(allowed: {', '.join(names(missing[0]))})"
        )
    if len(found) > 1 and name not in _SAME_IN_BOTH:
        first, *rest = sorted(found.values(), key=lambda p: MODELS.index(p.model))
        desc = ", ".join([f"{first.qualified} is the {first.description}",
                          *(f"{p.qualified} the {p.description}" for p in rest)])
        raise InputError(f"parameter {name!r} is ambiguous: {desc}; write the qualified name")
    return found  # type: ignore[return-value]


def get_value(setup: Setup, name: str):
    """The value of a parameter (short or qualified name) in ``setup``.

    Example:
        >>> import hics_jax
        >>> round(float(get_value(hics_jax.load_setup("bs19-passive"), "c_f")), 6)
        794.0
    """
    return lookup(name, setup.model)[setup.model].get(setup)


def set_value(setup: Setup, name: str, value) -> Setup:
    """``setup`` with a parameter (short or qualified name) replaced.

    Example:
        >>> import hics_jax, jax.numpy as jnp
        >>> s = set_value(hics_jax.load_setup("bs19-passive"), "c_f", jnp.asarray(1000.0))
        >>> round(float(s.suspension.damper_f.rate), 6)  # the piston rate C_D = c MR², MR = 2
        4000.0
    """
    return lookup(name, setup.model)[setup.model].set(setup, value)


def kind_of(name: str) -> str:
    """The physical kind of a parameter name in whichever model has it (for unit parsing).

    Example:
        >>> kind_of("arb_f"), kind_of("his.c_r")
        ('roll_stiffness', 'damping')
    """
    found = [p for p in PARAMETERS if name in (p.name, p.qualified)]
    if not found:
        raise InputError(f"parameter {name!r}: unknown (allowed: {', '.join(_BY_QUALIFIED)})")
    return found[0].kind  # short names shared by both models have one kind
