"""Estimators found by name: the built-in ones and any registered plugin."""

from __future__ import annotations

from .base import Estimator, EstimatorError

__all__ = ["register", "get_estimator", "estimator_names", "ESTIMATORS"]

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
    cls = ESTIMATORS.get(name)
    if cls is None:
        raise EstimatorError(f"unknown estimator {name!r}; choose from {', '.join(ESTIMATORS)}")
    try:
        return cls(options, **params)
    except TypeError as exc:
        raise EstimatorError(f"estimator {name!r}: {exc}") from None
