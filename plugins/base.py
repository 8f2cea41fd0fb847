"""The history plug-in interface, the registry, and the pieces the built-in plug-ins share.

In the spirit of OpenSim's Analysis plug-ins (a named object that sees a whole trial) and
kept as small as a scikit-learn estimator: a plug-in is a :class:`HistoryPlugin` with a
``name``, a ``version``, a ``citation``, a tuple of typed :class:`Parameter` specs (defaults,
units, descriptions, ranges; some may be overridden per muscle) and a pure function
``run(table, params) -> HistoryResult`` from a trial's :class:`~histact.muscle_table.MuscleTable`
to frames × muscles output tables.

Registration: the built-ins (:mod:`histact.plugins.kosterina2013`,
:mod:`histact.plugins.mcgowan2010`) by name; third-party packages through the entry-point
group ``histact.plugins``: an entry point named like the plug-in whose object is a
:class:`HistoryPlugin` (or a callable returning one), e.g. in a package's ``pyproject.toml``::

    [project.entry-points."histact.plugins"]
    my_model = "my_package.history:PLUGIN"

Parameter values come as ``name=value`` (the value for every muscle) and, for parameters
declared ``per_muscle``, ``name.<muscle>=value`` (that muscle only), e.g. ``K_hist=10`` and
``K_hist.med_gas_r=5``. Unknown names, ill-typed values and values out of range raise
:class:`~histact.errors.HistactError` naming the parameter.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from histact.errors import HistactError
from histact.muscle.depression import work_increments  # noqa: F401 (part of the plug-in API)
from histact.muscle_table import MuscleTable

ENTRY_POINT_GROUP = "histact.plugins"
_BUILTIN_MODULES = ("histact.plugins.kosterina2013", "histact.plugins.mcgowan2010")
_TRUE = ("true", "yes", "on", "1")
_FALSE = ("false", "no", "off", "0")


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class Parameter:
    """The spec of one plug-in parameter.

    ``kind`` is ``float``, ``int``, ``bool`` or ``str``. ``choices`` lists the allowed
    strings of a ``str`` parameter; ``minimum``/``maximum`` bound a number (inclusive);
    ``presets`` names particular values of a number (``c_fd=lowest``); ``per_muscle`` allows
    ``name.<muscle>=value`` overrides.
    """

    name: str
    kind: type
    default: Any
    unit: str
    description: str
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    presets: Mapping[str, float] = field(default_factory=dict)
    per_muscle: bool = False

    def __post_init__(self) -> None:
        if self.kind not in (float, int, bool, str):
            raise TypeError(f"parameter {self.name}: kind must be float, int, bool or str")
        object.__setattr__(self, "presets", MappingProxyType(dict(self.presets)))
        self.coerce(self.default, f"default of {self.name}")  # a spec with a bad default is a bug

    def coerce(self, value: Any, source: str) -> Any:
        """``value`` (a Python value or the text of a command-line assignment) as ``kind``.

        Raises :class:`HistactError` with ``source`` for a wrong type, a value out of range or
        not among the choices.
        """
        if self.kind is bool:
            result = _as_bool(value, source)
        elif self.kind is str:
            if not isinstance(value, str):
                raise HistactError(source, f"must be text (one of {', '.join(self.choices)})")
            result = value
            if self.choices and result not in self.choices:
                raise HistactError(source, f"{value!r} is not one of {', '.join(self.choices)}")
        else:
            result = self._as_number(value, source)
        return result

    def _as_number(self, value: Any, source: str) -> float | int:
        if isinstance(value, str) and value.strip() in self.presets:
            value = self.presets[value.strip()]
        if isinstance(value, bool):
            raise HistactError(source, f"must be a number, got {value!r}")
        try:
            number = float(value.strip() if isinstance(value, str) else value)
        except (TypeError, ValueError):
            named = f" or one of {', '.join(self.presets)}" if self.presets else ""
            raise HistactError(source, f"must be a number{named}, got {value!r}") from None
        if not math.isfinite(number):
            raise HistactError(source, f"must be finite, got {value!r}")
        if self.kind is int:
            if number != int(number):
                raise HistactError(source, f"must be a whole number, got {value!r}")
            number = int(number)
        low, high = self.minimum, self.maximum
        if (low is not None and number < low) or (high is not None and number > high):
            raise HistactError(
                source, f"{number!r} is outside [{_bound(low, '-inf')}, {_bound(high, 'inf')}]"
            )
        return number

    def describe(self) -> str:
        """One line for ``histact plugins list``."""
        allowed = ""
        if self.choices:
            allowed = f" one of {{{', '.join(self.choices)}}};"
        elif self.minimum is not None or self.maximum is not None:
            allowed = f" in [{_bound(self.minimum, '-inf')}, {_bound(self.maximum, 'inf')}];"
        if self.presets:
            named = ", ".join(f"{k}={v!r}" for k, v in self.presets.items())
            allowed += f" named values {named};"
        per_muscle = " per-muscle overrides allowed;" if self.per_muscle else ""
        unit = f" [{self.unit}]" if self.unit and self.unit != "1" else ""
        return (
            f"{self.name} ({self.kind.__name__}, default {self.default!r}{unit}):"
            f"{allowed}{per_muscle} {self.description}"
        )


def _bound(value: float | None, missing: str) -> str:
    return missing if value is None else f"{value:g}"


def _as_bool(value: Any, source: str) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
        return value.strip().lower() in _TRUE
    raise HistactError(source, f"must be true or false, got {value!r}")


@dataclass(frozen=True)
class ParameterValues:
    """Resolved parameter values of one plug-in run: every parameter has a value.

    ``values`` maps each parameter name to its value for all muscles; ``overrides`` maps a
    per-muscle parameter's name to ``{muscle: value}``.
    """

    plugin: str
    values: Mapping[str, Any]
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))
        object.__setattr__(
            self,
            "overrides",
            MappingProxyType({k: MappingProxyType(dict(v)) for k, v in self.overrides.items()}),
        )

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def per_muscle(self, name: str, muscles: Sequence[str]) -> np.ndarray:
        """A numeric parameter as one value per muscle (overrides applied), shape (muscles,)."""
        specific = self.overrides.get(name, {})
        unknown = [m for m in specific if m not in muscles]
        if unknown:
            raise HistactError(
                f"parameter {name}.{unknown[0]} of plug-in {self.plugin}",
                f"no muscle {unknown[0]!r} in the muscle table (muscles: {', '.join(muscles)})",
            )
        return np.array([float(specific.get(m, self.values[name])) for m in muscles])

    def as_dict(self) -> dict[str, Any]:
        """Every value, with overrides as ``"name.<muscle>"`` keys: what results record."""
        recorded: dict[str, Any] = dict(self.values)
        for name, specific in self.overrides.items():
            for muscle, value in specific.items():
                recorded[f"{name}.{muscle}"] = value
        return recorded


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class HistoryResult:
    """What a plug-in returns: frames × muscles tables and what is needed to record the run.

    ``activation_mod``: the corrected activation A_mod (clipped to [0, 1]); ``dF_mod``: the
    history force modification dF_mod (N, > 0 enhancement, < 0 depression); ``work``: the work
    history the modification is computed from (J; sign convention in ``work_convention``);
    ``force_total``: the muscle-tendon force with the modification, activation correction and
    clipping all applied (N). ``clip_fraction`` maps each muscle to the fraction of frames
    whose A_mod had to be clipped; ``params`` is :meth:`ParameterValues.as_dict`, recorded
    verbatim; ``extras`` holds further named frames × muscles tables a plug-in documents.
    """

    plugin: str
    version: str
    time: np.ndarray
    muscles: tuple[str, ...]
    activation_mod: np.ndarray
    dF_mod: np.ndarray
    work: np.ndarray
    force_total: np.ndarray
    clip_fraction: Mapping[str, float]
    params: Mapping[str, Any]
    work_convention: str = ""
    extras: Mapping[str, np.ndarray] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        shape = (len(self.time), len(self.muscles))
        for name, values in (
            ("activation_mod", self.activation_mod),
            ("dF_mod", self.dF_mod),
            ("work", self.work),
            ("force_total", self.force_total),
            *self.extras.items(),
        ):
            if np.shape(values) != shape:
                raise ValueError(f"{name} has shape {np.shape(values)}, expected {shape}")
        if set(self.clip_fraction) != set(self.muscles):
            raise ValueError("clip_fraction must have one entry per muscle")

    def tables(self) -> dict[str, np.ndarray]:
        """Output name → frames × muscles array, the standard four first, then the extras."""
        return {
            "activation_mod": self.activation_mod,
            "dF_mod": self.dF_mod,
            "work": self.work,
            "force_total": self.force_total,
            **self.extras,
        }


# --------------------------------------------------------------------------- the plug-in


@dataclass(frozen=True)
class HistoryPlugin:
    """A history plug-in: metadata, parameter specs and the pure function that runs it."""

    name: str
    version: str
    citation: str
    summary: str
    parameters: tuple[Parameter, ...]
    function: Callable[[MuscleTable, ParameterValues], HistoryResult]

    def __post_init__(self) -> None:
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise ValueError(f"plug-in {self.name}: parameter names are not unique")
        if not self.name.isidentifier():
            raise ValueError(f"plug-in name {self.name!r} must be an identifier")

    def parameter(self, name: str) -> Parameter:
        for spec in self.parameters:
            if spec.name == name:
                return spec
        known = ", ".join(p.name for p in self.parameters) or "none"
        raise HistactError(
            f"parameter {name} of plug-in {self.name}", f"unknown parameter (known: {known})"
        )

    def resolve(self, given: Mapping[str, Any] | Iterable[str] | None = None) -> ParameterValues:
        """Parameter values from a mapping ``{"K_hist": 10, "K_hist.med_gas_r": 5}`` or from
        ``"key=value"`` strings as given on the command line; unset parameters take defaults."""
        items = _assignments(given)
        values = {spec.name: spec.default for spec in self.parameters}
        overrides: dict[str, dict[str, Any]] = {}
        for key, raw in items:
            name, dot, muscle = key.partition(".")
            spec = self.parameter(name)
            source = f"parameter {key} of plug-in {self.name}"
            if dot:
                if not spec.per_muscle:
                    raise HistactError(source, f"{name} takes no per-muscle values")
                if not muscle:
                    raise HistactError(source, "no muscle name after the '.'")
                overrides.setdefault(name, {})[muscle] = spec.coerce(raw, source)
            else:
                values[name] = spec.coerce(raw, source)
        return ParameterValues(plugin=self.name, values=values, overrides=overrides)

    def run(
        self, table: MuscleTable, params: ParameterValues | Mapping[str, Any] | None = None
    ) -> HistoryResult:
        """Run the plug-in on ``table``; ``params`` as for :meth:`resolve` (defaults if None)."""
        if not isinstance(params, ParameterValues):
            params = self.resolve(params)
        elif params.plugin != self.name:
            raise HistactError(None, f"parameters of {params.plugin} given to {self.name}")
        for name in params.overrides:
            params.per_muscle(name, table.muscles)  # unknown muscles fail before any work
        return self.function(table, params)

    def describe(self) -> str:
        """A few lines for ``histact plugins list``."""
        lines = [f"{self.name} {self.version}: {self.summary}", f"  citation: {self.citation}"]
        lines += [f"  - {spec.describe()}" for spec in self.parameters]
        return "\n".join(lines)


def _assignments(given: Mapping[str, Any] | Iterable[str] | None) -> list[tuple[str, Any]]:
    if given is None:
        return []
    if isinstance(given, Mapping):
        return [(str(k), v) for k, v in given.items()]
    if isinstance(given, str):
        given = [given]
    items = []
    for text in given:
        key, equals, value = str(text).partition("=")
        if not equals or not key.strip():
            raise HistactError(f"--param {text}", "expected key=value (e.g. K_hist=10)")
        items.append((key.strip(), value.strip()))
    return items


# --------------------------------------------------------------------------- registry

_registry: dict[str, HistoryPlugin] = {}


def register(plugin: HistoryPlugin) -> HistoryPlugin:
    """Register a built-in plug-in by its name (modules call this at import)."""
    if not isinstance(plugin, HistoryPlugin):
        raise TypeError(f"{plugin!r} is not a HistoryPlugin")
    existing = _registry.get(plugin.name)
    if existing is not None and existing is not plugin:
        raise ValueError(f"a plug-in named {plugin.name!r} is already registered")
    _registry[plugin.name] = plugin
    return plugin


def _load_builtins() -> None:
    for module in _BUILTIN_MODULES:
        importlib.import_module(module)


def _entry_point_plugins() -> dict[str, HistoryPlugin]:
    found: dict[str, HistoryPlugin] = {}
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        where = f"entry point {entry.name} = {entry.value} ({ENTRY_POINT_GROUP})"
        try:
            loaded = entry.load()
        except Exception as error:  # a broken third-party package: say which one
            raise HistactError(
                where, f"cannot be loaded: {type(error).__name__}: {error}"
            ) from None
        plugin = loaded if isinstance(loaded, HistoryPlugin) else None
        if plugin is None and callable(loaded):
            plugin = loaded()
        if not isinstance(plugin, HistoryPlugin):
            raise HistactError(where, "is not a HistoryPlugin (nor a callable returning one)")
        if plugin.name != entry.name:
            raise HistactError(where, f"names plug-in {plugin.name!r}, not {entry.name!r}")
        if plugin.name in _registry or plugin.name in found:
            raise HistactError(where, f"plug-in name {plugin.name!r} is already taken")
        found[plugin.name] = plugin
    return found


def available_plugins() -> dict[str, HistoryPlugin]:
    """Every plug-in by name: the built-ins, then those of the ``histact.plugins`` entry points
    of the installed distributions (looked up on each call, so newly installed ones appear)."""
    _load_builtins()
    plugins = dict(sorted(_registry.items()))
    plugins.update(sorted(_entry_point_plugins().items()))
    return plugins


def get_plugin(name: str) -> HistoryPlugin:
    """The plug-in called ``name``; :class:`HistactError` listing the known ones otherwise."""
    _load_builtins()
    if name in _registry:
        return _registry[name]
    plugins = available_plugins()
    if name not in plugins:
        raise HistactError(
            f"plug-in {name}", f"unknown plug-in (available: {', '.join(plugins) or 'none'})"
        )
    return plugins[name]


# --------------------------------------------------------------------------- shared building blocks

WORK_LENGTH = Parameter(
    "work_length",
    str,
    "fiber",
    "",
    "length whose velocity the work integrates: the fiber (l of Kosterina et al. 2013, Eq. 1) "
    "or the whole muscle-tendon unit",
    choices=("fiber", "muscle_tendon"),
)
WORK_FORCE = Parameter(
    "work_force",
    str,
    "total",
    "",
    "force in the work integral: 'total' = the muscle force F of the table (Kosterina et al. "
    "2013, Eq. 1; passive part included), 'active' = A·F_lv·cos(alpha) only",
    choices=("total", "active"),
)
INTEGRATION = Parameter(
    "integration",
    str,
    "rectangle",
    "",
    "work integration rule: 'rectangle' = the paper's sum W(t_k) = sum_{j<=k} F_j v_j "
    "(t_j - t_{j-1}); 'trapezoid' = the same with the mean power of each interval",
    choices=("rectangle", "trapezoid"),
)
BALANCE = Parameter(
    "c",
    float,
    1.0,
    "1",
    "balance between force and activation modification (Kosterina et al. 2013, Eq. 7): 1 = "
    "the activation absorbs the whole modification (total force stays F*), 0 = activation "
    "unchanged and the force becomes F* + dF_mod",
    minimum=0.0,
    maximum=1.0,
)


def work_power(table: MuscleTable, params: ParameterValues) -> np.ndarray:
    """Power F·l̇ (W, > 0 when the muscle is lengthened, i.e. work is done on it), frames ×
    muscles, with the force and length chosen by ``work_force`` and ``work_length``."""
    velocity = table.fiber_velocity if params["work_length"] == "fiber" else table.mt_velocity
    if params["work_force"] == "total":
        force = table.force
    else:
        force = table.activation * table.f_lv * table.cos_alpha
    return force * velocity


@dataclass(frozen=True, eq=False)
class ActivationCorrection:
    """Outcome of :func:`correct_activation`: frames × muscles arrays and per-muscle clipping."""

    activation_mod: np.ndarray
    force_total: np.ndarray
    clipped: np.ndarray  # bool, frames × muscles

    def clip_fraction(self, muscles: Sequence[str]) -> dict[str, float]:
        fractions = self.clipped.mean(axis=0)
        return {m: float(f) for m, f in zip(muscles, fractions, strict=True)}


def correct_activation(table: MuscleTable, dF_mod: np.ndarray, c: float) -> ActivationCorrection:
    """Seed 001 Eqs. (3), (5) and (7): the activation that, with the history modification,
    still produces the needed force.

    ``A_mod = A − c·dF_mod / (cos α · F_lv)`` (Eq. 5 with Eq. 7's balance c), clipped to [0, 1];
    the force is then ``F* + (1 − c)·dF_mod`` (Eq. 7) where nothing was clipped, and in general
    ``F* + (A_mod − A)·cos α·F_lv + dF_mod``: the force the clipped activation really adds,
    plus the modification. Where ``cos α·F_lv`` is not positive (the fiber can produce no
    active force) a non-zero correction cannot be made by activation: A_mod is clipped to the
    bound in the direction of the correction and the frame counts as clipped.
    """
    capacity = table.cos_alpha * table.f_lv
    usable = np.isfinite(capacity) & (capacity > 0)
    wanted = c * dF_mod
    delta = np.zeros_like(wanted)
    np.divide(wanted, capacity, out=delta, where=usable & (wanted != 0))
    unclipped = table.activation - delta
    impossible = ~usable & (wanted != 0)
    unclipped = np.where(impossible, np.copysign(np.inf, -wanted), unclipped)
    activation_mod = np.clip(unclipped, 0.0, 1.0)
    clipped = (unclipped < 0.0) | (unclipped > 1.0)
    added = np.zeros_like(wanted)
    np.multiply(activation_mod - table.activation, capacity, out=added, where=usable)
    # Unclipped frames use Eq. 7 as written, so c = 1 returns F* exactly (no round-off).
    force_total = np.where(clipped, table.force + added + dF_mod, table.force + (1.0 - c) * dF_mod)
    return ActivationCorrection(activation_mod, force_total, clipped)


#: Largest force modification the reference study cites as physiological: "force enhancement
#: and force depression reaches up to 30% of maximum isometric force (Lee and Herzog, 2003;
#: Ruiter et al., 1998)" (seed 001, section 2.4).
PHYSIOLOGICAL_MODIFICATION = 0.30


#: What :func:`modification_warnings` writes, read back by :func:`parse_modification_warning`.
_MODIFICATION_WARNING = re.compile(
    r"^(?P<muscle>.+?): \|dF_mod\|/F reaches (?P<peak>[0-9.]+) \(on (?P<share>[0-9]+)% of "
    r"frames\), beyond the (?P<limit>[0-9]+)% of maximum isometric force"
)


def parse_modification_warning(text: str) -> dict[str, Any] | None:
    """A warning of :func:`modification_warnings` as ``{"muscle", "peak", "share", "limit"}``
    (peak and limit as ratios, share the fraction of frames), or None for any other text."""
    found = _MODIFICATION_WARNING.match(text)
    if found is None:
        return None
    return {
        "muscle": found["muscle"],
        "peak": float(found["peak"]),
        "share": int(found["share"]) / 100.0,
        "limit": int(found["limit"]) / 100.0,
    }


def modification_warnings(
    table: MuscleTable, dF_mod: np.ndarray, limit: float = PHYSIOLOGICAL_MODIFICATION
) -> tuple[str, ...]:
    """One warning per muscle whose ``|dF_mod|/F`` passes ``limit`` on some frame (F the
    table's force F*; frames where F* ≤ 0 are skipped)."""
    force = np.asarray(table.force, dtype=float)
    ratio = np.zeros_like(force)
    np.divide(np.abs(dF_mod), force, out=ratio, where=force > 0)
    warnings = []
    for j, muscle in enumerate(table.muscles):
        over = ratio[:, j] > limit
        if over.any():
            warnings.append(
                f"{muscle}: |dF_mod|/F reaches {ratio[:, j].max():.2f} (on {over.mean():.0%} of "
                f"frames), beyond the {limit:.0%} of maximum isometric force the reference "
                "study cites as the physiological range of force enhancement/depression"
            )
    return tuple(warnings)
