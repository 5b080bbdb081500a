"""A type check shared by the configuration dataclasses' constructors."""

from __future__ import annotations

import dataclasses
import numbers

from phri_sim.errors import ConfigError

_NUMBER_FIELDS = {
    "float": (numbers.Real, False),
    "int": (numbers.Integral, False),
    "float | None": (numbers.Real, True),
    "int | None": (numbers.Integral, True),
}


def require_numbers(obj: object) -> None:
    """Every field of the dataclass ``obj`` annotated ``float`` or ``int`` (or either ``| None``) holds a real number
    (an integer for ``int``), not a bool, a string or None where None is not allowed.

    Raises:
        ConfigError: Naming the field, where a comparison further on would raise a TypeError (a string) or pass
            silently (``True`` as 1).
    """
    for f in dataclasses.fields(obj):
        annotation = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        spec = _NUMBER_FIELDS.get(annotation)
        if spec is None:
            continue
        kind, optional = spec
        value = getattr(obj, f.name)
        if value is None and optional:
            continue
        if isinstance(value, bool) or not isinstance(value, kind):
            what = "an integer" if kind is numbers.Integral else "a number"
            raise ConfigError(f"{type(obj).__name__}.{f.name} must be {what}, not {value!r}")
