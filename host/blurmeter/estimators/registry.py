"""Estimators found by name or by spec: the built-in ones and any registered plugin.

A spec names an estimator and its own parameters, as every command's ``--estimator`` takes
it: ``NAME[:key=value,key=value]``, e.g. ``blur-length:exposure_s=0.01,flicker_hz=120``.
"""

from __future__ import annotations

import inspect
import json
import math

from .base import Estimator, EstimatorError

__all__ = ["register", "get_estimator", "estimator_names", "ESTIMATORS", "parse_estimator_spec",
           "estimator_from_spec", "format_estimator_spec", "estimator_param_names", "param_differences", "stated_params"]

#: name -> Estimator subclass, in the order reports list them.
ESTIMATORS: dict[str, type[Estimator]] = {}


def register(cls: type[Estimator]) -> type[Estimator]:
    """Class decorator adding an :class:`Estimator` subclass to the registry under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Estimator)) or not cls.name:
        raise EstimatorError(f"{cls!r} is not an Estimator subclass with a name")
    if cls.unit not in ("px", "score"):
        raise EstimatorError(f"estimator {cls.name!r}: unit must be 'px' or 'score', got {cls.unit!r}")
    existing = ESTIMATORS.get(cls.name)
    if existing is not None and existing is not cls:
        raise EstimatorError(f"an estimator named {cls.name!r} is already registered ({existing.__module__})")
    ESTIMATORS[cls.name] = cls
    return cls


def estimator_names() -> list[str]:
    """Registered names, in registry order."""
    return list(ESTIMATORS)


def get_estimator(name: str, options=None, **params) -> Estimator:
    """An estimator instance by registry name (``params`` go to its constructor).

    Raises
    ------
    EstimatorError
        Unknown name (the message lists the known ones) or bad parameters.
    """
    cls = _class(name)
    accepted = estimator_param_names(name)
    unknown = [k for k in params if k not in accepted]
    if unknown and accepted is not None:
        takes = f"it takes {', '.join(accepted)}" if accepted else "it takes no parameters"
        raise EstimatorError(f"estimator {name!r} has no parameter {', '.join(map(repr, unknown))}; {takes} "
                             "(docs/estimators.md)")
    try:
        return cls(options, **params)
    except EstimatorError:
        raise
    except (TypeError, ValueError) as exc:
        raise EstimatorError(f"estimator {name!r}: {exc}") from None


def _class(name: str) -> type[Estimator]:
    cls = ESTIMATORS.get(name)
    if cls is None:
        raise EstimatorError(f"unknown estimator {name!r}; choose from {', '.join(ESTIMATORS)}")
    return cls


def estimator_param_names(name: str) -> tuple[str, ...] | None:
    """The parameters estimator ``name``'s constructor takes (besides ``options``), in order;
    None when it takes any keyword (``**kw``)."""
    sig = inspect.signature(_class(name).__init__)
    names = []
    for p in list(sig.parameters.values())[1:]:          # self
        if p.kind is p.VAR_KEYWORD:
            return None
        if p.name != "options" and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD):
            names.append(p.name)
    return tuple(names)


def _value(text: str):
    """A spec value: an int, a float, ``a/b`` a tuple of numbers, none/true/false, else the text."""
    text = text.strip()
    low = text.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    parts = text.split("/")
    numbers = []
    for part in parts:
        part = part.strip()
        try:
            numbers.append(int(part))
        except ValueError:
            try:
                x = float(part)
            except ValueError:
                break
            if not math.isfinite(x):
                break
            numbers.append(x)
    else:
        return numbers[0] if len(numbers) == 1 else tuple(numbers)
    if len(parts) > 1:
        raise ValueError(f"{text!r} is not a list of numbers (a/b/...)")
    return text


def parse_estimator_spec(spec: str) -> tuple[str, dict]:
    """``"NAME"`` or ``"NAME:key=value,key=value"`` -> ``(name, params)``.

    Integers and decimals are numbers, ``a/b`` is a tuple of numbers
    (``flicker_hz=100/120``), ``none``, ``true`` and ``false`` what they say, anything
    else a string (``tone_curve=linear``). Only the syntax is checked here: the name and
    the keys are checked by :func:`get_estimator`.

    Raises
    ------
    EstimatorError
        An empty name, an item that is not ``key=value``, an empty value, a repeated
        key or a malformed list (the message quotes the spec).
    """
    if not isinstance(spec, str):
        raise EstimatorError(f"an estimator spec is a string NAME[:key=value,...], got {spec!r}")
    name, colon, rest = spec.strip().partition(":")
    name = name.strip()
    if not name:
        raise EstimatorError(f"estimator spec {spec!r}: no estimator name before ':' "
                             "(NAME[:key=value,key=value])")
    params: dict = {}
    items = [p.strip() for p in rest.split(",")]
    if colon and not any(items):
        raise EstimatorError(f"estimator spec {spec!r}: nothing after ':' (give key=value or drop the ':')")
    for item in filter(None, items):
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise EstimatorError(f"estimator spec {spec!r}: {item!r} is not key=value")
        if not text.strip():
            raise EstimatorError(f"estimator spec {spec!r}: {key} has no value")
        if key in params:
            raise EstimatorError(f"estimator spec {spec!r}: {key} is given twice")
        try:
            params[key] = _value(text)
        except ValueError as exc:
            raise EstimatorError(f"estimator spec {spec!r}: {key}: {exc}") from None
    return name, params


def estimator_from_spec(spec: str, options=None) -> Estimator:
    """The estimator a spec names, with its parameters (see :func:`parse_estimator_spec`).

    Raises
    ------
    EstimatorError
        A malformed spec, an unknown name (the known ones are listed), a parameter the
        estimator does not take (its parameters are listed) or a bad value.
    """
    name, params = parse_estimator_spec(spec)
    return get_estimator(name, options, **params)


def format_estimator_spec(name: str, params: dict | None = None) -> str:
    """The spec of ``name`` with ``params`` (lists as ``a/b``), for messages and hints."""
    def show(v):
        if isinstance(v, (list, tuple)):
            return "/".join(show(x) for x in v)
        if v is None:
            return "none"
        if isinstance(v, bool):
            return "true" if v else "false"
        return f"{v:.10g}" if isinstance(v, float) else str(v)

    items = ",".join(f"{k}={show(v)}" for k, v in (params or {}).items())
    return f"{name}:{items}" if items else name


def stated_params(name: str, params: dict, options=None) -> dict:
    """``params`` as the estimator records them in ``params()`` (``100/120`` -> ``[100.0, 120.0]``,
    ``margin_px=8.0`` -> ``8``), only the keys given: what a spec states, ready to compare
    with a record."""
    recorded = get_estimator(name, options, **params).params()
    return {key: recorded.get(key, value) for key, value in params.items()}


def _normal(value):
    # As a JSON file holds it: tuples are lists, ints and floats compare by value.
    return json.loads(json.dumps(value))


def param_differences(recorded: dict, given: dict, keys=None) -> list[tuple[str, object, object]]:
    """``(key, recorded, given)`` for every key (default: all of either) whose value differs;
    a missing key is None."""
    keys = sorted(set(recorded) | set(given)) if keys is None else list(keys)
    out = []
    for key in keys:
        a, b = _normal(recorded.get(key)), _normal(given.get(key))
        if a != b:
            out.append((key, recorded.get(key), given.get(key)))
    return out
